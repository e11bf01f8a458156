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

Collection timing never changes results (scripts see no finalizer order we depend on); the
only cost is that garbage cycles live up to one step longer.
"""
from __future__ import annotations

import gc


class IdleGC:
    """Automatic collection off while active; :meth:`collect` at idle moments.

    ``with IdleGC() as idle: ... idle.collect() ...`` restores the automatic collector on
    exit (also on an exception), so code after the loop runs as before.
    """

    def __init__(self, freeze: bool = True, unfreeze: bool = False) -> None:
        self.freeze = freeze
        self.unfreeze = unfreeze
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
        gen = collect_due()
        if gen >= 0:
            self.collections[gen] += 1
        return gen


def collect_due() -> int:
    """Run the collection CPython would have run by now, if one is due; its generation (-1 if
    none). At most one per call: a young collection takes every young object, however many
    steps' worth. Harmless with the automatic collector on (it would have run it)."""
    c0, c1, c2 = gc.get_count()
    t0, t1, t2 = gc.get_threshold()
    if t0 <= 0 or c0 <= t0:
        return -1
    gen = 2 if c2 > t2 else 1 if c1 > t1 else 0  # CPython's order and comparisons
    gc.collect(gen)
    return gen
