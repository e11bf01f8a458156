"""The Trickle timer (RFC 6206), which paces the stigmergy anti-entropy digests."""
from __future__ import annotations


class Trickle:
    """When to send one stigmergy's digest: the Trickle algorithm (RFC 6206).

    An interval starts at ``imin`` steps and doubles up to ``imax`` while the neighbourhood
    is consistent; the digest goes out at a point in the second half of the interval unless
    ``k`` matching digests were already heard in it (so a dense, quiet swarm sends a few
    digests per neighbourhood per ``imax``, not one per robot per period). An inconsistency,
    a change of the replica or a new neighbour restarts it at ``imin``.
    """

    __slots__ = ("imin", "imax", "k", "interval", "end", "send", "heard", "_seed")

    def __init__(self, imin: int, imax: int, k: int, seed: int) -> None:
        self.imin, self.imax, self.k = imin, imax, k
        self._seed = seed
        self.interval = imin
        self.end = self.send = 0
        self.heard = 0

    def start(self, step: int, interval: int) -> None:
        self.interval = interval
        self.end = step + interval
        half = interval // 2
        # a deterministic per-robot offset in [half, interval): neighbours do not collide
        mix = ((self._seed * 2654435761) ^ (step * 40503)) & 0xFFFFFFFF
        self.send = step + half + (mix % max(1, interval - half))
        self.heard = 0

    def reset(self, step: int) -> None:
        """Restart at ``imin`` (no-op if already there, so resets cannot starve sending)."""
        if self.interval > self.imin or self.end <= step:
            self.start(step, self.imin)
