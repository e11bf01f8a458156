"""What the viewer shows of a recording or a live run, in compact form.

A page gets one JSON ``meta`` (robots, roles, the mission's shape targets and goals, the radio
range, the state labels, the recorded frame times, the summary) and the poses as packed
little-endian arrays: ``float32[k, n, 3]`` (x m, y m, theta rad) for k recorded frames of n
robots, and ``uint8[k, n]`` state codes (an index into ``meta["labels"]``; 0 = nothing
reported yet). A robot's label is its last reported ``status["state"]`` (guides) or, where a
robot reports none, its ``status["mode"]`` (workers that report one), as the replay GIF does.

Live frames (:func:`pack_frame`) are one message per frame: a 24-byte header
(``b"SSF1"``, uint32 step, float64 time s, uint32 n, uint32 flags), int32 ids[n],
float32[n, 3] poses, uint8 codes[n] (then zero padding to a multiple of 4 bytes).
"""
from __future__ import annotations

import bisect
import struct
from pathlib import Path
from typing import Any

import numpy as np

from world.metrics import GUIDE_STATES, Recording, load_recording

MAGIC = b"SSF1"
HEADER = struct.Struct("<4sIdII")
# The report's colours (deploy/experiments/figures.py, not imported: it loads matplotlib,
# a second of CPU at the start of every live run).
STATE_COLOURS = {"task_allocation": "#4c72b0", "shaping_setup": "#dd8452",
                 "shaping": "#55a868", "movement": "#c44e52", "done": "#8c8c8c"}
# A worker's mode, light, and dark while a guide is in sight (agents/worker.py's status).
GUIDE_IN_SIGHT = ", guide in sight"
STATE_COLOURS.update({"loose": "#a6cee3", "loose" + GUIDE_IN_SIGHT: "#1f78b4",
                      "shape": "#b2df8a", "shape" + GUIDE_IN_SIGHT: "#33a02c",
                      "rigid": "#cab2d6", "rigid" + GUIDE_IN_SIGHT: "#6a3d9a"})
CP_STIGMERGY = 1  # the stigmergy that carries the control parameters (agents.cp)


def label_of(status: dict[str, Any]) -> str:
    """The label a robot is coloured by: its state (a guide's), else its mode (a worker's,
    with :data:`GUIDE_IN_SIGHT` appended while ``guide_in_sight``), else ''."""
    v = status.get("state")
    if v is not None:
        return str(v)
    v = status.get("mode")
    if v is None:
        return ""
    return f"{v}{GUIDE_IN_SIGHT}" if status.get("guide_in_sight") else str(v)


class Labels:
    """State labels and their codes (0 = ''), in order of first appearance after the guide
    states (so the guide states keep their codes across runs)."""

    def __init__(self) -> None:
        self.names: list[str] = [""]
        self.code: dict[str, int] = {"": 0}
        for s in GUIDE_STATES:
            self.of(s)

    def of(self, label: str) -> int:
        c = self.code.get(label)
        if c is None:
            if len(self.names) >= 255:
                return 0  # uint8 codes: beyond 255 distinct labels, show as "none"
            c = self.code[label] = len(self.names)
            self.names.append(label)
        return c


def mission_overlay(config: dict[str, Any]) -> list[dict[str, Any]]:
    """Per stage of the config's mission: shape name, ``shape_targets`` ([angle rad,
    distance m] around the worker centroid) and ``goals`` ([x, y] m, world frame)."""
    out = []
    for st in (config.get("mission") or {}).get("stage") or []:
        out.append({"shape": st.get("shape"), "shape_targets": st.get("shape_targets") or [],
                    "goals": st.get("targets") or []})
    return out


def world_meta(config: dict[str, Any]) -> dict[str, Any]:
    w = config.get("world") or {}
    return {"radius": float(w.get("radius", 0.07)), "range": float(w.get("range", 4.0)),
            "dt": float(config.get("dt", 0.1))}


def base_meta(config: dict[str, Any], ids: list[int], roles: list[str]) -> dict[str, Any]:
    """The meta fields shared by recordings and live runs."""
    mission = config.get("mission") or {}
    return {"run": config.get("run", ""), "mission": mission.get("name", ""),
            "description": mission.get("description", ""), "ids": ids, "roles": roles,
            "world": world_meta(config), "stages": mission_overlay(config),
            "guide_states": list(GUIDE_STATES), "colours": STATE_COLOURS,
            "cp_stigmergy": CP_STIGMERGY}


