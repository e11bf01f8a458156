"""The run's recording in its out dir (CONTRACTS.md section 6).

``config.json`` and ``robots.csv`` at the start; ``trajectory.csv`` (step, time s, id, x m,
y m, theta rad) and ``events.jsonl`` appended and flushed at every write, so the files are
readable after an interrupt or a crash; ``summary.json`` at the end. Number formatting is
fixed (6 decimals for poses) so that the same run gives the same bytes, hence the same
``trajectory_sha256``.
"""
from __future__ import annotations

import hashlib
import importlib
import io
import json
import os
from typing import Any

import numpy as np

from world.environment import environment

TRAJECTORY_HEADER = "step,time,id,x,y,theta\n"


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (bytes, bytearray)):
        return obj.hex()
    if isinstance(obj, (set, frozenset, tuple)):
        return list(obj)
    return str(obj)


def dumps(obj: Any) -> str:
    """Compact JSON with a fallback for numpy values, bytes and sets."""
    return json.dumps(obj, separators=(",", ":"), default=_jsonable, allow_nan=True)


def write_config(out_dir: str, config: dict) -> None:
    """Write ``config.json`` (the resolved run config, with the ``environment`` it runs in:
    :func:`world.environment.environment`), atomically: processes read it."""
    os.makedirs(out_dir, exist_ok=True)
    path = os.path.join(out_dir, "config.json")
    tmp = f"{path}.{os.getpid()}.tmp"
    with open(tmp, "w") as f:
        json.dump({**config, "environment": environment()}, f, indent=1, default=_jsonable)
        f.write("\n")
    os.replace(tmp, path)


class Recorder:
    """Appends trajectory rows and events to the out dir as the run goes."""

    def __init__(self, out_dir: str, config: dict, *, config_written: bool = False) -> None:
        self.out_dir = out_dir
        os.makedirs(out_dir, exist_ok=True)
        if not config_written:  # the world process reads the supervisor's config.json
            write_config(out_dir, config)
        host_of = {int(r): h["name"] for h in config.get("hosts", []) for r in h["robots"]}
        with open(os.path.join(out_dir, "robots.csv"), "w") as f:
            f.write("id,role,localization,host\n")
            for r in sorted(config["robots"], key=lambda r: int(r["id"])):
                loc = "true" if r.get("localization") else "false"
                f.write(f"{int(r['id'])},{r.get('role', 'worker')},{loc},{host_of.get(int(r['id']), '')}\n")
        self._traj = open(os.path.join(out_dir, "trajectory.csv"), "w", newline="")
        self._traj.write(TRAJECTORY_HEADER)
        self._traj.flush()
        self._events = open(os.path.join(out_dir, "events.jsonl"), "w")
        self.last_step: int | None = None

    def position(self) -> dict:
        """How far the recording has got (for a checkpoint): the streams' lengths in bytes
        and the last step recorded."""
        self._traj.flush()
        self._events.flush()
        return {"trajectory": self._traj.tell(), "events": self._events.tell(),
                "last_step": self.last_step}

    @classmethod
    def resume(cls, out_dir: str, position: dict) -> "Recorder":
        """The recorder of a run resumed from a checkpoint: the streams cut back to
        ``position`` (what was recorded after the checkpoint is recorded again) and appended
        to; ``robots.csv`` and ``config.json`` are the run's own."""
        rec = cls.__new__(cls)
        rec.out_dir = out_dir
        for name, key in (("trajectory.csv", "trajectory"), ("events.jsonl", "events")):
            with open(os.path.join(out_dir, name), "r+b") as f:
                f.truncate(int(position[key]))
        rec._traj = open(os.path.join(out_dir, "trajectory.csv"), "a", newline="")
        rec._events = open(os.path.join(out_dir, "events.jsonl"), "a")
        rec.last_step = position["last_step"]
        return rec

    def trajectory(self, step: int, time: float, ids: np.ndarray, xy: np.ndarray, theta: np.ndarray) -> None:
        """Append one row per robot for ``step`` (skipped if that step is already written)."""
        if self.last_step == step:
            return
        self.last_step = step
        n = len(ids)
        buf = io.StringIO()
        arr = np.column_stack([
            np.full(n, step, dtype=np.float64), np.full(n, time), ids.astype(np.float64),
            xy[:, 0], xy[:, 1], theta,
        ])
        np.savetxt(buf, arr, fmt=["%d", "%.3f", "%d", "%.6f", "%.6f", "%.6f"], delimiter=",")
        # "-0.000000" and "0.000000" are the same pose; normalise so digests do not differ.
        self._traj.write(buf.getvalue().replace("-0.000000", "0.000000"))
        self._traj.flush()

    def events(self, rows: list[dict]) -> None:
        """Append events (each a dict with step, time, robot, kind, ...)."""
        if not rows:
            return
        self._events.write("".join(dumps(r) + "\n" for r in rows))
        self._events.flush()

    def close(self) -> None:
        for f in (self._traj, self._events):
            if not f.closed:
                f.close()

    def finish(self, summary: dict) -> dict:
        """Close the streams, add digest and metrics, write ``summary.json``; returns it."""
        self.close()
        return write_summary(self.out_dir, summary)


def trajectory_sha256(out_dir: str) -> str:
    """sha256 of ``trajectory.csv``'s bytes."""
    h = hashlib.sha256()
    with open(os.path.join(out_dir, "trajectory.csv"), "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _metrics(out_dir: str) -> dict:
    """``world.metrics.summarize(out_dir)`` if the metrics module exists, else nothing."""
    try:
        metrics = importlib.import_module("world.metrics")
    except ModuleNotFoundError as exc:
        if exc.name != "world.metrics":
            raise
        return {}
    summarize = getattr(metrics, "summarize", None)
    if summarize is None:
        return {}
    try:
        return dict(summarize(out_dir) or {})
    except Exception as exc:  # metrics must never lose a finished run's summary
        return {"metrics_error": f"{type(exc).__name__}: {exc}"}


def write_summary(out_dir: str, summary: dict) -> dict:
    """Complete ``summary`` (digest, states, distortion) and write ``summary.json``."""
    out = dict(summary)
    out["trajectory_sha256"] = trajectory_sha256(out_dir)
    out.setdefault("states", None)
    out.setdefault("distortion", None)
    path = os.path.join(out_dir, "summary.json")
    # Written twice: the metrics may read the first version (completed, times).
    for extra in (None, "metrics"):
        if extra:
            found = _metrics(out_dir)
            if not found:
                break
            out.update(found)
        with open(path, "w") as f:
            json.dump(out, f, indent=1, default=_jsonable)
            f.write("\n")
    return out
