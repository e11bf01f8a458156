"""What a guide knows of the worker centroid (docs/algorithm.md, "centroid knowledge").

``given``: the mission tells the guides where the workers' centroid is at the start (and,
for later shapes, it is where the last goal put it). ``estimated``: every guide shares, in a
stigmergy, the sum and count of the world positions of the workers it hears (its own pose
plus their range and bearing); the estimate is Σ sums / Σ counts over the guides, falling
back to the mission's hint while no guide hears a worker. Workers heard by several guides
count several times: the estimate leans toward the best-observed side, which edge
following around the cluster evens out. A guide shares again only what is news: every
:data:`SHARE_PERIOD` steps, when the mean of the workers it hears moved more than
:data:`SHARE_MOVE` or their number changed by more than :data:`SHARE_COUNT` since its last
share (a guide standing at its target through the shaping re-shares little; each share is a
version flooded through the whole swarm and repaired where the digests differ, so sharing
every period made the shaping's traffic per robot grow with the guides).
"""
from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np

CENTROID_STIGMERGY = 4
SHARE_PERIOD = 10  # steps between two puts of a guide's observation, at least
SHARE_MOVE = 0.01  # m: the heard workers' mean moved this far since the last share: news
SHARE_COUNT = 0.02  # or their number changed by this share of it


def heard_workers_world(pose: Sequence[float], wxy: np.ndarray) -> np.ndarray:
    """World positions (m) of workers at robot-frame positions ``wxy`` seen from ``pose``."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    rot = np.array([[c, -s], [s, c]])
    return wxy @ rot.T + np.asarray(pose[:2])


class CentroidKnowledge:
    """The centroid a guide uses for setup and shaping, in the world frame (m).

    :meth:`get` is the centroid of the mode (the hint when ``given``); :meth:`pooled` is the
    guides' shared estimate in either mode, which movement starts from: in ``given`` mode the
    guides share their observations only while :meth:`observe` is asked to (``share``).
    """

    # the last put: mean x, y (m) and count; a class default, so a guide unpickled from an
    # older checkpoint has it too
    shared: tuple[float, float, int] | None = None

    def __init__(self, mode: str, hint: Sequence[float], me: int, guides: Sequence[int],
                 stig: Any | None) -> None:
        self.mode = mode
        self.hint = np.asarray(hint, dtype=float)
        self.me = me
        self.guides = list(guides)
        self.stig = stig

    def reset(self, hint: Sequence[float]) -> None:
        """A new stage: the centroid is expected at ``hint``."""
        self.hint = np.asarray(hint, dtype=float)

    def observe(self, step: int, pose: Sequence[float], wxy: np.ndarray,
                share: bool = False) -> None:
        """Share this guide's observation: always in ``estimated`` mode, when ``share`` in
        ``given`` mode; every :data:`SHARE_PERIOD` steps if it is news (module docs)."""
        if self.stig is None or step % SHARE_PERIOD or not (share or self.mode == "estimated"):
            return
        if len(wxy) == 0:
            value, mean = [0.0, 0.0, 0], (0.0, 0.0, 0)
        else:
            w = heard_workers_world(pose, wxy)
            value = [round(float(w[:, 0].sum()), 3), round(float(w[:, 1].sum()), 3), len(w)]
            mean = (value[0] / len(w), value[1] / len(w), len(w))
        last = self.shared
        if last is not None and (abs(mean[2] - last[2]) <= SHARE_COUNT * last[2]
                                 and math.hypot(mean[0] - last[0], mean[1] - last[1]) <= SHARE_MOVE):
            return
        self.shared = mean
        self.stig.put(f"c{self.me}", value)

    def get(self) -> np.ndarray:
        """The centroid estimate (m, world frame)."""
        return self.pooled() if self.mode == "estimated" else self.hint

    def pooled(self) -> np.ndarray:
        """The guides' shared estimate (m, world frame); the hint while nothing is shared."""
        if self.stig is None:
            return self.hint
        sx = sy = n = 0.0
        for g in self.guides:
            v = self.stig.get(f"c{g}")
            if isinstance(v, list) and len(v) == 3 and v[2]:
                sx, sy, n = sx + v[0], sy + v[1], n + v[2]
        return np.array([sx / n, sy / n]) if n else self.hint
