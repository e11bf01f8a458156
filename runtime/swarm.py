"""``robot.swarm(sid)``: swarms, Buzz's named groups of robots.

A swarm is an int id. Each robot decides for itself whether it is a member (``join``,
``leave``, ``select``); the set operations create a new swarm that this robot joins or not
according to its membership of the operands *now* (a snapshot, as in Buzz)::

    workers = robot.swarm(1)
    workers.select(robot.role == "worker")     # join if true, leave if false
    if workers.in_(): ...                      # Buzz's swarm.in()
    workers.exec(lambda: robot.goto(0.1, 0))   # run only on members
    idle = workers.others(3)                   # swarm 3 = robots not in swarm 1

Membership is gossiped to neighbours: every robot's packet carries its swarm list when it
changes and every ``VMConfig.swarm_period`` steps; a neighbour's entry ages out after
``VMConfig.swarm_max_age`` steps without news. ``robot.neighbors.kin()`` and each
neighbour's ``swarms`` come from this table; ``members()`` lists the robots heard to be in
the swarm (plus this one).
"""
from __future__ import annotations

from typing import Any, Callable

import numpy as np

from runtime.packet import Outbox, pack

_NONE: frozenset = frozenset()


class SwarmTable:
    """Swarm lists gossiped by other robots: ``robot id -> (frozenset, step last heard)``,
    with per-swarm member id arrays for vectorised neighbour masks."""

    __slots__ = ("_entries", "_members", "_arrays", "max_age", "_next_scan")

    def __init__(self, max_age: int) -> None:
        self._entries: dict[int, tuple[frozenset, int]] = {}
        self._members: dict[int, set[int]] = {}
        self._arrays: dict[int, np.ndarray] = {}
        self.max_age = max_age
        # no entry can be stale before this step (oldest "heard" step + max_age + 1), so
        # age() skips its scan of every neighbour until then
        self._next_scan = 0

    def _set(self, rid: int, new: frozenset) -> None:
        old = self._entries.get(rid)
        old_fs = old[0] if old is not None else _NONE
        for sid in old_fs - new:
            self._members[sid].discard(rid)
            self._arrays.pop(sid, None)
        for sid in new - old_fs:
            self._members.setdefault(sid, set()).add(rid)
            self._arrays.pop(sid, None)

    def heard(self, rid: int, swarms: frozenset, step: int) -> None:
        old = self._entries.get(rid)
        if old is None or (old[0] is not swarms and old[0] != swarms):
            self._set(rid, swarms)
        self._entries[rid] = (swarms, step)
        if step + self.max_age + 1 < self._next_scan:
            self._next_scan = step + self.max_age + 1

    def swarms_of(self, rid: int) -> frozenset:
        e = self._entries.get(rid)
        return _NONE if e is None else e[0]

    def age(self, step: int) -> None:
        """Drop entries not refreshed for more than ``max_age`` steps."""
        if step < self._next_scan:
            return
        limit = step - self.max_age
        stale = []
        oldest = None
        for r, (_, t) in self._entries.items():
            if t < limit:
                stale.append(r)
            elif oldest is None or t < oldest:
                oldest = t
        for r in stale:
            self.forget(r)
        # with no entries left, the next heard() sets the next scan
        self._next_scan = (oldest + self.max_age + 1) if oldest is not None else 1 << 62

    def forget(self, rid: int) -> None:
        if rid in self._entries:
            self._set(rid, _NONE)
            del self._entries[rid]

    def members(self, sid: int) -> set[int]:
        return set(self._members.get(sid, ()))

    def member_array(self, sid: int) -> np.ndarray:
        """Sorted int32 ids of the robots heard in swarm ``sid``."""
        a = self._arrays.get(sid)
        if a is None:
            a = self._arrays[sid] = np.array(sorted(self._members.get(sid, ())), dtype=np.int32)
        return a

    def snapshot(self) -> dict[int, list[int]]:
        return {r: sorted(fs) for r, (fs, _) in self._entries.items()}


class SwarmState:
    """This robot's own memberships, the gossip table and the swarm objects."""

    def __init__(self, robot_id: int, outbox: Outbox, max_age: int) -> None:
        self.robot_id = robot_id
        self.mine: set[int] = set()
        self.table = SwarmTable(max_age)
        self._outbox = outbox
        self._swarms: dict[int, Swarm] = {}

    def get(self, sid: int) -> "Swarm":
        if type(sid) is not int:
            raise TypeError(f"swarm id must be an int, not {type(sid).__name__}")
        s = self._swarms.get(sid)
        if s is None:
            s = self._swarms[sid] = Swarm(self, sid)
        return s

    def joined(self) -> set[int]:
        """The swarms this robot is a member of (a method, not a closure: a VM pickles)."""
        return self.mine

    def set_member(self, sid: int, member: bool) -> None:
        if member == (sid in self.mine):
            return
        if member:
            self.mine.add(sid)
        else:
            self.mine.discard(sid)
        self.gossip()

    def gossip(self) -> None:
        """Queue this robot's swarm list (replaces any list still waiting)."""
        self._outbox.push("swarm", "w", "w", pack(sorted(self.mine)), "swarm list")


class Swarm:
    """One swarm as seen by this robot (Buzz's swarm object)."""

    __slots__ = ("_state", "id")

    def __init__(self, state: SwarmState, sid: int) -> None:
        self._state = state
        self.id = sid

    def join(self) -> None:
        """Make this robot a member."""
        self._state.set_member(self.id, True)

    def leave(self) -> None:
        """Make this robot stop being a member."""
        self._state.set_member(self.id, False)

    def select(self, condition: bool) -> None:
        """Join if ``condition`` is true, leave otherwise."""
        self._state.set_member(self.id, bool(condition))

    def in_(self) -> bool:
        """True if this robot is a member (Buzz's ``swarm.in()``)."""
        return self.id in self._state.mine

    def exec(self, fn: Callable[[], Any]) -> Any:
        """Call ``fn()`` if this robot is a member; returns its result (or ``None``)."""
        return fn() if self.id in self._state.mine else None

    def members(self) -> set[int]:
        """Robots known (by gossip, or this one) to be members."""
        m = self._state.table.members(self.id)
        if self.id in self._state.mine:
            m.add(self._state.robot_id)
        return m

    def _derive(self, sid: int, member: bool) -> "Swarm":
        s = self._state.get(sid)
        self._state.set_member(sid, member)
        return s

    def others(self, sid: int) -> "Swarm":
        """Create swarm ``sid`` of the robots not in this swarm."""
        return self._derive(sid, not self.in_())

    def union(self, sid: int, other: "Swarm") -> "Swarm":
        """Create swarm ``sid`` of the robots in this swarm or in ``other``."""
        return self._derive(sid, self.in_() or other.in_())

    def intersection(self, sid: int, other: "Swarm") -> "Swarm":
        """Create swarm ``sid`` of the robots in both this swarm and ``other``."""
        return self._derive(sid, self.in_() and other.in_())

    def difference(self, sid: int, other: "Swarm") -> "Swarm":
        """Create swarm ``sid`` of the robots in this swarm but not in ``other``."""
        return self._derive(sid, self.in_() and not other.in_())
