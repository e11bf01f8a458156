"""The paper's metrics, computed from a run's ground-truth recording (CONTRACTS.md section 6).

A recording directory holds ``config.json``, ``robots.csv``, ``trajectory.csv``,
``events.jsonl`` and, once the run has ended, ``summary.json``. From it this module computes:

- time per guide state (s of simulated time): for each state, the union of the intervals during
  which at least one guide is in it. For a single-shape mission, where barriers make the guides
  change state together, this is "first guide to enter until last guide to leave"; for a
  multi-shape mission it sums the visits.
- distortion Υ (m): (1/N) Σ_i Σ_{j≠i} | ‖x_ij(t_s)‖ − ‖x_ij(t_f)‖ | over the N workers, with
  t_s the first time every guide is in "movement" and t_f the time the run completed (the end
  of the recording when it did not). Normalizing over a sweep is :func:`normalize`. A
  multi-shape mission also gets Υ per stage: stage k runs from the first guide's status with
  ``stage = k`` to the start of stage k + 1 (or t_f), and its Υ spans that stage's movement
  only, so it does not count the reshaping between stages as distortion.
- movement speed (m/s, the formation's): displacement of the worker centroid from t_s to
  t_f over t_f − t_s.
- arrival: for each goal, the distance (m) from the workers' centroid to it when the guides
  reached it; a run whose formation ended farther than the mission's ``arrival_tolerance``
  did not complete, whatever the guides did.
- completion and failure reasons, and counts of faults, errors, lost robots, missed deadlines.

Over the survivors: a robot the world declared lost (its ``lost`` event) leaves the state times
at the time it was lost, is not waited for by "every guide", and is not among the N workers.

:func:`summarize` gives the ``states`` and ``distortion`` fields of ``summary.json`` (the
recorder calls it when a run ends); :func:`run_metrics` gives one flat row per run for tables.
"""
from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable

import numpy as np
import pandas as pd
from scipy.spatial.distance import pdist

# The guide states of docs/algorithm.md, "Guides", in mission order; "done" is the terminal state.
GUIDE_STATES: tuple[str, ...] = ("task_allocation", "shaping_setup", "shaping", "movement")
DONE_STATE = "done"
# Event kinds counted in a run's row (CONTRACTS.md section 6).
FAULT_KINDS: tuple[str, ...] = ("fault", "error", "lost", "deadline_missed")


class RecordingError(ValueError):
    """A recording directory is missing a file or holds malformed data."""


@dataclass
class Recording:
    """A run's recording loaded into memory. Times in s, positions in m, angles in rad."""

    out_dir: Path
    config: dict[str, Any]
    roles: dict[int, str]                 # robot id -> role
    steps: np.ndarray                     # int64[k]: the recorded steps, ascending
    times: np.ndarray                     # float64[k]: their times (s)
    ids: np.ndarray                       # int64[n]: robot ids, ascending
    xy: np.ndarray                        # float64[k, n, 2]; NaN where a robot has no row
    theta: np.ndarray                     # float64[k, n]
    events: list[dict[str, Any]] = field(default_factory=list)
    summary: dict[str, Any] | None = None

    def ids_with_role(self, role: str) -> np.ndarray:
        return np.array([i for i in self.ids if self.roles.get(int(i)) == role], dtype=np.int64)

    def frame_index(self, t: float) -> int:
        """Index of the recorded frame nearest to time ``t`` (s); ties go to the earlier one."""
        if len(self.times) == 0:
            raise RecordingError("trajectory.csv: no rows")
        return int(np.argmin(np.abs(self.times - t)))

    def positions(self, t: float, robot_ids: Iterable[int]) -> np.ndarray:
        """Positions (m) of ``robot_ids`` at the recorded frame nearest to ``t``: float64[m, 2]."""
        cols = np.searchsorted(self.ids, np.asarray(list(robot_ids), dtype=np.int64))
        return self.xy[self.frame_index(t)][cols]

    @property
    def end_time(self) -> float:
        """Simulated time (s) at which the run ended (or the last thing recorded)."""
        if self.summary and isinstance(self.summary.get("sim_seconds"), (int, float)):
            return float(self.summary["sim_seconds"])
        last = [float(self.times[-1])] if len(self.times) else [0.0]
        last += [float(e.get("time", 0.0)) for e in self.events[-1:]]
        return max(last)


