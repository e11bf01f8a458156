"""The real-time clock's transport-free parts (docs/architecture.md, "Real-time clock").

In real-time mode every robot host steps on its own fixed-period clock (``dt`` = 0.1 s, wall
time) instead of waiting for the world's tick. :class:`PeriodClock` schedules the periods and
counts missed deadlines; :func:`merge_ticks` turns the world's deliveries that arrived since the
last step into the one :class:`~runtime.platform.wire.TickBatch` the host's VMs step on: the latest
pose and neighbour table win, every packet heard is kept (none lost, none repeated).

A period ``k`` starts at ``t0 + k * period`` and its deadline is the start of period ``k + 1``.
A step that ends after its deadline is one miss; the periods that then passed entirely without
a step are misses too, and the clock goes on with the period the late step ended in (started
late, not a burst of catch-up steps). So ``missed / periods`` is the share of control periods
without a step completed in time.
"""
from __future__ import annotations

import threading
import time as _time
from typing import Any

import numpy as np

from runtime.platform.wire import TickBatch

_I32 = np.int32


class PeriodClock:
    """Fixed-period schedule from ``start`` (``time.monotonic()`` s) with miss counting."""

    def __init__(self, period: float, start: float) -> None:
        if not period > 0:
            raise ValueError(f"PeriodClock period: expected seconds > 0, got {period!r}")
        self.period = float(period)
        self.t0 = float(start)
        self.k = 0  # the period the next step belongs to
        self.steps = 0
        self.missed = 0
        self.worst_late = 0.0  # s past a deadline, the worst so far

    def start_time(self) -> float:
        """When period ``k`` starts."""
        return self.t0 + self.k * self.period

    def deadline(self) -> float:
        """When period ``k`` ends (its step must be done by then)."""
        return self.t0 + (self.k + 1) * self.period

    @property
    def periods(self) -> int:
        """Periods elapsed so far (stepped or missed)."""
        return self.k

    def wait(self, stop: threading.Event | None = None) -> bool:
        """Wait until period ``k`` starts (``time.sleep``, or on ``stop`` so that setting it
        wakes the wait); True if ``stop`` is set."""
        wait = self.start_time() - _time.monotonic()
        if stop is None:
            if wait > 0:
                _time.sleep(wait)  # cheaper than an Event wait where a stop can wait a period
            return False
        return stop.wait(wait) if wait > 0 else stop.is_set()

    def close(self, end: float) -> dict[str, Any] | None:
        """:meth:`finish` the step of period ``k`` that ended at ``end``; the fields of its
        ``deadline_missed`` event if it missed (``missed`` this time, ``total``, ``periods``,
        ``late`` s past the deadline, ``period``), else None."""
        k, deadline = self.k, self.deadline()
        missed = self.finish(end)
        if not missed:
            return None
        return {"missed": missed, "total": self.missed, "periods": self.periods,
                "late": round(end - deadline, 6), "period": k}

    def finish(self, end: float) -> int:
        """The step of period ``k`` ended at ``end``; advance; returns the misses it caused
        (0 on time, else 1 + the periods skipped)."""
        deadline = self.deadline()
        self.steps += 1
        if end <= deadline:
            self.k += 1
            return 0
        j = max(self.k + 1, int((end - self.t0) // self.period))  # the period ``end`` is in
        missed = j - self.k
        self.k = j
        self.missed += missed
        self.worst_late = max(self.worst_late, end - deadline)
        return missed


def quiet(tick: TickBatch) -> TickBatch:
    """``tick``'s pose and neighbour table with an empty inbox (nothing new was delivered)."""
    n = len(tick.ids)
    return TickBatch(tick.t, tick.time, tick.ids, tick.pose, dead=tick.dead, nbr_off=tick.nbr_off,
                     nbr_ids=tick.nbr_ids, nbr_dist=tick.nbr_dist, nbr_azi=tick.nbr_azi,
                     packets=[], inbox_off=np.zeros(n + 1, np.int64),
                     inbox_idx=np.zeros(0, _I32))


def merge_ticks(ticks: list[TickBatch]) -> TickBatch:
    """One tick from deliveries in arrival order: the last one's pose, neighbours and dead
    list, and per robot every packet of every delivery (in delivery order)."""
    if not ticks:
        raise ValueError("merge_ticks: no deliveries")
    last = ticks[-1]
    if len(ticks) == 1:
        return last
    n = len(last.ids)
    packets: list[bytes] = []
    per_robot: list[list[int]] = [[] for _ in range(n)]
    for tk in ticks:
        if not np.array_equal(tk.ids, last.ids):
            raise ValueError("merge_ticks: deliveries for different robots")
        base = len(packets)
        packets.extend(tk.packets)
        off = tk.inbox_off.tolist()
        idx = tk.inbox_idx.tolist()
        for k in range(n):
            per_robot[k].extend(base + j for j in idx[off[k]:off[k + 1]])
    inbox_off = np.zeros(n + 1, np.int64)
    np.cumsum([len(r) for r in per_robot], out=inbox_off[1:])
    inbox_idx = np.array([j for r in per_robot for j in r], dtype=_I32)
    return TickBatch(last.t, last.time, last.ids, last.pose, dead=last.dead, nbr_off=last.nbr_off,
                     nbr_ids=last.nbr_ids, nbr_dist=last.nbr_dist, nbr_azi=last.nbr_azi,
                     packets=packets, inbox_off=inbox_off, inbox_idx=inbox_idx)
