"""Garbage collection at the lockstep's idle moments, not in the middle of a step.

A lockstep process alternates between work on the critical path (the world between the last
act and the ticks; a host between its tick and its act) and waiting for the other side. With
CPython's automatic collector a collection starts on whichever allocation crosses the
threshold, mostly inside a step: a packed clover host spent about a tenth of its step in the
collector. :class:`IdleGC` turns the automatic collector off and runs the same generational
schedule (CPython's thresholds: a young collection when enough objects were allocated, an
older generation every ``threshold[g]`` collections of the one below) at a point the caller
picks: right after it has sent its message and before it waits for the answer.

A swarm stepped in one process (``world.inprocess``) has no idle moment, but it gains the
freeze: the set-up's objects (every VM, script and table) are out of every full
collection's scan, which otherwise grows with the swarm; each lockstep ends with
:func:`collect_due`, and the swarm unfreezes on exit (``unfreeze=True``), so a test process
running many swarms keeps a complete collector.

A due collection is also paced: a generation runs again only once the process has spent
its last collection's CPU time over :data:`BUDGET` since that collection ended (a
generation that is not yet allowed gives way to the younger one). A swarm's steps make
almost no cyclic garbage, but each step's live objects (inputs, commands, stigmergy
entries) fill the young generation and are scanned, promoted and scanned again, in
collections that find nothing (bench/README.md, "The collector paced"). The pace keeps the
collector near :data:`BUDGET` of the CPU per generation, whatever the swarm's size; a
script that does make cycles keeps them up to 1 / :data:`BUDGET` times a collection's cost
(CPU time) longer.

Collection timing never changes results (scripts see no finalizer order we depend on); the
only cost is that garbage cycles live longer. :func:`paused` turns the automatic collector
off around a bulk load (unpickling a checkpoint makes millions of objects, each young
collection of them finding nothing).
"""
from __future__ import annotations

import gc
import time
from contextlib import contextmanager
from typing import Iterator

#: the share of this process's CPU time each generation's collections may take (paced
#: collection); None in :func:`collect_due` collects whenever CPython's thresholds say
BUDGET = 0.01


class IdleGC:
    """Automatic collection off while active; :meth:`collect` at idle moments.

    ``with IdleGC() as idle: ... idle.collect() ...`` restores the automatic collector on
    exit (also on an exception), so code after the loop runs as before.
    """

    def __init__(self, freeze: bool = True, unfreeze: bool = False,
                 budget: float | None = BUDGET) -> None:
        self.freeze = freeze
        self.unfreeze = unfreeze
        self.budget = budget
        self.was_enabled = False
        self.collections = [0, 0, 0]  # per generation, for tests and the curious

    def __enter__(self) -> "IdleGC":
        self.was_enabled = gc.isenabled()
        if self.freeze:
            # What exists before the loop (modules, VMs, scripts) lives for the whole run:
            # out of every later collection's scan.
            gc.collect()
            gc.freeze()
        gc.disable()
        return self

    def __exit__(self, *exc: object) -> None:
        if self.freeze and self.unfreeze:
            gc.unfreeze()
        if self.was_enabled:
            gc.enable()

    def collect(self) -> int:
        """:func:`collect_due`, counted in ``collections``."""
        gen = collect_due(self.budget)
        if gen >= 0:
            self.collections[gen] += 1
        return gen


class _Pace:
    """When each generation's last collection ended and what it cost (process CPU, s)."""

    def __init__(self) -> None:
        self.end = [0.0, 0.0, 0.0]
        self.cost = [0.0, 0.0, 0.0]

    def allows(self, gen: int, budget: float, now: float) -> bool:
        """Whether ``gen``'s last collection's cost is ``budget`` of the CPU time to ``now``."""
        return now - self.end[gen] >= self.cost[gen] / budget

    def collect(self, gen: int) -> None:
        start = time.process_time()
        gc.collect(gen)
        end = time.process_time()
        self.cost[gen] = end - start
        for g in range(gen + 1):  # an older collection also collected the younger ones
            self.end[g] = end


_PACE = _Pace()  # one per process, as the collector


def collect_due(budget: float | None = BUDGET) -> int:
    """Run the collection CPython would have run by now, if one is due and its pace
    (``budget``, module docs) allows it; its generation (-1 if none). At most one per call: a
    young collection takes every young object, however many steps' worth. Harmless with the
    automatic collector on (it would have run it)."""
    c0, c1, c2 = gc.get_count()
    t0, t1, t2 = gc.get_threshold()
    if t0 <= 0 or c0 <= t0:
        return -1
    # CPython's order and comparisons; a generation not yet allowed gives way to the next due
    due = (2,) * (c2 > t2) + (1,) * (c1 > t1) + (0,)
    now = time.process_time() if budget is not None else 0.0  # one clock read per call
    for gen in due:
        if budget is None or _PACE.allows(gen, budget, now):
            _PACE.collect(gen)
            return gen
    return -1


@contextmanager
def paused() -> Iterator[None]:
    """The automatic collector off in the block (as it was on exit)."""
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()
