"""Real-time clock end to end: embedded zenoh router, the world and robot host processes, each
host stepping on its own 10 Hz wall clock (``"clock": "realtime"``)."""
import json
import os
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from deploy.supervisor import run

from integration_helpers import PROBE, probe_config, processes_mentioning, wait_for

pytestmark = pytest.mark.integration
HERE = os.path.dirname(PROBE)


def _events(path, kind):
    return [e for e in map(json.loads, open(path)) if e["kind"] == kind]


def test_realtime_swarm_hears_only_neighbours_in_range(tmp_path):
    cfg = probe_config(n=10, max_time=3.0, rng_range=1.0)
    cfg["clock"] = "realtime"
    for r in cfg["robots"]:
        r["script"] = os.path.join(HERE, "rt_probe.py")
    s = run(cfg, str(tmp_path))
    assert s["completed"] and s["reason"] == "max_time" and s["clock"] == "realtime"
    assert s["steps"] == 30 and s["lost"] == [] and s["errors"] == 0
    # Every robot stepped on its own clock for about the 3 s of the run, misses counted.
    assert sorted(s["deadline_misses_by_robot"]) == sorted(str(i) for i in range(10))
    assert 200 <= s["robot_periods"] <= 400
    assert s["robot_steps"] + s["deadline_misses"] == s["robot_periods"]
    assert s["missed_deadline_pct"] == pytest.approx(100 * s["deadline_misses"] / s["robot_periods"], abs=1e-3)
    assert 3.0 <= s["wall_seconds"] < 10.0  # real time: the world did not run ahead

    # Neighbours: each one a robot perceived was within range (1 m) shortly before, at the
    # distance it measured; each beacon it heard came from a robot within range too.
    traj = pd.read_csv(tmp_path / "trajectory.csv")
    assert sorted(set(traj.step)) == list(range(31))  # record_every 1: every world period
    pos = {(int(r.step), int(r.id)): (r.x, r.y) for r in traj.itertuples()}

    def true_dist(step, a, b):
        return [float(np.hypot(pos[(t, a)][0] - pos[(t, b)][0], pos[(t, a)][1] - pos[(t, b)][1]))
                for t in range(max(0, step - 5), step + 1) if (t, a) in pos]

    seen = heard = 0
    for ev in _events(tmp_path / "events.jsonl", "nbr"):
        me, step = ev["robot"], ev["step"]
        for j, d in zip(ev["ids"], ev["dist"]):
            assert d <= 1.0 + 1e-5, f"robot {me} perceived {j} at {d} m"
            assert min(abs(x - d) for x in true_dist(step, me, j)) < 1e-4
            seen += 1
        for j in ev["heard"]:
            assert min(true_dist(step, me, j)) <= 1.0 + 1e-5, f"robot {me} heard {j} out of range"
            heard += 1
    assert seen > 100 and heard > 100  # they did perceive and hear each other
    # ... and not everyone: some pairs are farther than 1 m apart all along.
    far = [(a, b) for a in range(10) for b in range(a + 1, 10)
           if min(true_dist(30, a, b) + true_dist(3, a, b)) > 1.2]
    perceived = {(min(e["robot"], j), max(e["robot"], j))
                 for e in _events(tmp_path / "events.jsonl", "nbr") for j in e["ids"]}
    assert far and not set(far) & perceived
    wait_for(lambda: processes_mentioning(str(tmp_path)) == [], 10, "every child to exit")


def test_realtime_missed_deadlines_are_counted_and_reported(tmp_path):
    cfg = probe_config(n=4, max_time=4.0)
    cfg["clock"] = "realtime"
    for r in cfg["robots"]:
        r["script"] = os.path.join(HERE, "rt_sleeper.py")
    cfg["robots"][2]["role"] = "sleeper"
    s = run(cfg, str(tmp_path))
    assert s["completed"] and s["steps"] == 40 and s["lost"] == []
    by_robot = s["deadline_misses_by_robot"]
    assert by_robot["2"] >= 9  # a 1 s step: its own deadline and about nine skipped periods
    assert s["deadline_misses"] >= by_robot["2"] and s["missed_deadline_pct"] > 0
    missed = [e for e in _events(tmp_path / "events.jsonl", "deadline_missed") if e["robot"] == 2]
    assert missed and max(e["total"] for e in missed) == by_robot["2"]
    assert 0 < s["missed_deadline_pct"] <= 100 and s["deadline_misses"] <= s["robot_periods"]
    assert max(e["late"] for e in missed) >= 0.8  # s past the deadline of the hung step
    wait_for(lambda: processes_mentioning(str(tmp_path)) == [], 10, "every child to exit")


def test_bad_clock_value_is_a_one_line_error():
    p = subprocess.run([sys.executable, "-m", "deploy", "run", "--clock", "wallclock",
                        "--script", PROBE, "--workers", "2"], capture_output=True, text=True,
                       timeout=60)
    assert p.returncode == 2
    assert p.stderr.strip().count("\n") == 0 and "--clock: 'wallclock'" in p.stderr
    assert "lockstep, realtime" in p.stderr
