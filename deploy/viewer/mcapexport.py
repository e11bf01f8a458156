"""A recording as an MCAP file with Foxglove schemas (foxglove-sdk), to open in Foxglove.

Topics (log times are simulated time since the run's start, in ns):

- ``/swarm/poses``: ``foxglove.PosesInFrame`` per recorded frame, every robot in id order
  (the channel's metadata ``ids`` lists them), frame ``world``, positions in m, yaw as a
  quaternion about +z; robots without a row at that frame are left out of it.
- ``/swarm/scene``: ``foxglove.SceneUpdate`` per recorded frame: entity ``robots`` (a sphere
  per robot, coloured by role and state as in the viewer; guides larger) and entity
  ``targets`` (the stage's goals and its shape targets around the worker centroid).
- ``/robot/<id>/status``: JSON messages, one per status change of that robot (the merged
  status after the change).
- ``/events``: ``foxglove.Log`` for every other event (allocation, done, faults, errors,
  lost robots, missed deadlines), warnings and errors at their levels.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import foxglove
import numpy as np
from foxglove import messages as fm
from foxglove.channels import LogChannel, PosesInFrameChannel, SceneUpdateChannel

from deploy.viewer.data import STATE_COLOURS, RecordingView

NS = 1_000_000_000
WARN_KINDS = {"fault", "lost", "deadline_missed"}
ERROR_KINDS = {"error"}
ROLE_RGB = {"worker": (0.5, 0.5, 0.5), "guide": (0.07, 0.07, 0.07)}


def _rgb(hex_colour: str) -> tuple[float, float, float]:
    h = hex_colour.lstrip("#")
    return tuple(int(h[i:i + 2], 16) / 255.0 for i in (0, 2, 4))  # type: ignore[return-value]


def _ns(t: float) -> int:
    return int(round(t * NS))


def export(run_dir: str | Path, out: str | Path) -> dict[str, int]:
    """Write the recording in ``run_dir`` to the MCAP file ``out``; messages per topic."""
    view = RecordingView(run_dir)
    rec = view.rec
    ids = view.ids
    ctx = foxglove.Context()  # not the process-wide one: nothing else logs into this file
    counts: dict[str, int] = {}
    labels = view.labels.names
    colour_of = [None] + [_rgb(STATE_COLOURS[s]) if s in STATE_COLOURS else (0.5, 0.45, 0.7)
                          for s in labels[1:]]
    radius = float((rec.config.get("world") or {}).get("radius", 0.07))
    stages = (view.meta().get("stages") or [])
    workers = np.array([r == "worker" for r in view.roles])
    writer = foxglove.open_mcap(str(out), allow_overwrite=True, context=ctx)
    try:
        poses_ch = PosesInFrameChannel("/swarm/poses", context=ctx,
                                       metadata={"ids": ",".join(map(str, ids))})
        scene_ch = SceneUpdateChannel("/swarm/scene", context=ctx)
        log_ch = LogChannel("/events", context=ctx)
        for f in range(len(rec.steps)):
            t = float(rec.times[f])
            ts = fm.Timestamp(int(t), _ns(t) % NS)
            xy, th = rec.xy[f], rec.theta[f]
            ok = np.isfinite(xy).all(axis=1)
            poses, spheres = [], []
            for k in np.flatnonzero(ok).tolist():
                yaw = float(th[k]) if math.isfinite(th[k]) else 0.0
                pose = fm.Pose(position=fm.Vector3(x=float(xy[k, 0]), y=float(xy[k, 1]), z=0.0),
                               orientation=fm.Quaternion(x=0.0, y=0.0, z=math.sin(yaw / 2),
                                                         w=math.cos(yaw / 2)))
                poses.append(pose)
                code = int(view.codes[f, k])
                r, g, b = colour_of[code] or ROLE_RGB.get(view.roles[k], (0.12, 0.47, 0.7))
                d = 2 * radius * (1.8 if view.roles[k] == "guide" else 1.0)
                spheres.append(fm.SpherePrimitive(pose=pose, size=fm.Vector3(x=d, y=d, z=d),
                                                  color=fm.Color(r=r, g=g, b=b, a=1.0)))
            poses_ch.log(fm.PosesInFrame(timestamp=ts, frame_id="world", poses=poses), log_time=_ns(t))
            entities = [fm.SceneEntity(timestamp=ts, frame_id="world", id="robots", spheres=spheres)]
            if stages:
                st = stages[min(int(view.stage[f]), len(stages) - 1)]
                entities.append(_targets(ts, st, xy[workers & ok], radius))
            scene_ch.log(fm.SceneUpdate(entities=entities), log_time=_ns(t))
        counts["/swarm/poses"] = counts["/swarm/scene"] = len(rec.steps)
        for rid in ids:
            evs = view.status_events[rid]
            if not evs:
                continue
            ch = foxglove.Channel(f"/robot/{rid}/status", context=ctx,
                                  schema={"type": "object", "title": "smartswarm.RobotStatus"})
            merged: dict[str, Any] = {}
            for ev in evs:
                merged.update({k: v for k, v in ev.items() if k not in ("step", "time", "robot", "kind")})
                ch.log({"robot": rid, "role": view.roles[view.col[rid]], "step": ev.get("step"),
                        "time": ev.get("time"), "status": dict(merged)},
                       log_time=_ns(float(ev.get("time", 0.0))))
            counts[f"/robot/{rid}/status"] = len(evs)
        n_log = 0
        for ev in rec.events:
            if ev["kind"] == "status":
                continue
            t = float(ev.get("time", 0.0))
            level = (fm.LogLevel.Error if ev["kind"] in ERROR_KINDS else
                     fm.LogLevel.Warning if ev["kind"] in WARN_KINDS else fm.LogLevel.Info)
            rest = {k: v for k, v in ev.items() if k not in ("step", "time", "robot", "kind")}
            who = "world" if ev.get("robot") is None else f"robot {ev['robot']}"
            log_ch.log(fm.Log(timestamp=fm.Timestamp(int(t), _ns(t) % NS), level=level,
                              message=f"{ev['kind']} {rest}" if rest else ev["kind"],
                              name=who, file="events.jsonl", line=int(ev.get("step", 0))),
                       log_time=_ns(t))
            n_log += 1
        counts["/events"] = n_log
    finally:
        writer.close()
    return counts


def _targets(ts: Any, stage: dict[str, Any], wxy: np.ndarray, radius: float) -> Any:
    """The ``targets`` entity: goals (red) and shape targets around the worker centroid (green)."""
    spheres = []
    d = 4 * radius
    for gx, gy in stage.get("goals") or []:
        spheres.append(fm.SpherePrimitive(
            pose=fm.Pose(position=fm.Vector3(x=float(gx), y=float(gy), z=0.0)),
            size=fm.Vector3(x=d, y=d, z=d), color=fm.Color(r=0.77, g=0.31, b=0.32, a=0.8)))
    if len(wxy):
        cx, cy = wxy.mean(axis=0)
        for a, dist in stage.get("shape_targets") or []:
            spheres.append(fm.SpherePrimitive(
                pose=fm.Pose(position=fm.Vector3(x=float(cx + dist * math.cos(a)),
                                                 y=float(cy + dist * math.sin(a)), z=0.0)),
                size=fm.Vector3(x=d, y=d, z=d), color=fm.Color(r=0.33, g=0.66, b=0.41, a=0.6)))
    return fm.SceneEntity(timestamp=ts, frame_id="world", id="targets", spheres=spheres)
