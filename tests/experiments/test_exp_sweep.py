"""Sweep files, the parallel resumable runner and the results table (synthetic runner)."""
from __future__ import annotations

import io
import json
import math
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pandas as pd
import pytest

from deploy.cli import main as cli_main
from deploy.experiments import sweepspec
from deploy.experiments.runner import run_sweep
from deploy.experiments.table import write_tables

SWEEP = """
name = "t"
seeds = [1, 2]
runner = "synthrec:fake_runner"
[fixed]
mission = "synthetic"
calls_file = "{calls}"
[[grid]]
scale_rate = [0.0, 0.01]
size = [{{workers = 4, guides = 2}}, {{workers = 9, guides = 3}}]
"""


def _synthetic_sweep(path: Path, body: str) -> Path:
    """Write a sweep file on the synthetic runner: ``body`` holds extra [fixed] lines and grids."""
    path.write_text('runner = "synthrec:fake_runner"\n[fixed]\nmission = "synthetic"\n'
                    + textwrap.dedent(body))
    return path


def test_cross_product_with_linked_fields_and_union_of_blocks():
    sweep = sweepspec.parse_sweep({
        "seeds": {"first": 1, "count": 3},
        "fixed": {"mission": "m"},
        "grid": [{"shape": ["clover", "dumbbell"],
                  "size": [{"workers": 50, "guides": 4}, {"workers": 100, "guides": 8}]},
                 {"shape": ["circle"], "size": [{"workers": 50, "guides": 9}]}]})
    assert len(sweep.runs) == (2 * 2 + 1) * 3
    combos = {(r.params["shape"], r.params["workers"], r.params["guides"]) for r in sweep.runs}
    assert ("circle", 50, 9) in combos and ("clover", 100, 8) in combos
    assert ("circle", 100, 8) not in combos
    assert len({r.name for r in sweep.runs}) == len(sweep.runs)
    assert {r.params["seed"] for r in sweep.runs} == {1, 2, 3}


def test_a_block_can_have_its_own_seeds_and_seeds_stay_outermost():
    sweep = sweepspec.parse_sweep({
        "seeds": {"first": 1, "count": 3},
        "grid": [{"mission": ["small-a", "small-b"]},
                 {"mission": ["big"], "seeds": [1]}]})
    got = [(r.params["seed"], r.params["mission"]) for r in sweep.runs]
    assert got == [(1, "small-a"), (1, "small-b"), (1, "big"), (2, "small-a"), (2, "small-b"),
                   (3, "small-a"), (3, "small-b")]


@pytest.mark.parametrize("data, field", [
    ({"fixed": {"mission": "m"}, "seeds": "1..3"}, "'seeds'"),
    ({"fixed": {"mission": "m"}, "grid": [{"seeds": 0.5, "workers": [5]}]}, "grid[0].seeds"),
    ({"fixed": {"mission": "m"}, "grid": [{"workers": []}]}, "grid[0].workers"),
    ({"fixed": {"mission": "m"}, "gird": []}, "'gird'"),
    ({"grid": [{"workers": [5]}]}, "'mission'"),
    ({"fixed": {"mission": "m"}, "runner": "nocolon"}, "'runner'"),
])
def test_bad_sweep_fields_are_named(data, field):
    with pytest.raises(sweepspec.SweepError, match=field.replace("[", r"\[").replace("]", r"\]")):
        sweepspec.parse_sweep(data)