def load_recording(out_dir: str | Path, trajectory: bool = True) -> Recording:
    """Read a recording directory (CONTRACTS.md section 6) into a :class:`Recording`.
    ``trajectory=False``: the config, roles, events and summary only (no frames: what the
    guide-state metrics read, without parsing a trajectory of millions of rows)."""
    out = Path(out_dir)
    config = _read_json(out / "config.json")
    roles = _read_roles(out, config)
    if trajectory:
        steps, times, ids, xy, theta = _read_trajectory(out / "trajectory.csv")
    else:
        none = np.zeros(0)
        steps, times, ids = none.astype(np.int64), none, np.array(sorted(roles), dtype=np.int64)
        xy, theta = np.zeros((0, len(ids), 2)), np.zeros((0, len(ids)))
    events = _read_events(out / "events.jsonl")
    summary_path = out / "summary.json"
    summary = _read_json(summary_path) if summary_path.exists() else None
    return Recording(out, config, roles, steps, times, ids, xy, theta, events, summary)


def _read_json(path: Path) -> dict[str, Any]:
    try:
        with open(path, encoding="utf-8") as fh:
            data = json.load(fh)
    except FileNotFoundError:
        raise RecordingError(f"{path.name}: missing in {path.parent}") from None
    except json.JSONDecodeError as exc:
        raise RecordingError(f"{path.name}: not valid JSON ({exc.msg}, line {exc.lineno})") from None
    if not isinstance(data, dict):
        raise RecordingError(f"{path.name}: expected a JSON object")
    return data


def _read_roles(out: Path, config: dict[str, Any]) -> dict[int, str]:
    path = out / "robots.csv"
    if path.exists():
        with open(path, newline="", encoding="utf-8") as fh:
            return {int(row["id"]): str(row["role"]) for row in csv.DictReader(fh)}
    # Fall back on the run config, which lists every robot with its role.
    return {int(r["id"]): str(r["role"]) for r in config.get("robots", [])}


def _read_trajectory(path: Path):
    """Read trajectory.csv into dense frame arrays (one frame per recorded step)."""
    if not path.exists():
        raise RecordingError(f"trajectory.csv: missing in {path.parent}")
    try:  # pandas' C parser: a 1000-robot run has millions of rows
        frame_df = pd.read_csv(path, dtype=np.float64)
    except pd.errors.EmptyDataError:
        frame_df = pd.DataFrame()
    except ValueError as exc:
        raise RecordingError(f"trajectory.csv: malformed row ({exc})") from None
    if list(frame_df.columns) not in ([], ["step", "time", "id", "x", "y", "theta"]):
        raise RecordingError("trajectory.csv: expected columns step,time,id,x,y,theta")
    raw = frame_df.to_numpy()
    if raw.size == 0:
        empty = np.zeros(0)
        return empty.astype(np.int64), empty, empty.astype(np.int64), np.zeros((0, 0, 2)), np.zeros((0, 0))
    step_col = raw[:, 0].astype(np.int64)
    steps, frame = np.unique(step_col, return_inverse=True)
    ids, col = np.unique(raw[:, 2].astype(np.int64), return_inverse=True)
    times = np.zeros(len(steps))
    times[frame] = raw[:, 1]
    xy = np.full((len(steps), len(ids), 2), np.nan)
    theta = np.full((len(steps), len(ids)), np.nan)
    xy[frame, col, 0] = raw[:, 3]
    xy[frame, col, 1] = raw[:, 4]
    theta[frame, col] = raw[:, 5]
    return steps, times, ids, xy, theta


def _read_events(path: Path) -> list[dict[str, Any]]:
    if not path.exists():
        return []
    events = []
    with open(path, encoding="utf-8") as fh:
        for lineno, line in enumerate(fh, 1):
            line = line.strip()
            if not line:
                continue
            try:
                ev = json.loads(line)
            except json.JSONDecodeError:
                raise RecordingError(f"events.jsonl: line {lineno} is not valid JSON") from None
            if not isinstance(ev, dict) or "kind" not in ev:
                raise RecordingError(f"events.jsonl: line {lineno} lacks the field 'kind'")
            events.append(ev)
    events.sort(key=lambda e: (float(e.get("time", 0.0)), int(e.get("step", 0))))
    return events


