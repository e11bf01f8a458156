"""Edge following around the worker cluster, on the guide's own sensing (docs/algorithm.md,
"Shaping setup").

The guide keeps ``distance`` m to the nearest eligible neighbour (a worker, or a guide that
has already reached its target) and moves tangentially, clockwise around the cluster:
v = rot90(p)/|p| + ((|p| − dᵉ)/|p|)·p for p the vector to that neighbour (robot frame).
It never re-commits to one of the ``size`` most recently followed neighbours (entries are
forgotten after ``forget`` s), which carries it past concave parts of the edge.

Yield rule between edge-following guides: a guide yields (stands still) while another
edge-following guide is ahead of it, closer than ``yield_distance`` and within
``yield_angle`` of its direction of travel, unless that guide is itself yielding and has the
higher id (the lower id then goes first). A guide also waits while a guide moving inward is
near, and stops yielding after ``yield_timeout`` s so that nothing can hold it forever.
"""
from __future__ import annotations

import math
from collections import OrderedDict

import numpy as np


def tangent(p: np.ndarray, distance: float) -> np.ndarray:
    """The edge-following vector for p, the vector (m) to the followed neighbour."""
    n = float(np.hypot(p[0], p[1]))
    if n < 1e-9:
        return np.zeros(2)
    rot = np.array([-p[1], p[0]]) / n
    return rot + ((n - distance) / n) * p


class EdgeFollower:
    """State of one guide's edge following: the recently-followed list and yielding."""

    def __init__(self, *, distance: float, speed: float, size: int, forget: float,
                 yield_distance: float, yield_angle: float, yield_timeout: float) -> None:
        self.distance = distance
        self.speed = speed
        self.size = size
        self.forget = forget
        self.yield_distance = yield_distance
        self.yield_angle = yield_angle
        self.yield_timeout = yield_timeout
        self.recent: OrderedDict[int, float] = OrderedDict()  # id -> time it was left (s)
        self.current: int | None = None
        self.yield_since: float | None = None
        self.yielding = False

    def _remember(self, rid: int, now: float) -> None:
        self.recent.pop(rid, None)
        self.recent[rid] = now
        while len(self.recent) > self.size:
            self.recent.popitem(last=False)

    def _expire(self, now: float) -> None:
        for rid, t in list(self.recent.items()):
            if now - t > self.forget:
                del self.recent[rid]

    def command(self, me: int, now: float, ids: np.ndarray, xy: np.ndarray,
                eligible: np.ndarray, follow_guides: dict[int, bool],
                inward_guides: np.ndarray) -> np.ndarray:
        """Velocity (m/s, robot frame) for this step.

        ``ids``/``xy``: every neighbour (robot frame, m); ``eligible``: mask of neighbours that
        may be followed (workers and guides that reached their target); ``follow_guides``:
        edge-following guides heard, id -> whether that guide is yielding; ``inward_guides``:
        mask of guides moving inward.
        """
        self._expire(now)
        cand = eligible & ~np.isin(ids, np.fromiter(self.recent, dtype=np.int64, count=len(self.recent)))
        if not cand.any():
            cand = eligible  # everything is recent: fall back to the nearest eligible one
            self.recent.clear()
        if not cand.any():
            self.yielding = False
            return np.zeros(2)
        d = np.hypot(xy[:, 0], xy[:, 1])
        k = int(np.flatnonzero(cand)[np.argmin(d[cand])])
        rid = int(ids[k])
        if self.current is not None and rid != self.current:
            self._remember(self.current, now)
        self.current = rid
        v = tangent(xy[k], self.distance)
        n = float(np.hypot(v[0], v[1]))
        v = v * (self.speed / n) if n > 1e-9 else v
        if self._must_yield(me, ids, xy, d, v, follow_guides, inward_guides):
            if self.yield_since is None:
                self.yield_since = now
            if now - self.yield_since < self.yield_timeout:
                self.yielding = True
                return np.zeros(2)
        else:
            self.yield_since = None
        self.yielding = False
        return v

    def _must_yield(self, me: int, ids: np.ndarray, xy: np.ndarray, d: np.ndarray,
                    v: np.ndarray, follow_guides: dict[int, bool],
                    inward_guides: np.ndarray) -> bool:
        if (inward_guides & (d < 2 * self.distance)).any():
            return True
        heading = math.atan2(v[1], v[0])
        for k, rid in enumerate(ids.tolist()):
            if rid not in follow_guides or d[k] >= self.yield_distance:
                continue
            off = math.atan2(xy[k, 1], xy[k, 0]) - heading
            off = (off + math.pi) % (2 * math.pi) - math.pi
            if abs(off) < self.yield_angle and not (follow_guides[rid] and me < rid):
                return True
        return False
