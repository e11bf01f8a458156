"""Report and replay produce files from synthetic recordings."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from PIL import Image

from deploy.cli import main as cli_main
from deploy.experiments.replay import state_timeline
from deploy.experiments.runner import run_sweep
from deploy.experiments.sweepspec import parse_sweep
from deploy.experiments.table import write_tables
from synthrec import moving_swarm, write_recording
from world.metrics import load_recording


@pytest.fixture(scope="module")
def sweep_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("sweep")
    sweep = parse_sweep({"runner": "synthrec:fake_runner", "seeds": [1, 2],
                         "fixed": {"mission": "synthetic"},
                         "grid": [{"shape": ["clover", "circle"], "scale_rate": [0.0, 0.01]}]})
    import io
    run_sweep(sweep, out, jobs=2, stream=io.StringIO())
    write_tables(out)
    return out


def test_report_writes_figures_and_markdown(sweep_dir, tmp_path):
    cp = pd.DataFrame({"workers": [10, 10, 50, 50], "guides": [1, 4, 1, 4], "seed": 1,
                       "steps": [8, 4, 15, 7], "seconds": [0.8, 0.4, 1.5, 0.7],
                       "reached": True})
    cp.to_csv(sweep_dir / "cpprop.csv", index=False)
    assert cli_main(["report", str(sweep_dir)]) == 0
    md = (sweep_dir / "report.md").read_text()
    for name in ("trajectories", "state_times", "distortion", "cp_propagation"):
        png = sweep_dir / "figures" / f"{name}.png"
        assert f"figures/{name}.png" in md
        with Image.open(png) as im:
            assert im.format == "PNG" and im.size[0] > 100
    # Four configurations (shape x scale_rate), each with n = 2.
    rows = [line for line in md.splitlines() if line.startswith("| shape=")]
    assert len(rows) == 4 and all(" | 2 | 100% |" in r for r in rows)
    assert "| 50 | 4 | 7.0 | 0.70 | 1 | yes |" in md


def test_report_on_empty_dir_is_a_usage_error(tmp_path, capsys):
    assert cli_main(["report", str(tmp_path)]) == 2
    assert "results.csv" in capsys.readouterr().err


def test_replay_writes_a_gif(tmp_path):
    run = write_recording(tmp_path / "r", workers=6, guides=2, steps=300,
                          timeline=[(0.0, "task_allocation"), (10.0, "shaping"), (20.0, "movement")],
                          xy=moving_swarm(6, 2, t_move=20.0, speed=0.05))
    out = tmp_path / "a.gif"
    assert cli_main(["replay", str(run), "--out", str(out), "--max-frames", "12"]) == 0
    with Image.open(out) as im:
        assert im.format == "GIF" and im.n_frames == 12


def test_replay_rejects_unknown_format(tmp_path, capsys):
    run = write_recording(tmp_path / "r", workers=2, guides=1, steps=20,
                          timeline=[(0.0, "shaping")], xy=moving_swarm(2, 1, t_move=0.0))
    assert cli_main(["replay", str(run), "--out", str(tmp_path / "a.avi")]) == 2
    assert ".gif" in capsys.readouterr().err


def test_state_timeline_follows_status_events(tmp_path):
    run = write_recording(tmp_path / "r", workers=2, guides=1, steps=300,
                          timeline=[(0.0, "task_allocation"), (10.0, "shaping")],
                          xy=moving_swarm(2, 1, t_move=0.0))
    rec = load_recording(run)
    rows = state_timeline(rec, np.array([5.0, 10.0, 25.0]))
    assert [r[2] for r in rows] == ["task_allocation", "shaping", "shaping"]
    assert rows[0][0] == ""  # workers report no state


def test_run_summary_says_where_the_formation_ended_and_its_shape(tmp_path):
    from deploy.cmd_run import formation_lines

    clover = [[a, 1.5] for a in (0.0, np.pi / 2, np.pi, -np.pi / 2)]
    rng = np.random.default_rng(5)
    ang, rad = rng.uniform(-np.pi, np.pi, 200), 2.0 * np.sqrt(rng.uniform(0, 1, 200))
    disc = np.column_stack([rad * np.cos(ang), rad * np.sin(ang)])
    guides = 2.2 * np.column_stack([np.cos([0, np.pi / 2, np.pi, -np.pi / 2]),
                                    np.sin([0, np.pi / 2, np.pi, -np.pi / 2])])
    run = write_recording(tmp_path / "r", workers=200, guides=4, steps=300,
                          timeline=[(0.0, "task_allocation"), (10.0, "shaping"), (20.0, "movement")],
                          xy=lambda t: np.vstack([disc, guides]),
                          params={"stage": [{"shape": "clover", "shape_targets": clover}]})
    summary = {"arrival": {"goals": [{"error": 0.31}], "error": 0.31, "along": -0.25,
                           "tolerance": 0.5}, "formation_speed": 0.0075}
    lines = formation_lines(summary, str(run))
    assert lines[0].startswith("arrival: the workers' centroid ended 0.31 m from its goal, "
                               "0.25 m short of it"), lines[0]
    assert lines[1] == "formation_speed: 0.0075 m/s"
    # a round cluster: a ratio near 1, named against the clover's bar
    ratio = float(lines[2].split()[3].rstrip(","))
    assert abs(ratio - 1.0) < 0.15 and "a clover formed above 1.4" in lines[2], lines[2]
    assert formation_lines({}, str(tmp_path / "missing")) == []


def test_report_says_which_code_the_runs_ran(sweep_dir, tmp_path):
    """One code version: one line naming it; a run from other code: a warning that lists the
    versions with their runs (the grid is then not one experiment)."""
    import json
    import shutil

    from world.environment import source

    assert cli_main(["report", str(sweep_dir)]) == 0
    md = (sweep_dir / "report.md").read_text()
    assert f"All 8 runs ran the same code `{source()['sha256'][:12]}`" in md
    mixed = tmp_path / "mixed"
    shutil.copytree(sweep_dir, mixed)
    run = sorted((mixed / "runs").iterdir())[0]
    cfg = json.loads((run / "config.json").read_text())
    cfg["environment"]["source"] = {"sha256": "ab" * 32, "files": 1, "git": "0123456789ab"}
    (run / "config.json").write_text(json.dumps(cfg))
    write_tables(mixed)
    assert cli_main(["report", str(mixed)]) == 0
    md = (mixed / "report.md").read_text()
    assert "**The runs ran 2 versions of the code**" in md
    assert "- code `abababababab` (git `0123456789ab`): 1 run(s): synthetic" in md
    assert f"- code `{source()['sha256'][:12]}`" in md and ": 7 run(s): synthetic" in md


def test_left_behind_counts_workers_no_bond_chain_ties_to_the_formation(tmp_path):
    """A chain of workers 0.8 m apart is one group at a bond reach of 0.9 m; a worker 1.0 m
    beyond its end is left behind, and the run summary and runs.csv say so."""
    from deploy.cmd_run import formation_lines
    from deploy.experiments.table import collect_runs, left_behind

    chain = np.column_stack([0.8 * np.arange(10), np.zeros(10)])
    xy = np.vstack([chain, [[7.2 + 1.0, 0.0]], [[0.0, 5.0]]])  # 10 + 1 straggler, 1 guide
    mission = {"cp": {"fov": 0.7}, "worker": {"fov_margin": 0.2}}
    run = write_recording(tmp_path / "runs" / "r", workers=11, guides=1, steps=50,
                          timeline=[(0.0, "movement")], xy=lambda t: xy, params=mission)
    got = left_behind(run)
    assert got["groups"] == [10, 1] and got["count"] == 1 and abs(got["link"] - 0.9) < 1e-12
    lines = formation_lines({}, str(run))
    assert lines[-1].startswith("left_behind: 1 of 11 workers outside the largest group"), lines
    # at a reach wider than the gap, one group
    mission["worker"]["fov_margin"] = 0.35
    run2 = write_recording(tmp_path / "runs" / "r2", workers=11, guides=1, steps=50,
                           timeline=[(0.0, "movement")], xy=lambda t: xy, params=mission)
    assert left_behind(run2)["groups"] == [11]
    assert left_behind(tmp_path / "missing") == {}
    (run / "run.json").write_text('{"name": "r", "params": {"mission": "m", "seed": 1}}')
    (run2 / "run.json").write_text('{"name": "r2", "params": {"mission": "m", "seed": 2}}')
    assert collect_runs(tmp_path)["left_behind"].tolist() == [1, 0]


def test_report_counts_every_run_finished_since_the_sweep_last_wrote_its_tables(sweep_dir, tmp_path):
    """A sweep writes runs.csv when it stops; a report made while another sweep adds runs to the
    same dir (or after one was killed) reads the runs themselves, not the stale tables."""
    import shutil

    grown = tmp_path / "grown"
    shutil.copytree(sweep_dir, grown)
    stale = pd.read_csv(grown / "runs.csv")
    stale.iloc[:5].to_csv(grown / "runs.csv", index=False)  # as if 3 runs finished after it
    assert cli_main(["report", str(grown)]) == 0
    assert "All 8 runs ran the same code" in (grown / "report.md").read_text()
    assert len(pd.read_csv(grown / "runs.csv")) == 8