class RecordingView:
    """A recording directory, loaded for the viewer (raises ``world.metrics.RecordingError``)."""

    def __init__(self, out_dir: str | Path) -> None:
        self.rec: Recording = load_recording(out_dir)
        rec = self.rec
        self.ids = [int(i) for i in rec.ids]
        self.col = {r: k for k, r in enumerate(self.ids)}
        self.roles = [rec.roles.get(r, "worker") for r in self.ids]
        self.labels = Labels()
        k, n = len(rec.steps), len(self.ids)
        codes = np.zeros((k, n), dtype=np.uint8)
        # Per robot its status events in time order: the merged status at any time.
        self.status_events: dict[int, list[dict[str, Any]]] = {r: [] for r in self.ids}
        self.other_events: dict[int, list[dict[str, Any]]] = {r: [] for r in self.ids}
        current = [""] * n
        merged: list[dict[str, Any]] = [{} for _ in range(n)]  # events carry the changed keys
        times = rec.times
        stage = np.zeros(k, dtype=np.int64)  # the mission stage the guides are at, per frame
        for ev in rec.events:
            r = ev.get("robot")
            if r not in self.col:
                continue
            if ev["kind"] != "status":
                self.other_events[r].append(ev)
                continue
            self.status_events[r].append(ev)
            c = self.col[r]
            merged[c].update(ev)
            lab = label_of(merged[c])
            if self.roles[c] == "guide" and isinstance(ev.get("stage"), int):
                f0 = int(np.searchsorted(times, float(ev.get("time", 0.0)) - 1e-9))
                stage[f0:] = np.maximum(stage[f0:], ev["stage"])
            if lab and lab != current[c]:
                current[c] = lab
                # the status holds from its step on: every frame at or after its time
                f0 = int(np.searchsorted(times, float(ev.get("time", 0.0)) - 1e-9))
                codes[f0:, c] = self.labels.of(lab)
        self.codes = codes
        self.stage = stage
        self._status_times = {r: [float(e.get("time", 0.0)) for e in evs]
                              for r, evs in self.status_events.items()}
        self._other_times = {r: [float(e.get("time", 0.0)) for e in evs]
                             for r, evs in self.other_events.items()}

    def meta(self) -> dict[str, Any]:
        rec = self.rec
        m = base_meta(rec.config, self.ids, self.roles)
        m.update({"mode": "recording", "labels": self.labels.names,
                  "times": [round(float(t), 6) for t in rec.times],
                  "steps": [int(s) for s in rec.steps], "summary": rec.summary,
                  "frames": len(rec.steps), "stage_of_frame": self.stage.tolist()})
        return m

    def frames_bytes(self) -> bytes:
        """float32[k, n, 3] x, y, theta (NaN where a robot has no row), little-endian."""
        rec = self.rec
        arr = np.concatenate([rec.xy, rec.theta[..., None]], axis=-1).astype("<f4")
        return arr.tobytes()

    def codes_bytes(self) -> bytes:
        return self.codes.tobytes()

    def robot(self, rid: int, frame: int) -> dict[str, Any] | None:
        """What the recording says of robot ``rid`` at frame ``frame``: pose, the status
        merged from its status events up to then, and its last few other events."""
        c = self.col.get(rid)
        if c is None:
            return None
        rec = self.rec
        frame = max(0, min(int(frame), len(rec.steps) - 1))
        t = float(rec.times[frame])
        x, y = rec.xy[frame, c]
        n_st = bisect.bisect_right(self._status_times[rid], t + 1e-9)
        status: dict[str, Any] = {}
        for ev in self.status_events[rid][:n_st]:
            status.update({k: v for k, v in ev.items() if k not in ("step", "time", "robot", "kind")})
        n_ev = bisect.bisect_right(self._other_times[rid], t + 1e-9)
        return {"id": rid, "role": self.roles[c], "time": t, "step": int(rec.steps[frame]),
                "pose": {"x": _num(x), "y": _num(y), "theta": _num(rec.theta[frame, c])},
                "status": status, "events": self.other_events[rid][max(0, n_ev - 8):n_ev],
                "source": "recording (status events up to this time)"}


def _num(v: float) -> float | None:
    v = float(v)
    return None if v != v else round(v, 6)


def pack_frame(step: int, time: float, ids: np.ndarray, xy: np.ndarray, theta: np.ndarray,
               codes: np.ndarray) -> bytes:
    """One live frame (see the module doc)."""
    n = len(ids)
    pose = np.empty((n, 3), dtype="<f4")
    pose[:, :2] = xy
    pose[:, 2] = theta
    body = (HEADER.pack(MAGIC, int(step), float(time), n, 0)
            + np.ascontiguousarray(ids, dtype="<i4").tobytes() + pose.tobytes()
            + np.ascontiguousarray(codes, dtype=np.uint8).tobytes())
    return body + b"\0" * (-len(body) % 4)


def unpack_frame(data: bytes) -> tuple[int, float, np.ndarray, np.ndarray, np.ndarray]:
    """Inverse of :func:`pack_frame`: step, time, ids, pose float32[n, 3], codes."""
    magic, step, time, n, _ = HEADER.unpack_from(data)
    if magic != MAGIC:
        raise ValueError("frame: bad magic")
    o = HEADER.size
    ids = np.frombuffer(data, "<i4", n, o)
    pose = np.frombuffer(data, "<f4", 3 * n, o + 4 * n).reshape(n, 3)
    codes = np.frombuffer(data, np.uint8, n, o + 16 * n)
    return step, time, ids, pose, codes
