"""Telling guides from workers: every guide broadcasts its phase each step on :data:`TOPIC`.

This is how a worker knows which neighbours are guides (the reference's "DG" beacon) and how
guides see each other's phase (edge following, yielding, reached, ...). A sender unheard
for more than ``max_age`` steps is no longer counted.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

TOPIC = "gp"
MAX_AGE = 10  # steps


class GuideTracker:
    """The guides a robot hears, with their last announced phase."""

    def __init__(self, robot: Any, max_age: int = MAX_AGE) -> None:
        self.robot = robot
        self.max_age = max_age
        self.heard: dict[int, tuple[str, int]] = {}   # id -> (phase, step heard)
        self._lut = np.zeros(1, dtype=bool)  # lut[id]: a guide heard lately
        self._fresh: set[int] = set()        # the ids set in _lut
        # _lut holds until a guide not in it is heard or the step its oldest entry expires
        self._stale = True
        self._expiry: float = 0
        robot.neighbors.listen(TOPIC, self._on)

    def _on(self, _topic: object, value: Any, sender: int) -> None:
        if isinstance(value, str):
            rid = int(sender)
            self.heard[rid] = (value, self.robot.step_count)
            if rid not in self._fresh:
                self._stale = True

    def announce(self, phase: str) -> None:
        """Broadcast this guide's phase (call once per step)."""
        self.robot.neighbors.broadcast(TOPIC, phase)

    def phase(self, rid: int) -> str | None:
        """The phase guide ``rid`` last announced, or None if not heard lately."""
        e = self.heard.get(rid)
        return e[0] if e is not None and self.robot.step_count - e[1] <= self.max_age else None

    def mask(self, ids: np.ndarray) -> np.ndarray:
        """Boolean mask of ``ids`` (robot ids, >= 0) that are guides heard lately."""
        # a few dozen guides against hundreds of neighbours: one table lookup, no Python loop;
        # the table is rebuilt only when the set of guides heard lately may have changed
        now = self.robot.step_count
        if self._stale or now >= self._expiry:
            fresh = {i: s for i, (_, s) in self.heard.items() if now - s <= self.max_age and i >= 0}
            if fresh.keys() != self._fresh:
                self._fresh = set(fresh)
                # one False past the largest guide id: ids beyond it are clipped onto it
                self._lut = np.zeros(max(fresh) + 2 if fresh else 1, dtype=bool)
                self._lut[list(fresh)] = True
            # entries are only ever heard again (newer), so the oldest bounds the next expiry
            self._expiry = min(fresh.values()) + self.max_age + 1 if fresh else math.inf
            self._stale = False
        return self._lut.take(ids, mode="clip")