# ---------------------------------------------------------------------------------------------
# Guide states


def state_intervals(rec: Recording, role: str = "guide") -> dict[int, list[tuple[str, float, float]]]:
    """Per robot of ``role``: its ``(state, enter_s, leave_s)`` intervals from status events.

    A robot that never left its last state is in it until the end of the run.
    """
    members = {int(i) for i, r in rec.roles.items() if r == role}
    current: dict[int, tuple[str, float]] = {}
    out: dict[int, list[tuple[str, float, float]]] = {i: [] for i in sorted(members)}
    for ev in rec.events:
        robot = ev.get("robot")
        if ev["kind"] != "status" or robot not in members or "state" not in ev:
            continue
        t, state = float(ev.get("time", 0.0)), str(ev["state"])
        prev = current.get(robot)
        if prev is not None and prev[0] == state:
            continue
        if prev is not None:
            out[robot].append((prev[0], prev[1], t))
        current[robot] = (state, t)
    end = rec.end_time
    for robot, (state, t) in current.items():
        out[robot].append((state, t, max(t, end)))
    # A lost robot's last state ends when it was lost: the dead do not count in the metrics.
    for robot, t_lost in lost_times(rec).items():
        if robot in out:
            out[robot] = [(s, a, min(b, t_lost)) for s, a, b in out[robot] if a < t_lost]
    return out


def lost_times(rec: Recording) -> dict[int, float]:
    """Robot id -> the time (s) the world declared it lost (its ``lost`` event)."""
    lost: dict[int, float] = {}
    for ev in rec.events:
        if ev["kind"] == "lost" and isinstance(ev.get("robot"), int):
            lost.setdefault(int(ev["robot"]), float(ev.get("time", 0.0)))
    return lost


def survivors(rec: Recording, ids: np.ndarray, t: float) -> np.ndarray:
    """Those of ``ids`` not lost at or before time ``t`` (s)."""
    lost = lost_times(rec)
    return np.array([i for i in ids if lost.get(int(i), math.inf) > t], dtype=np.int64)


def _union_length(intervals: list[tuple[float, float]]) -> float:
    total, cur_start, cur_end = 0.0, None, None
    for a, b in sorted(intervals):
        if cur_end is None or a > cur_end:
            if cur_end is not None:
                total += cur_end - cur_start
            cur_start, cur_end = a, b
        else:
            cur_end = max(cur_end, b)
    if cur_end is not None:
        total += cur_end - cur_start
    return total


def state_seconds(rec: Recording) -> dict[str, float | None]:
    """Seconds of simulated time spent in each guide state (see the module docs).

    Always holds the four states of docs/algorithm.md, "Guides" (None when no robot ever
    entered it, so a script without guide states, or a run that stopped early, is not read as
    "took 0 s"), plus any other non-terminal state a robot reported.
    """
    per_state: dict[str, list[tuple[float, float]]] = {s: [] for s in GUIDE_STATES}
    for intervals in state_intervals(rec).values():
        for state, a, b in intervals:
            if state != DONE_STATE:
                per_state.setdefault(state, []).append((a, b))
    return {s: round(_union_length(iv), 9) if iv else None for s, iv in per_state.items()}


def all_in_state_time(rec: Recording, state: str, start: float = 0.0,
                      end: float = math.inf) -> float | None:
    """First time (s) in [start, end) at which every guide is in ``state`` at once, or None."""
    intervals = state_intervals(rec)
    if not intervals:
        return None
    lost = lost_times(rec)
    # Candidate instants are entries into the state; check each in time order.
    entries = sorted(a for ivs in intervals.values() for s, a, _ in ivs
                     if s == state and start <= a < end)
    for t in entries:
        # Intervals are half-open [enter, leave); a zero-length last one still counts. Guides
        # lost by then are not waited for.
        if all(any(s == state and (a <= t < b or a == t == b) for s, a, b in ivs)
               for r, ivs in intervals.items() if lost.get(r, math.inf) > t):
            return t
    return None


