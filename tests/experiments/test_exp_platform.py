"""A tiny real sweep: the shipped agents on the in-process platform, then its report."""
from __future__ import annotations

import textwrap

import pandas as pd

from deploy.cli import main as cli_main

TINY = """
name = "tiny"
seeds = [1]
[fixed]
mission = "demo"
robot = "holonomic"
max_time = 600.0
[[grid]]
shape = ["clover"]
size = [{ workers = 8, guides = 4 }]
"""


def test_tiny_sweep_completes_and_reports(tmp_path):
    sweep = tmp_path / "tiny.toml"
    sweep.write_text(textwrap.dedent(TINY))
    out = tmp_path / "out"
    assert cli_main(["sweep", str(sweep), "--jobs", "1", "--out", str(out)]) == 0
    results = pd.read_csv(out / "results.csv")
    assert len(results) == 1
    row = results.iloc[0]
    assert row["completed_rate"] == 1.0 and row["runs"] == 1
    for state in ("task_allocation", "shaping_setup", "shaping", "movement"):
        assert row[f"time_{state}_mean"] > 0
    # The guides moved the swarm 2 m along +x at about the mission speed (0.01 m/s nominal).
    assert 0.0 < row["speed_mean"] < 0.1
    assert row["distortion_mean"] >= 0.0
    assert cli_main(["report", str(out)]) == 0
    assert (out / "figures" / "trajectories.png").exists()