def test_sweep_runs_in_parallel_resumes_and_tabulates(tmp_path):
    calls = tmp_path / "calls.txt"
    path = tmp_path / "t.toml"
    path.write_text(SWEEP.format(calls=calls))
    sweep = sweepspec.load_sweep(path)
    out = tmp_path / "out"
    log = io.StringIO()
    counts = run_sweep(sweep, out, jobs=2, stream=log)
    assert counts == {"total": 8, "skipped": 0, "ran": 8, "failed": 0}
    assert "[8/8]" in log.getvalue() and "ETA" in log.getvalue()
    assert len(calls.read_text().split()) == 8

    # Resume: one run's directory lost its summary (interrupted): only that one reruns.
    victim = out / "runs" / sweep.runs[3].name
    (victim / "summary.json").unlink()
    counts = run_sweep(sweep, out, jobs=2, stream=io.StringIO())
    assert (counts["skipped"], counts["ran"]) == (7, 1)
    assert calls.read_text().split().count(victim.name) == 2

    results = write_tables(out)
    assert len(results) == 4 and set(results["runs"]) == {2}
    assert (out / "results.parquet").exists()
    back = pd.read_parquet(out / "results.parquet")
    assert list(back.columns) == list(results.columns)
    rigid = results[results["scale_rate"] == 0.0]
    assert rigid["distortion_mean"].abs().max() < 1e-6
    # speed = 0.01 * seed for seeds 1 and 2: mean 0.015, sample std 0.00707.
    assert rigid["speed_mean"].tolist() == pytest.approx([0.015, 0.015], rel=1e-5)
    assert rigid["speed_std"].tolist() == pytest.approx([0.01 / math.sqrt(2)] * 2, rel=1e-4)
    assert results["distortion_norm"].max() == pytest.approx(1.0)
    assert (results["completed_rate"] == 1.0).all()
    assert results["time_shaping_mean"].tolist() == pytest.approx([10.0] * 4)
    # The hand value for 4 workers on a 0.7 m unit grid scaled by 1 + 0.01 * 20 s = 1.2:
    # ordered pair distances 0.7 * (8 + 4 sqrt 2), Y = 0.2 * that / 4.
    four = results[(results["scale_rate"] == 0.01) & (results["workers"] == 4)]
    assert four["distortion_mean"].iloc[0] == pytest.approx(0.2 * 0.7 * (8 + 4 * math.sqrt(2)) / 4)


def test_failed_run_is_reported_and_rerun(tmp_path, capsys):
    path = _synthetic_sweep(tmp_path / "f.toml", """
        [[grid]]
        fail = [true, false]
        crash = [false]
        [[grid]]
        crash = [true]
    """)
    out = tmp_path / "out"
    rc = cli_main(["sweep", str(path), "--jobs", "1", "--out", str(out)])
    assert rc == 1
    assert len(list((out / "runs").iterdir())) == 3
    failed = [p for p in (out / "runs").iterdir() if (p / "failed.txt").exists()]
    assert len(failed) == 1 and "synthetic failure" in (failed[0] / "failed.txt").read_text()
    assert len(pd.read_csv(out / "runs.csv")) == 1
    assert cli_main(["report", str(out)]) == 0
    assert "RuntimeError: synthetic failure" in (out / "report.md").read_text()
    capsys.readouterr()
    assert cli_main(["sweep", str(path), "--out", str(out), "--dry-run"]) == 0
    listed = capsys.readouterr()
    states = sorted(line.split("\t")[1] for line in listed.out.splitlines())
    assert states[0].startswith("failed: runs again (RuntimeError: synthetic failure)")
    assert states[1].startswith("finished, ")
    assert states[2] == "started, no checkpoint (running, or runs again from the start)"  # the crash
    assert "3 runs: 1 finished, 0 with a checkpoint, 2 to run again, 0 to run" in listed.err


def test_cli_rejects_bad_jobs(tmp_path, capsys):
    path = tmp_path / "s.toml"
    path.write_text('[fixed]\nmission = "m"\n')
    assert cli_main(["sweep", str(path), "--jobs", "0", "--out", str(tmp_path / "o")]) == 2
    assert "--jobs" in capsys.readouterr().err


def test_only_selects_runs_and_names_bad_fields(tmp_path, capsys):
    path = tmp_path / "s.toml"
    path.write_text(textwrap.dedent("""
        seeds = [1, 2]
        [[grid]]
        mission = ["a", "b", "c"]
    """))
    assert cli_main(["sweep", str(path), "--out", str(tmp_path / "o"), "--dry-run",
                     "--only", "mission=a,c", "--only", "seed=2"]) == 0
    lines = capsys.readouterr().out.splitlines()
    names = [line.split("\t")[0] for line in lines]
    assert len(names) == 2 and all("seed-2" in n for n in names)
    assert all(line.endswith("\tto run") for line in lines)  # nothing in the out dir yet
    assert cli_main(["sweep", str(path), "--out", str(tmp_path / "o"), "--only", "shape=x"]) == 2
    assert "fields of these runs: mission, seed" in capsys.readouterr().err


def test_set_adds_a_field_to_every_run(tmp_path, capsys):
    path = tmp_path / "s.toml"
    path.write_text('seeds = [1]\n[[grid]]\nmission = ["a", "b"]\n')
    sweep = sweepspec.load_sweep(path, overrides={"robot": "holonomic", "max_time": 60.0})
    assert all(r.params["robot"] == "holonomic" and r.params["max_time"] == 60.0
               for r in sweep.runs)
    assert cli_main(["sweep", str(path), "--out", str(tmp_path / "o"), "--set", "novalue"]) == 2
    assert "--set" in capsys.readouterr().err


def _gone(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0]
    except FileNotFoundError:
        return True
    return state == "Z"  # exited, waiting for a parent that is itself gone to be reaped


