"""The live feed of a running swarm, from its own zenoh traffic.

:class:`LiveFeed` subscribes (on its own zenoh session) to the world's ``view`` frames (every
robot's pose, ``runtime.platform.wire.StateBatch`` without packets, at most 10 per second of
wall time, best effort: ``world.viewout``), not to the per-step ``tick`` the hosts need,
through a ring buffer that drops the oldest sample when full (``Transport.latest``): neither
the world's publisher nor the feed ever holds zenoh back, so a slow viewer cannot slow the run. The robots' status changes and events come from the run's
``events.jsonl`` when its out dir is on this machine (``smartswarm run --view``), else from the
hosts' ``act/*`` answers, through a ring buffer too.

:meth:`LiveFeed.pump`, called at the viewer's frame rate, keeps only the newest frame and turns
it into one compact frame (``deploy.viewer.data.pack_frame``), whether or not a browser is
connected. The seconds per guide state are timed by the status changes themselves (their
step's time), so a state shorter than the feed's period counts as ``world.metrics`` counts
it. t_s, when every guide is in ``movement``, is that status change's time too; the
distortion since then is measured from the first frame at or after t_s to the newest (frames
are what the feed has of the workers' positions). A click on a robot queries its
``robot/<id>/state`` (the VM snapshot its host serves).
"""
from __future__ import annotations

import collections
import json
import os
import threading
from typing import Any

import numpy as np

from deploy.viewer.data import Labels, base_meta, label_of, pack_frame
from runtime.platform import auth, keys, wire
from world.metrics import DONE_STATE, distortion

ACT_RING = 4096  # act messages kept between two pumps (status changes past this are lost)
QUERY_TIMEOUT = 2.0  # s for a robot's state query


def find_runs(transport: Any, timeout: float = 2.0) -> list[str]:
    """Run ids whose world is alive on the router (from the worlds' liveliness tokens)."""
    import time as _time

    sub = transport.watch(f"{keys.ROOT}/*/alive/world")
    runs: set[str] = set()
    end = _time.monotonic() + timeout
    while _time.monotonic() < end:
        ev = sub.recv(timeout=0.1)
        if ev is not None and ev[1] == b"1":
            runs.add(ev[0].split("/")[1])
            end = min(end, _time.monotonic() + 0.3)  # the history comes in one burst
    return sorted(runs)


class EventsTail:
    """The complete lines appended to a growing ``events.jsonl`` since the last read (the file
    may not exist yet; a line being written is kept until its newline comes). ``newer_than``
    (a ``time.time()``): ignore the file until it is modified after then (an out dir reused
    holds the last run's file until the world truncates it); a truncated file is read again
    from its start."""

    def __init__(self, path: str, newer_than: float | None = None) -> None:
        self.path = path
        self.newer_than = newer_than
        self._f: Any = None
        self._rest = ""
        self.malformed = 0

    def read(self) -> list[dict[str, Any]]:
        try:
            st = os.stat(self.path)
        except FileNotFoundError:
            return []
        if self._f is None:
            if self.newer_than is not None and st.st_mtime < self.newer_than:
                return []
            self._f = open(self.path, encoding="utf-8")
        elif st.st_size < self._f.tell():
            self._f.seek(0)
            self._rest = ""
        text = self._rest + self._f.read()
        lines = text.split("\n")
        self._rest = lines.pop()
        out = []
        for line in lines:
            try:
                ev = json.loads(line)
            except ValueError:
                self.malformed += 1
                continue
            if isinstance(ev, dict):
                out.append(ev)
        return out

    def close(self) -> None:
        if self._f is not None:
            self._f.close()


