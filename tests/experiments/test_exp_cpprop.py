"""The CP propagation experiment on LocalSwarm: one hop per step, loss slows it down."""
from __future__ import annotations

import csv

import numpy as np
import pytest
from scipy.sparse.csgraph import shortest_path
from scipy.spatial import cKDTree

from deploy.cli import main as cli_main
from deploy.experiments import cpprop


def hop_depth(workers: int, guides: int, seed: int) -> int:
    """Hops from the nearest guide to the farthest worker in the range-4 m disk graph."""
    xy, _ = cpprop.placement(workers, guides, seed)
    tree = cKDTree(xy)
    adj = tree.sparse_distance_matrix(tree, cpprop.RANGE, output_type="coo_matrix").tocsr()
    adj.data[:] = 1.0
    hops = shortest_path(adj, unweighted=True, indices=list(range(workers, workers + guides)))
    return int(hops.min(axis=0)[:workers].max())


@pytest.mark.parametrize("workers, guides, seed", [(50, 1, 1), (250, 1, 2), (250, 4, 3)])
def test_change_floods_one_hop_per_step(workers, guides, seed):
    r = cpprop.run_cp(workers, guides, seed)
    assert r.reached
    assert r.steps == hop_depth(workers, guides, seed)
    assert r.seconds == pytest.approx(r.steps * 0.1)


def test_placement_density_and_guides_on_edge_midpoints():
    xy, side = cpprop.placement(200, 4, 1)
    assert side == pytest.approx(20.0)  # 200 workers at 0.5 per m²
    assert np.abs(xy[:200]).max() <= side / 2
    assert xy[200:].tolist() == [[10.0, 0.0], [-10.0, 0.0], [0.0, 10.0], [0.0, -10.0]]


def test_loss_still_reaches_everyone_and_is_not_faster():
    clean = cpprop.run_cp(250, 1, 1)
    lossy = cpprop.run_cp(250, 1, 1, loss=0.5)
    assert lossy.reached and lossy.steps >= clean.steps


def test_bad_guides_is_rejected():
    with pytest.raises(ValueError, match="guides"):
        cpprop.run_cp(10, 5)


def test_cli_writes_resumable_csv(tmp_path, capsys):
    argv = ["cp-propagation", "--workers", "10,50", "--guides", "1,2", "--out", str(tmp_path)]
    assert cli_main(argv) == 0
    rows = list(csv.DictReader(open(tmp_path / "cpprop.csv")))
    assert len(rows) == 4 and {r["reached"] for r in rows} == {"True"}
    assert cli_main(argv) == 0  # nothing rerun
    assert len(list(csv.DictReader(open(tmp_path / "cpprop.csv")))) == 4
    assert "4 rows already" in capsys.readouterr().err


def test_cli_rejects_bad_guides(capsys):
    assert cli_main(["cp-propagation", "--workers", "10", "--guides", "7"]) == 2
    assert "--guides" in capsys.readouterr().err