def test_ctrl_c_keeps_finished_runs_and_stops_the_children(tmp_path):
    """SIGINT to `smartswarm sweep` mid-run: exit 130, the finished run tabulated, no child left."""

    path = _synthetic_sweep(tmp_path / "i.toml", """
        [[grid]]
        hang = [false, true]
    """)
    out = tmp_path / "out"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(Path(__file__).parent), *sys.path]))
    proc = subprocess.Popen([sys.executable, "-m", "deploy.cli", "sweep", str(path), "--jobs", "2",
                             "--out", str(out)], env=env, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60.0
    pid_files: list[Path] = []
    while time.monotonic() < deadline:
        pid_files = list(out.glob("runs/*/hang.pid"))
        if pid_files and list(out.glob("runs/*/summary.json")):
            break
        time.sleep(0.1)
    assert pid_files, "the hanging run never started"
    hung = int(pid_files[0].read_text())
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "interrupted; 1 finished run(s)" in err
    assert len(pd.read_csv(out / "runs.csv")) == 1
    deadline = time.monotonic() + 10.0
    while not _gone(hung) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert _gone(hung), "the interrupted run's process is still alive"


def test_a_run_finished_meanwhile_by_another_sweep_is_kept(tmp_path):
    """Two sweeps on one out dir: a run the other finished after this one started is not rerun."""

    others, calls = tmp_path / "others.json", tmp_path / "calls.txt"
    path = _synthetic_sweep(tmp_path / "m.toml", f"""
        calls_file = "{calls}"
        finish_others_from = "{others}"
        [[grid]]
        scale_rate = [0.0, 0.01]
    """)
    sweep = sweepspec.load_sweep(path)
    others.write_text(json.dumps({s.name: s.params for s in sweep.runs}))
    log = io.StringIO()
    counts = run_sweep(sweep, tmp_path / "out", jobs=1, stream=log)
    assert (counts["ran"], counts["skipped"]) == (1, 1)
    assert len(calls.read_text().split()) == 1
    assert "finished meanwhile by another sweep, kept" in log.getvalue()
    assert len(write_tables(tmp_path / "out")) == 2


def test_a_run_killed_with_its_sweep_goes_on_from_its_checkpoint(tmp_path, capsys):
    """SIGKILL to a whole sweep mid-run (a machine or session gone): the next sweep resumes the
    run from its last checkpoint, and the run is the one an uninterrupted sweep records."""
    from world import checkpoint
    from world.inprocess import run_inprocess
    from agents.missions import load_mission

    path = tmp_path / "c.toml"
    path.write_text('seeds = [1]\n[fixed]\nmission = "clover-50"\nmax_time = 40.0\n'
                    'checkpoint_every = 10.0\n')
    sweep = sweepspec.load_sweep(path)
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "deploy.cli", "sweep", str(path), "--out", str(out)],
                            stderr=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                            start_new_session=True)
    ckpt = out / "runs" / sweep.runs[0].name / checkpoint.FILE
    deadline = time.monotonic() + 240.0
    step = 0
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            if ckpt.exists():
                step = checkpoint.header(str(ckpt.parent))["step"]
                if step >= 200:
                    break
            time.sleep(0.1)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=60)
    assert step >= 200, "no checkpoint past 20 s before the sweep ended"
    assert not (ckpt.parent / "summary.json").exists()
    capsys.readouterr()
    assert cli_main(["sweep", str(path), "--out", str(out), "--dry-run"]) == 0
    listed = capsys.readouterr()
    assert listed.out == (f"{sweep.runs[0].name}\tcheckpoint at {step * 0.1:.1f} of 40 s simulated "
                          "(running, or goes on from it)\n")
    assert "1 runs: 0 finished, 1 with a checkpoint, 0 to run again, 0 to run" in listed.err

    counts = run_sweep(sweepspec.load_sweep(path), out, jobs=1, stream=io.StringIO())
    assert counts["ran"] == 1 and counts["failed"] == 0
    summary = json.loads((ckpt.parent / "summary.json").read_text())
    assert summary["resumed"] == 1 and summary["steps"] == 400
    cfg = load_mission("clover-50", max_time=40.0, checkpoint_every=10.0).run_config(1)
    straight = run_inprocess(cfg, str(tmp_path / "straight"))
    assert summary["trajectory_sha256"] == straight["trajectory_sha256"]
    assert cli_main(["sweep", str(path), "--out", str(out), "--dry-run"]) == 0
    assert capsys.readouterr().out.split("\t")[1].startswith("finished, ")