# ---------------------------------------------------------------------------------------------
# Distortion and speed


def distortion(xy_s: np.ndarray, xy_f: np.ndarray) -> float:
    """Υ (m) between two snapshots of the same N workers (float[N, 2] each, same order).

    Υ = (1/N) Σ_i Σ_{j≠i} | ‖x_ij(t_s)‖ − ‖x_ij(t_f)‖ |; each unordered pair counts twice.
    """
    xy_s, xy_f = np.asarray(xy_s, dtype=np.float64), np.asarray(xy_f, dtype=np.float64)
    if xy_s.shape != xy_f.shape or xy_s.ndim != 2 or xy_s.shape[1] != 2:
        raise ValueError("distortion: both snapshots must be float[N, 2] of the same N")
    n = len(xy_s)
    if n < 2:
        return 0.0
    return float(2.0 * np.abs(pdist(xy_s) - pdist(xy_f)).sum() / n)


def normalize(values: Iterable[float]) -> list[float]:
    """Υ normalized to [0, 1] by the largest finite value among those compared (NaN kept)."""
    vals = [float(v) if v is not None else math.nan for v in values]
    finite = [v for v in vals if math.isfinite(v)]
    top = max(finite, default=0.0)
    return [v / top if math.isfinite(v) and top > 0 else (0.0 if math.isfinite(v) else math.nan)
            for v in vals]


def completion_time(rec: Recording) -> float:
    """t_f (s): when the run completed; the end of the recording if it did not."""
    return rec.end_time


def _distortion_window(rec: Recording) -> tuple[float | None, float]:
    return all_in_state_time(rec, "movement"), completion_time(rec)


def stage_starts(rec: Recording) -> list[float]:
    """Start time (s) of each mission stage, in stage order: the first guide status event
    carrying ``stage = k``. One entry (0.0) for a recording without stage fields."""
    guides = {int(i) for i, r in rec.roles.items() if r == "guide"}
    first: dict[int, float] = {}
    for ev in rec.events:
        if ev["kind"] == "status" and ev.get("robot") in guides and isinstance(ev.get("stage"), int):
            first.setdefault(int(ev["stage"]), float(ev.get("time", 0.0)))
    starts = [first[k] for k in sorted(first)]
    return starts if len(starts) > 1 else [0.0]


def _workers_distortion(rec: Recording, t_s: float | None, t_f: float) -> float | None:
    workers = survivors(rec, rec.ids_with_role("worker"), t_f)
    if t_s is None or len(workers) == 0:
        return None
    a, b = rec.positions(t_s, workers), rec.positions(t_f, workers)
    keep = ~(np.isnan(a).any(axis=1) | np.isnan(b).any(axis=1))
    return distortion(a[keep], b[keep])


def distortion_of(rec: Recording) -> dict[str, Any]:
    """``{"raw", "t_s", "t_f"}``: Υ (m) of the workers between t_s and t_f (raw None if no t_s).

    A multi-shape mission adds ``"stages"``: ``[{"stage", "raw", "t_s", "t_f"}, ...]``, Υ of
    each stage's own movement phase (see the module docs).
    """
    t_s, t_f = _distortion_window(rec)
    out: dict[str, Any] = {"raw": _workers_distortion(rec, t_s, t_f), "t_s": t_s, "t_f": t_f}
    starts = stage_starts(rec)
    if len(starts) > 1:
        ends = starts[1:] + [t_f]
        out["stages"] = []
        for k, (a, b) in enumerate(zip(starts, ends)):
            s_k = all_in_state_time(rec, "movement", a, b)
            out["stages"].append({"stage": k, "raw": _workers_distortion(rec, s_k, b),
                                  "t_s": s_k, "t_f": b})
    return out


