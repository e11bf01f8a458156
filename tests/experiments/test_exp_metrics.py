"""Metrics against values computed by hand on tiny synthetic recordings."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from synthrec import moving_swarm, write_recording
from world import metrics

TIMELINE = [(0.0, "task_allocation"), (10.0, "shaping_setup"), (50.0, "shaping"),
            (120.0, "movement")]


def test_rigid_translation_has_zero_distortion_and_known_speed(tmp_path):
    out = write_recording(tmp_path / "r", workers=9, guides=4, steps=2000, timeline=TIMELINE,
                          xy=moving_swarm(9, 4, t_move=120.0, speed=0.01))
    d = metrics.summarize(out)["distortion"]
    assert d["t_s"] == pytest.approx(120.0)
    assert d["t_f"] == pytest.approx(200.0)
    assert d["raw"] == pytest.approx(0.0, abs=1e-6)
    assert metrics.run_metrics(out)["speed"] == pytest.approx(0.01, rel=1e-6)


def test_uniform_scaling_of_unit_square_gives_hand_computed_distortion(tmp_path):
    # Four workers on a unit square: ordered-pair distances sum to 8 + 4*sqrt(2); scaling by
    # 1.5 changes each by half of itself, so Y = 0.5 * (8 + 4*sqrt(2)) / 4 = 1 + sqrt(2)/2.
    square = np.array([[0, 0], [1, 0], [0, 1], [1, 1]], dtype=float)

    def xy(t):
        s = 1.0 + 0.5 * max(0.0, t - 100.0) / 100.0
        return np.vstack([square * s, [[5.0, 5.0]]])

    out = write_recording(tmp_path / "r", workers=4, guides=1, steps=2000, xy=xy,
                          timeline=[(0.0, "shaping"), (100.0, "movement")])
    assert metrics.summarize(out)["distortion"]["raw"] == pytest.approx(1 + math.sqrt(2) / 2)



def test_multi_shape_mission_gets_distortion_per_stage(tmp_path):
    # Stage 0 translates the unit square rigidly (Y 0); between the stages it is reshaped
    # (scaled by 1.5 during stage 1's setup, 40-60 s); stage 1 translates it rigidly again.
    # Per stage Y is 0; over the whole run it is the scaling's 1 + sqrt(2)/2.
    square = np.array([[0, 0], [1, 0], [0, 1], [1, 1]], dtype=float)

    def xy(t):
        s = 1.0 + 0.5 * min(1.0, max(0.0, t - 40.0) / 20.0)
        return np.vstack([square * s + [0.01 * t, 0.0], [[5.0, 5.0]]])

    out = write_recording(tmp_path / "r", workers=4, guides=1, steps=1000, xy=xy,
                          timeline=[(0.0, "task_allocation", 0), (10.0, "movement"),
                                    (40.0, "task_allocation", 1), (45.0, "shaping_setup"),
                                    (70.0, "movement")])
    d = metrics.summarize(out)["distortion"]
    assert (d["t_s"], d["raw"]) == (pytest.approx(10.0), pytest.approx(1 + math.sqrt(2) / 2))
    stages = d["stages"]
    assert [(st["stage"], st["t_s"], st["t_f"]) for st in stages] == [
        (0, pytest.approx(10.0), pytest.approx(40.0)), (1, pytest.approx(70.0), pytest.approx(100.0))]
    assert [st["raw"] for st in stages] == [pytest.approx(0.0, abs=1e-6)] * 2
    # A single-stage recording has no per-stage list.
    single = write_recording(tmp_path / "s", workers=4, guides=1, steps=200, xy=xy,
                             timeline=[(0.0, "task_allocation", 0), (10.0, "movement")])
    assert "stages" not in metrics.summarize(single)["distortion"]

def test_one_worker_moving_away_gives_hand_computed_distortion(tmp_path):
    # Worker 2 goes from (0, 1) to (0, 2): d02 1 -> 2, d12 sqrt2 -> sqrt5, d01 unchanged.
    def xy(t):
        y2 = 1.0 + min(1.0, max(0.0, t - 10.0) / 10.0)
        return np.array([[0, 0], [1, 0], [0, y2], [9, 9]], dtype=float)

    out = write_recording(tmp_path / "r", workers=3, guides=1, steps=300, xy=xy,
                          timeline=[(10.0, "movement")])
    want = 2 * (1 + math.sqrt(5) - math.sqrt(2)) / 3
    assert metrics.summarize(out)["distortion"]["raw"] == pytest.approx(want)


def test_distortion_function_counts_ordered_pairs():
    a = np.array([[0.0, 0.0], [3.0, 0.0]])
    b = np.array([[0.0, 0.0], [5.0, 0.0]])
    assert metrics.distortion(a, b) == pytest.approx(2 * 2.0 / 2)
    with pytest.raises(ValueError):
        metrics.distortion(a, b[:1])


def test_state_seconds_from_known_events(tmp_path):
    out = write_recording(tmp_path / "r", workers=4, guides=2, steps=2000, timeline=TIMELINE,
                          xy=moving_swarm(4, 2, t_move=120.0))
    assert metrics.summarize(out)["states"] == pytest.approx(
        {"task_allocation": 10.0, "shaping_setup": 40.0, "shaping": 70.0, "movement": 80.0})


def test_staggered_guides_first_enter_to_last_leave(tmp_path):
    # Guide 4 enters shaping at 50 s, guide 5 at 53 s; both leave for movement at 120/121 s.
    extra = [
        {"step": 500, "time": 50.0, "robot": 4, "kind": "status", "state": "shaping"},
        {"step": 530, "time": 53.0, "robot": 5, "kind": "status", "state": "shaping"},
        {"step": 1200, "time": 120.0, "robot": 4, "kind": "status", "state": "movement"},
        {"step": 1210, "time": 121.0, "robot": 5, "kind": "status", "state": "movement"},
    ]
    out = write_recording(tmp_path / "r", workers=4, guides=2, steps=2000, extra_events=extra,
                          timeline=[(0.0, "task_allocation")], xy=moving_swarm(4, 2, t_move=121))
    s = metrics.summarize(out)
    assert s["states"]["task_allocation"] == pytest.approx(53.0)  # until guide 5 leaves it
    assert s["states"]["shaping"] == pytest.approx(71.0)          # 50 .. 121
    assert s["states"]["movement"] == pytest.approx(80.0)         # 120 .. 200
    assert s["distortion"]["t_s"] == pytest.approx(121.0)         # both in movement


def test_no_movement_phase_gives_no_distortion(tmp_path):
    out = write_recording(tmp_path / "r", workers=4, guides=2, steps=100, completed=False,
                          reason="timeout", timeline=[(0.0, "task_allocation")],
                          xy=moving_swarm(4, 2, t_move=1e9))
    row = metrics.run_metrics(out)
    assert math.isnan(row["distortion"]) and math.isnan(row["speed"])
    assert (row["completed"], row["reason"]) == (False, "timeout")
    # never-entered states are "no value", not "took 0 s"
    states = metrics.summarize(out)["states"]
    assert states["task_allocation"] == pytest.approx(10.0) and states["movement"] is None
    assert math.isnan(row["time_movement"]) and row["time_task_allocation"] == pytest.approx(10.0)


def test_completion_inferred_without_summary(tmp_path):
    out = write_recording(tmp_path / "r", workers=4, guides=2, steps=100, timeline=TIMELINE[:1],
                          xy=moving_swarm(4, 2, t_move=1e9))
    (out / "summary.json").unlink()
    assert metrics.completion(metrics.load_recording(out)) == (True, "done")


def test_fault_events_are_counted(tmp_path):
    extra = [{"step": 5, "time": 0.5, "robot": 1, "kind": "lost"},
             {"step": 6, "time": 0.6, "robot": 2, "kind": "error", "text": "boom"}]
    out = write_recording(tmp_path / "r", workers=4, guides=2, steps=100, extra_events=extra,
                          timeline=TIMELINE[:1], xy=moving_swarm(4, 2, t_move=1e9))
    row = metrics.run_metrics(out)
    assert (row["n_lost"], row["n_error"], row["n_fault"]) == (1, 1, 0)


def test_malformed_events_line_is_a_one_line_error(tmp_path):
    out = write_recording(tmp_path / "r", workers=2, guides=1, steps=10, timeline=TIMELINE[:1],
                          xy=moving_swarm(2, 1, t_move=1e9))
    with open(out / "events.jsonl", "a") as fh:
        fh.write("{not json\n")
    with pytest.raises(metrics.RecordingError, match="events.jsonl: line"):
        metrics.load_recording(out)


def test_normalize_by_largest():
    assert metrics.normalize([1.0, 4.0, float("nan"), 2.0])[:2] == [0.25, 1.0]
    assert metrics.normalize([0.0, 0.0]) == [0.0, 0.0]


def test_malformed_trajectory_is_a_one_line_error(tmp_path):
    out = write_recording(tmp_path / "r", workers=2, guides=1, steps=10, timeline=TIMELINE[:1],
                          xy=moving_swarm(2, 1, t_move=1e9))
    with open(out / "trajectory.csv", "a") as fh:
        fh.write("10,1.0,zz,0,0,0\n")
    with pytest.raises(metrics.RecordingError, match="trajectory.csv"):
        metrics.load_recording(out)


def test_metrics_are_over_the_survivors(tmp_path):
    # Guide 5 is lost at 30 s in shaping_setup, worker 3 at 15 s (then it drifts away, as a
    # dead robot's last recorded poses may): neither counts in the state times, in "every
    # guide in movement" or in the workers' distortion.
    def xy(t):
        w3 = [9.0 + max(0.0, t - 10.0), 9.0]
        return np.array([[0, 0], [1, 0], [0, 1], w3, [5, 5], [6, 6]], dtype=float)

    extra = [
        {"step": 150, "time": 15.0, "robot": 3, "kind": "lost", "host": "h3", "why": "x"},
        {"step": 300, "time": 30.0, "robot": 5, "kind": "lost", "host": "h5", "why": "x"},
        {"step": 1200, "time": 120.0, "robot": 4, "kind": "status", "state": "movement"},
    ]
    out = write_recording(tmp_path / "r", workers=4, guides=2, steps=2000, xy=xy,
                          extra_events=extra, completed=False, reason="timeout",
                          timeline=[(0.0, "task_allocation"), (10.0, "shaping_setup")])
    s = metrics.summarize(out)
    assert s["states"]["shaping_setup"] == pytest.approx(110.0)  # guide 4's 10 .. 120
    assert s["states"]["movement"] == pytest.approx(80.0)
    assert s["distortion"]["t_s"] == pytest.approx(120.0)  # the surviving guide is in movement
    assert s["distortion"]["raw"] == pytest.approx(0.0, abs=1e-9)  # workers 0..2 kept still
    assert metrics.lost_times(metrics.load_recording(out)) == {3: 15.0, 5: 30.0}


def _arrived(guides, workers, events):
    """Status events: every guide arrives at (stage, goal) at time t, for (t, stage, goal)."""
    return [{"step": int(round(t / 0.1)), "time": t, "robot": g, "kind": "status",
             "phase": "arrived", "stage": stage, "goal": goal}
            for t, stage, goal in events for g in range(workers, workers + guides)]


@pytest.mark.parametrize("end_x, along, word", [(11.6, 1.6, "past"), (8.0, -2.0, "short of")])
def test_a_formation_past_or_short_of_its_goal_is_not_completed_and_the_reason_says_which(
        tmp_path, end_x, along, word):
    """Workers from centroid (0, 0) at movement to (end_x, 0.3) when the guides reach the goal
    (10, 0): 1.6 m past it or 2 m short, 0.3 m aside; the tolerance is 0.5 m."""
    w, g = 9, 2
    base = np.vstack([np.zeros((w, 2)), [[-2.0, 1.0], [-2.0, -1.0]]])
    shift = lambda t: np.array([0.0, 0.0]) if t < 20.0 else \
        np.array([end_x, 0.3]) * min(1.0, (t - 20.0) / 20.0)
    run = write_recording(tmp_path / "r", workers=w, guides=g, steps=400,
                          timeline=[(0.0, "shaping"), (20.0, "movement")],
                          xy=lambda t: base + shift(t),
                          extra_events=_arrived(g, w, [(40.0, 0, 0)]),
                          params={"arrival_tolerance": 0.5,
                                  "stage": [{"shape": "clover", "targets": [[10.0, 0.0]]}]})
    arr = metrics.arrival(metrics.load_recording(run))
    assert arr["goals"][0]["along"] == pytest.approx(along, abs=1e-6)
    assert arr["error"] == pytest.approx(math.hypot(end_x - 10.0, 0.3), abs=1e-6)
    assert arr["along"] == arr["goals"][0]["along"] and arr["tolerance"] == 0.5
    out = metrics.summarize(run)
    assert out["completed"] is False
    assert out["reason"].startswith(f"formation {word} a goal: the workers' centroid ended "
                                    f"{arr['error']:.2f} m from it, {abs(along):.2f} m "), out
    assert metrics.run_metrics(run)["arrival_along"] == pytest.approx(along, abs=1e-6)


def test_a_later_goals_way_starts_at_the_previous_goal(tmp_path):
    """Goals (5, 0) then (5, 5): at the second the workers stand at (5.2, 4.0), 1 m short along
    the way from (5, 0), 0.2 m aside; the first goal was met exactly."""
    w, g = 4, 2
    base = np.vstack([np.zeros((w, 2)), [[-2.0, 1.0], [-2.0, -1.0]]])
    pos = lambda t: [0.0, 0.0] if t < 22.0 else [5.0, 0.0] if t < 30.0 else [5.2, 4.0]
    run = write_recording(tmp_path / "r", workers=w, guides=g, steps=400,
                          timeline=[(0.0, "shaping"), (20.0, "movement")],
                          xy=lambda t: base + np.array(pos(t)),
                          extra_events=_arrived(g, w, [(25.0, 0, 0), (35.0, 0, 1)]),
                          params={"arrival_tolerance": 0.5, "stage": [
                              {"shape": "clover", "targets": [[5.0, 0.0], [5.0, 5.0]]}]})
    arr = metrics.arrival(metrics.load_recording(run))
    assert [gl["along"] for gl in arr["goals"]] == [pytest.approx(0.0, abs=1e-9),
                                                    pytest.approx(-1.0, abs=1e-6)]
    assert arr["along"] == pytest.approx(-1.0, abs=1e-6)


def test_a_goal_not_every_guide_reached_has_no_arrival(tmp_path):
    """One of two guides arrived when the run stopped: no arrival error for that goal; a
    guide lost before the other arrived is not waited for."""
    w, g = 4, 2
    base = np.vstack([np.zeros((w, 2)), [[-2.0, 1.0], [-2.0, -1.0]]])
    params = {"arrival_tolerance": 0.5, "stage": [{"shape": "clover", "targets": [[5.0, 0.0]]}]}
    half = [e for e in _arrived(g, w, [(30.0, 0, 0)]) if e["robot"] == w]
    run = write_recording(tmp_path / "r", workers=w, guides=g, steps=400, completed=False,
                          reason="interrupted", timeline=[(0.0, "shaping"), (20.0, "movement")],
                          xy=lambda t: base + np.array([5.0 if t > 25 else 0.0, 0.0]),
                          extra_events=half, params=params)
    rec = metrics.load_recording(run)
    assert metrics.goal_times(rec) == {} and metrics.arrival(rec)["error"] is None
    lost = half + [{"step": 200, "time": 20.0, "robot": w + 1, "kind": "lost"}]
    run2 = write_recording(tmp_path / "r2", workers=w, guides=g, steps=400, completed=False,
                           reason="interrupted", timeline=[(0.0, "shaping"), (20.0, "movement")],
                           xy=lambda t: base + np.array([5.0 if t > 25 else 0.0, 0.0]),
                           extra_events=lost, params=params)
    assert metrics.goal_times(metrics.load_recording(run2)) == {(0, 0): 30.0}
