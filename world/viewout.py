"""The world's poses for observers: what the live viewer shows, off the lockstep's path.

The world offers its state on ``view`` (``runtime.platform.keys.view``) at most once per
:data:`VIEW_EVERY` seconds of wall time, and only while some session subscribes to it: the tick
without its packets (``runtime.platform.wire.StateBatch``: every robot's pose, the dead, the
stop flag), sealed as kind ``view``. It goes through a best-effort publisher
(``Transport.offer``: congestion control DROP, lowest data priority), so a slow or stopped
viewer loses frames instead of holding back the router, and the viewer never subscribes to the
big per-step tick. It only reads the state it is given: a run is the same, step for step,
with or without a viewer. The stop tick's frame always goes out (the viewer sees the end).
"""
from __future__ import annotations

import time
from typing import Any

import numpy as np

from runtime.platform import auth, keys, wire

VIEW_EVERY = 0.1  # s wall between two frames for observers (at most 10 per second)
_NO_SEND = np.zeros(0, np.int32)


class ViewOut:
    """Offers the world's state to observers of run ``run`` on ``transport``."""

    def __init__(self, transport: Any, run: str, sealer: auth.Sealer,
                 every: float = VIEW_EVERY) -> None:
        self.out = transport.offer(keys.view(run))
        self.sealer = sealer
        self.every = every
        self.last = -float("inf")
        self.sent = 0

    def offer(self, state: wire.StateBatch) -> bool:
        """Publish ``state``'s poses if a frame is due and wanted; True if one went out."""
        now = time.monotonic()
        if (now - self.last < self.every and not state.stop) or not self.out.wanted():
            return False
        self.last = now
        frame = wire.StateBatch(state.t, state.time, state.ids, state.xy, state.theta, _NO_SEND,
                                [], state.dead, state.stop)
        self.out.put(self.sealer.seal("view", wire.encode_state(frame)))
        self.sent += 1
        return True
