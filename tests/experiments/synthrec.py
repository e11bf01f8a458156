"""Synthetic recordings in the format of CONTRACTS.md section 6, for the experiments' tests.

A recording is made from a position function ``xy(t) -> float[n, 2]`` (m, all robots, workers
first) and a timeline of guide states, so tests know by construction what the metrics must be.
"""
from __future__ import annotations

import csv
import hashlib
import json
from pathlib import Path
from typing import Callable

import numpy as np

from world.environment import environment

DT = 0.1


def grid_workers(n: int, spacing: float = 0.7) -> np.ndarray:
    """``n`` workers on a square grid (m), centred near the origin."""
    side = int(np.ceil(np.sqrt(n)))
    pts = np.array([(i % side, i // side) for i in range(n)], dtype=float) * spacing
    return pts - pts.mean(axis=0)


def write_recording(
    out_dir: Path,
    *,
    workers: int,
    guides: int,
    xy: Callable[[float], np.ndarray],
    timeline: list[tuple[float, str]],
    steps: int,
    record_every: int = 10,
    completed: bool = True,
    reason: str = "done",
    extra_events: list[dict] | None = None,
    params: dict | None = None,
) -> Path:
    """Write config.json, robots.csv, trajectory.csv, events.jsonl and summary.json.

    ``timeline`` is ``[(time_s, state), ...]``: every guide enters ``state`` at ``time_s``;
    an entry ``(time_s, state, stage)`` also gives the mission stage (multi-shape missions).
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    n = workers + guides
    roles = ["worker"] * workers + ["guide"] * guides
    config = {
        "version": 1, "run": out_dir.name, "seed": 1, "dt": DT, "max_time": steps * DT,
        "world": {"model": "holonomic", "radius": 0.0704, "vmax": 0.1, "range": 4.0,
                  "loss": 0.0, "range_noise": 0.0, "record_every": record_every, "deadline": 10.0},
        "finish_roles": ["guide"],
        "robots": [{"id": i, "role": roles[i], "script": "x:Y", "localization": roles[i] == "guide",
                    "x": 0.0, "y": 0.0, "theta": 0.0, "params": {}} for i in range(n)],
        "hosts": [{"name": "h0", "robots": list(range(n))}],
        "zenoh": {"connect": "tcp/127.0.0.1:7447"},
        "mission": params or {},
    }
    # what world.recording.write_config adds
    config["environment"] = environment()
    (out_dir / "config.json").write_text(json.dumps(config))
    with open(out_dir / "robots.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["id", "role", "localization", "host"])
        for i in range(n):
            w.writerow([i, roles[i], int(roles[i] == "guide"), "h0"])
    change_steps = {int(round(entry[0] / DT)) for entry in timeline}
    events = []
    for t, state, *stage in timeline:
        for g in range(workers, n):
            events.append({"step": int(round(t / DT)), "time": t, "robot": g, "kind": "status",
                           "state": state, **({"stage": stage[0]} if stage else {})})
    end_t = steps * DT
    if completed:
        for g in range(workers, n):
            events.append({"step": steps, "time": end_t, "robot": g, "kind": "done",
                           "reason": "done"})
    events += extra_events or []
    with open(out_dir / "events.jsonl", "w") as fh:
        for ev in events:
            fh.write(json.dumps(ev) + "\n")
    with open(out_dir / "trajectory.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["step", "time", "id", "x", "y", "theta"])
        for step in range(steps + 1):
            if step % record_every and step not in change_steps and step != steps:
                continue
            t = step * DT
            pos = np.asarray(xy(t), dtype=float)
            for i in range(n):
                w.writerow([step, f"{t:.6f}", i, f"{pos[i, 0]:.9f}", f"{pos[i, 1]:.9f}", "0.0"])
    digest = hashlib.sha256((out_dir / "trajectory.csv").read_bytes()).hexdigest()
    summary = {"completed": completed, "reason": reason, "sim_seconds": end_t, "steps": steps,
               "wall_seconds": 1.0, "robots": n, "robot_steps_per_second": n * steps,
               "trajectory_sha256": digest}
    (out_dir / "summary.json").write_text(json.dumps(summary))
    return out_dir


def moving_swarm(workers: int, guides: int, *, t_move: float, speed: float = 0.01,
                 scale_rate: float = 0.0) -> Callable[[float], np.ndarray]:
    """Positions: fixed until ``t_move``, then a translation along +x at ``speed`` (m/s) and,
    if ``scale_rate`` (1/s) is set, a uniform scaling of the workers about their centroid."""
    base = grid_workers(workers)
    gpos = np.array([[3.0 * np.cos(a), 3.0 * np.sin(a)]
                     for a in np.linspace(0, 2 * np.pi, guides, endpoint=False)])

    def xy(t: float) -> np.ndarray:
        tau = max(0.0, t - t_move)
        shift = np.array([speed * tau, 0.0])
        return np.vstack([base * (1.0 + scale_rate * tau) + shift, gpos + shift])

    return xy


def fake_runner(params: dict, out_dir: Path) -> dict:
    """A sweep runner that writes a synthetic recording instead of simulating.

    Workers scale about their centroid at ``params["scale_rate"]`` (1/s) during movement, so
    distortion grows with it; ``params["fail"]`` makes the run raise; every call appends the
    run's directory name to ``params["calls_file"]`` when given; ``params["crash"]`` kills the
    process; ``params["hang"]`` blocks until the process is killed (an interrupted long run).
    """
    if params.get("calls_file"):
        with open(params["calls_file"], "a") as fh:
            fh.write(Path(out_dir).name + "\n")
    if params.get("crash"):
        import os
        os._exit(3)  # the process dies without a word, as on a segfault or a kill
    if params.get("fail"):
        raise RuntimeError("synthetic failure")
    if params.get("finish_others_from"):  # another sweep on the same dir finishing runs meanwhile
        others = json.loads(Path(params["finish_others_from"]).read_text())
        for name, other in others.items():
            if name != Path(out_dir).name:
                fake_runner({**other, "finish_others_from": None, "calls_file": None},
                             Path(out_dir).parent / name)
                (Path(out_dir).parent / name / "run.json").write_text(
                    json.dumps({"name": name, "params": other}))
    if params.get("hang"):
        import os
        import threading
        Path(out_dir).mkdir(parents=True, exist_ok=True)
        (Path(out_dir) / "hang.pid").write_text(str(os.getpid()))
        threading.Event().wait()
    w, g = int(params.get("workers", 4)), int(params.get("guides", 2))
    write_recording(Path(out_dir), workers=w, guides=g, steps=400,
                    timeline=[(0.0, "task_allocation"), (5.0, "shaping_setup"),
                              (10.0, "shaping"), (20.0, "movement")],
                    xy=moving_swarm(w, g, t_move=20.0, speed=0.01 * params["seed"],
                                    scale_rate=float(params.get("scale_rate", 0.0))),
                    params=params)
    return json.loads((Path(out_dir) / "summary.json").read_text())