def movement_speed(rec: Recording) -> float | None:
    """Speed (m/s) of the worker centroid between t_s and t_f, or None without a movement phase."""
    t_s, t_f = _distortion_window(rec)
    workers = survivors(rec, rec.ids_with_role("worker"), t_f)
    if t_s is None or t_f <= t_s or len(workers) == 0:
        return None
    a = np.nanmean(rec.positions(t_s, workers), axis=0)
    b = np.nanmean(rec.positions(t_f, workers), axis=0)
    return float(np.hypot(*(b - a)) / (t_f - t_s))


# ---------------------------------------------------------------------------------------------
# Arrival: did the formation, not only the guides, reach each goal?


def goal_times(rec: Recording) -> dict[tuple[int, int], float]:
    """``{(stage, goal): t}``: when the last guide arrived at each goal every guide still in
    the run reached (s); a goal some guide never reached (a run stopped before it) is absent.

    From the guides' status fields ``phase = "arrived"``, ``stage`` and ``goal`` (status events
    carry only the fields that changed, so each guide's current values are tracked); a guide
    lost before the others arrived is not waited for."""
    guides = {int(i) for i, r in rec.roles.items() if r == "guide"}
    current: dict[int, dict[str, Any]] = {}
    first: dict[tuple[int, int], dict[int, float]] = {}
    for ev in rec.events:
        robot = ev.get("robot")
        if ev["kind"] != "status" or robot not in guides:
            continue
        st = current.setdefault(robot, {})
        st.update({k: ev[k] for k in ("phase", "stage", "goal") if k in ev})
        if st.get("phase") == "arrived" and isinstance(st.get("stage"), int) \
                and isinstance(st.get("goal"), int):
            first.setdefault((st["stage"], st["goal"]), {}).setdefault(robot, float(ev["time"]))
    lost = lost_times(rec)
    out = {}
    for key, per in sorted(first.items()):
        t = max(per.values())
        if all(g in per or lost.get(g, math.inf) <= t for g in guides):
            out[key] = t
    return out


def arrival(rec: Recording) -> dict[str, Any]:
    """The workers' centroid against each goal when the guides reached it.

    ``{"goals": [{"stage", "goal", "target", "time", "error", "along"}], "error", "along",
    "tolerance"}``: ``target`` the goal (m, world frame), ``time`` from :func:`goal_times`,
    ``error`` the distance (m) from the workers' centroid to the goal then, ``along`` its
    signed part (m) along the way to the goal (from the previous goal; for the first, from the
    workers' centroid when movement began): > 0 past the goal, < 0 short of it (None without
    a way). The top-level ``error`` is the largest (None when no goal was reached), ``along``
    that goal's, and ``tolerance`` the mission's ``arrival_tolerance`` (m; None for a run
    without one).
    """
    mission = rec.config.get("mission") or {}
    stages = mission.get("stage") or []
    workers = rec.ids_with_role("worker")
    t_s = all_in_state_time(rec, "movement")
    start = None
    if len(workers) and t_s is not None:
        start = np.nanmean(rec.positions(t_s, workers), axis=0)
    goals = []
    for (stage, goal), t in goal_times(rec).items():
        try:
            target = np.array([float(v) for v in stages[stage]["targets"][goal]])
        except (IndexError, KeyError, TypeError):
            continue
        err = along = None
        if len(workers):
            off = np.nanmean(rec.positions(t, workers), axis=0) - target
            err = round(float(np.hypot(*off)), 6)
            way = None if start is None else target - start
            if way is not None and np.hypot(*way) > 1e-9:
                along = round(float(off @ way / np.hypot(*way)), 6)
        goals.append({"stage": stage, "goal": goal, "target": target.tolist(), "time": t,
                      "error": err, "along": along})
        start = target
    reached = [g for g in goals if g["error"] is not None]
    worst = max(reached, key=lambda g: g["error"]) if reached else None
    tol = mission.get("arrival_tolerance")
    return {"goals": goals, "error": worst["error"] if worst else None,
            "along": worst["along"] if worst else None,
            "tolerance": float(tol) if isinstance(tol, (int, float)) else None}


def arrival_way(along: float | None) -> str:
    """``", X m short of it"`` or ``", X m past it"`` for a signed ``along`` (m), else ``""``."""
    if along is None:
        return ""
    return f", {abs(along):.2f} m {'short of it' if along < 0 else 'past it'}"