class LiveFeed:
    """The live state of run ``run`` on ``transport`` (a ``runtime.platform.transport.Transport``).

    ``config`` (the run config, optional) gives roles and the mission overlay; without it,
    roles and statuses come from one ``robot/*/state`` query (:meth:`seed`). ``events``: the
    run's events.jsonl, for statuses and events (else they come from the acts).
    """

    def __init__(self, transport: Any, run: str, config: dict[str, Any] | None = None,
                 events: EventsTail | None = None) -> None:
        self.tx = transport
        self.run = run
        self.config = dict(config or {"run": run})
        self.lock = threading.Lock()
        self.labels = Labels()
        self.code: dict[int, int] = {}
        self.status: dict[int, dict[str, Any]] = {}
        self.roles: dict[int, str] = {int(r["id"]): str(r.get("role", "worker"))
                                      for r in self.config.get("robots") or []}
        self.ids: list[int] = sorted(self.roles)
        self.events: collections.deque = collections.deque(maxlen=50)
        self.progress: dict[str, Any] = {}
        self.malformed = 0
        self.frames = 0
        self.step: int | None = None
        self.ended = False
        self._last: tuple | None = None  # step, time, ids, xy, theta of the newest frame
        # seconds per guide state up to _acc_time (the union over guides, as world.metrics),
        # advanced at each status change by its time; _present: the guides' states since then
        self.state_seconds: dict[str, float] = {}
        self._present: set[str] = set()
        self._acc_time: float | None = None
        self.dt = float(self.config["dt"]) if isinstance(self.config.get("dt"), (int, float)) else None
        self.t_s: float | None = None
        self._xy_s: np.ndarray | None = None  # the workers at the first frame from t_s on
        self.version = 0  # bumped when labels, roles or progress change (meta re-sent)
        self._frames = transport.latest(keys.view(run), 1)
        # Statuses and events: from the world's events.jsonl when the out dir is here (it has
        # them all, at no cost to the run), else from every act (a copy of each host's answer
        # to this session per step: with one process per robot that costs the router and
        # this process a message per robot per step).
        self._tail = events
        self._acts = None if events else transport.latest(keys.acts(run), ACT_RING)
        self._progress = transport.subscribe(keys.progress(run))

    def seed(self) -> None:
        """Roles and current statuses of every robot from their ``robot/*/state`` snapshots
        (for a feed attached to a run already going, without its config)."""
        for _key, data in self.tx.get(keys.robot_state(self.run, "*"), timeout=5.0):
            try:
                snap = wire.unpack(data, "state").get("state") or {}
                rid = int(snap["id"])
            except (wire.WireError, KeyError, TypeError, ValueError):
                self.malformed += 1
                continue
            with self.lock:
                self.roles.setdefault(rid, str(snap.get("role", "worker")))
                self._set_status(rid, snap.get("status") or {})
                self.version += 1

    def _set_status(self, rid: int, changed: dict[str, Any], time: float | None = None) -> None:
        """Robot ``rid``'s status updated with ``changed``, which took effect at ``time`` (s;
        None: not known, as for a snapshot's)."""
        guide = self.roles.get(rid) == "guide"
        if guide and time is not None:
            self._advance(time)
        st = self.status.setdefault(rid, {})
        st.update(changed)
        lab = label_of(st)
        n_before = len(self.labels.names)
        self.code[rid] = self.labels.of(lab) if lab else 0
        if len(self.labels.names) != n_before:
            self.version += 1
        if guide:
            self._present = self._guide_states()
            if time is not None and self.t_s is None and self._all_moving():
                self.t_s = time

    def _all_moving(self) -> bool:
        labels = [label_of(self.status.get(i, {})) for i, r in self.roles.items() if r == "guide"]
        return bool(labels) and all(lab == "movement" for lab in labels)

    def _guide_states(self) -> set[str]:
        labels = (label_of(self.status.get(i, {})) for i, r in self.roles.items() if r == "guide")
        return {lab for lab in labels if lab and lab != DONE_STATE}

    def _advance(self, time: float) -> None:
        """Count the seconds from the last status change to ``time`` for the states held."""
        if self._acc_time is not None and time > self._acc_time:
            for st in self._present:
                self.state_seconds[st] = self.state_seconds.get(st, 0.0) + time - self._acc_time
        if self._acc_time is None or time > self._acc_time:
            self._acc_time = time

    def _drain(self) -> None:
        if self._tail is not None:
            for ev in self._tail.read():
                rid = ev.get("robot")
                if ev.get("kind") == "status" and isinstance(rid, int):
                    time = ev.get("time")
                    self._set_status(rid, {k: v for k, v in ev.items()
                                           if k not in ("step", "time", "robot", "kind")},
                                     float(time) if isinstance(time, (int, float)) else None)
                elif ev.get("kind") != "status":
                    self.events.append(ev)
        while self._acts is not None and (data := self._acts.try_recv()) is not None:
            if not data:
                continue
            try:
                act = wire.decode_act(auth.body(data))
            except wire.WireError:
                self.malformed += 1
                continue
            time = act.t * self.dt if self.dt is not None else (self._last[1] if self._last else None)
            for rid, st in zip(act.ids.tolist(), act.status):
                if st:
                    self._set_status(rid, st, time)
            for robot, kind, fields in act.events:
                self.events.append({"step": act.t, "robot": robot, "kind": kind, **fields})
        while (msg := self._progress.recv(timeout=0)) is not None:
            try:
                self.progress = wire.unpack(auth.body(msg[1]), "progress")
            except wire.WireError:
                self.malformed += 1
                continue
            self.ended = self.ended or bool(self.progress.get("final"))
            self.version += 1

    def pump(self) -> bytes | None:
        """Take in what came since the last call; the newest view frame packed, or None."""
        with self.lock:
            self._drain()
            latest = None
            while (data := self._frames.try_recv()) is not None:
                if data:
                    latest = data
            if latest is None:
                return None
            try:
                state = wire.decode_state(auth.body(latest))
            except wire.WireError:
                self.malformed += 1
                return None
            ids = state.ids.tolist()
            if ids != self.ids:
                self.ids = ids
                self.version += 1
            codes = np.fromiter((self.code.get(i, 0) for i in ids), dtype=np.uint8, count=len(ids))
            self.step = state.t
            self._last = (state.t, state.time, ids, state.xy.copy(), state.theta.copy())
            if self._acc_time is None and self._present:
                self._acc_time = state.time  # states known before any timed change (a snapshot's)
            self._mark_t_s(state.time, ids, state.xy)
            self.frames += 1
            self.ended = self.ended or state.stop
            return pack_frame(state.t, state.time, state.ids, state.xy, state.theta, codes)

    def _mark_t_s(self, time: float, ids: list[int], xy: np.ndarray) -> None:
        """The workers at the first frame at or after t_s (t_s is this frame's time when the
        status changes' times are not known, as for a snapshot's)."""
        if self.t_s is None and self._all_moving():
            self.t_s = time
        if self.t_s is not None and self._xy_s is None and time >= self.t_s - 1e-9:
            self._xy_s = xy[self._workers(ids)].copy()

    def _workers(self, ids: list[int]) -> np.ndarray:
        return np.array([self.roles.get(i) == "worker" for i in ids], dtype=bool)

    def figures(self) -> dict[str, Any]:
        """Seconds per guide state so far (to the newest frame), t_s and the workers'
        distortion since then (m)."""
        secs = dict(self.state_seconds)
        if self._last is not None and self._acc_time is not None and self._last[1] > self._acc_time:
            for st in self._present:  # the states held now, up to the newest frame
                secs[st] = secs.get(st, 0.0) + self._last[1] - self._acc_time
        secs = {k: round(v, 3) for k, v in secs.items()}
        out: dict[str, Any] = {"state_seconds": secs, "t_s": self.t_s, "distortion": None}
        if self._xy_s is not None and self._last is not None:
            now = self._last[3][self._workers(self._last[2])]
            if now.shape == self._xy_s.shape:
                out["distortion"] = round(distortion(self._xy_s, now), 6)
        return out

    def meta(self) -> dict[str, Any]:
        with self.lock:
            ids = list(self.ids)
            roles = [self.roles.get(i, "robot") for i in ids]
            m = base_meta(self.config, ids, roles)
            m.update({"mode": "live", "labels": list(self.labels.names),
                      "progress": dict(self.progress), "ended": self.ended,
                      "malformed": self.malformed + (self._tail.malformed if self._tail else 0),
                      "events": list(self.events)[-10:],
                      "version": self.version, "figures": self.figures()})
        return m

    def close(self) -> None:
        if self._tail is not None:
            self._tail.close()

    def robot(self, rid: int) -> dict[str, Any] | None:
        """The robot's VM snapshot from its host (``robot/<id>/state``), or None."""
        for _key, data in self.tx.get(keys.robot_state(self.run, rid), timeout=QUERY_TIMEOUT):
            try:
                snap = wire.unpack(data, "state").get("state")
            except wire.WireError:
                self.malformed += 1
                continue
            if isinstance(snap, dict):
                snap["pose"] = self._pose(rid)
                snap["source"] = f"live: {keys.robot_state(self.run, rid)}"
                return snap
        return None

    def _pose(self, rid: int) -> dict[str, Any] | None:
        """Robot ``rid``'s pose (m, rad) in the newest frame, with its step and time."""
        with self.lock:
            if self._last is None or rid not in self._last[2]:
                return None
            t, time, ids, xy, theta = self._last
            k = ids.index(rid)
            return {"x": round(float(xy[k, 0]), 6), "y": round(float(xy[k, 1]), 6),
                    "theta": round(float(theta[k]), 6), "step": t, "time": round(time, 6)}