def arrival_reason(arr: dict[str, Any]) -> str:
    """Why a run whose workers' centroid ended beyond the tolerance from a goal did not
    complete (``arr`` from :func:`arrival`): short of the goal, or past it."""
    along = arr.get("along")
    where = ("formation off a goal" if along is None else
             "formation short of a goal" if along < 0 else "formation past a goal")
    return (f"{where}: the workers' centroid ended {arr['error']:.2f} m from it"
            f"{arrival_way(along)} along the way (arrival_tolerance {arr['tolerance']:g} m)")


# ---------------------------------------------------------------------------------------------
# Completion


def completion(rec: Recording) -> tuple[bool, str]:
    """(completed, reason). From summary.json when present; else inferred from done events."""
    if rec.summary is not None and "completed" in rec.summary:
        return bool(rec.summary["completed"]), str(rec.summary.get("reason", ""))
    finishers = set(rec.config.get("finish_roles", ["guide"]))
    members = {i for i, r in rec.roles.items() if r in finishers}
    done = {ev.get("robot") for ev in rec.events if ev["kind"] == "done"}
    if members and members <= done:
        return True, "done"
    return False, "unfinished"


def event_counts(rec: Recording) -> dict[str, int]:
    counts = {k: 0 for k in FAULT_KINDS}
    for ev in rec.events:
        if ev["kind"] in counts:
            counts[ev["kind"]] += 1
    return counts


def summarize(out_dir: str | Path) -> dict[str, Any]:
    """The metric fields of summary.json for a recording directory: ``states``,
    ``distortion``, ``arrival`` and ``formation_speed``; and ``completed: false`` with the
    reason when the guides finished but the workers' centroid ended farther than the
    mission's ``arrival_tolerance`` from a goal (short of it or past it,
    :func:`arrival_reason`)."""
    rec = load_recording(out_dir)
    out: dict[str, Any] = {"states": state_seconds(rec), "distortion": distortion_of(rec),
                           "arrival": arrival(rec), "formation_speed": movement_speed(rec)}
    arr = out["arrival"]
    if rec.summary and rec.summary.get("completed") and arr["error"] is not None \
            and arr["tolerance"] is not None and arr["error"] > arr["tolerance"]:
        out["completed"] = False
        out["reason"] = arrival_reason(arr)
    return out


def run_metrics(out_dir: str | Path) -> dict[str, Any]:
    """One flat row of metrics for a recorded run (units in the column names' docs below).

    Columns: ``completed`` (bool), ``reason``, ``workers``, ``guides``, ``sim_seconds`` (s),
    ``wall_seconds`` (s), ``time_<state>`` (s) per guide state, ``distortion`` (Υ, m),
    ``speed`` (m/s, the formation's), ``arrival_error`` and ``arrival_along`` (m,
    :func:`arrival`; the latter < 0 short of the goal, > 0 past it), and the counts
    ``n_fault``, ``n_error``, ``n_lost``, ``n_deadline_missed``.
    """
    rec = load_recording(out_dir)
    completed, reason = completion(rec)
    summary = rec.summary or {}
    row: dict[str, Any] = {
        "completed": completed,
        "reason": reason,
        "workers": int(sum(1 for r in rec.roles.values() if r == "worker")),
        "guides": int(sum(1 for r in rec.roles.values() if r == "guide")),
        "sim_seconds": float(rec.end_time),
        "wall_seconds": _float_or_nan(summary.get("wall_seconds")),
    }
    for state, secs in state_seconds(rec).items():
        row[f"time_{state}"] = _float_or_nan(secs)
    dist = distortion_of(rec)
    row["distortion"] = _float_or_nan(dist["raw"])
    row["t_s"] = _float_or_nan(dist["t_s"])
    row["t_f"] = _float_or_nan(dist["t_f"])
    row["speed"] = _float_or_nan(movement_speed(rec))
    arr = arrival(rec)
    row["arrival_error"] = _float_or_nan(arr["error"])
    row["arrival_along"] = _float_or_nan(arr["along"])
    for kind, n in event_counts(rec).items():
        row[f"n_{kind}"] = n
    return row


def _float_or_nan(v: Any) -> float:
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else math.nan
