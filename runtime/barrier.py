"""``robot.barrier(name, members=..., timeout=...)``: wait until every member is ready.

A barrier is a primitive, built on one system stigmergy per barrier (``"!bar:<name>"``,
merge rule "max"): each member writes under its robot id the number of rounds it has
completed, so the barrier floods, relays, repairs and converges exactly like any stigmergy::

    b = robot.barrier("reached", members=guide_ids, timeout=120.0)
    ...
    if target_reached:
        b.ready()                  # this robot is ready for the current epoch
    if b.passed():                 # every member (not forgotten) is ready
        state = "shaping"
    b.wait(lambda: robot.log("all_reached"))   # or: a callback, once per epoch

Epochs: ``ready()`` is idempotent (call it every step while the condition holds). Once the
barrier has passed, ``next()`` opens the next epoch, so the same name can be reused for each
transition; members ahead by an epoch count as ready for the epochs behind them. ``epoch`` is
the epoch this robot is in.

Membership: an explicit iterable of robot ids, or a swarm (``robot.swarm(2)`` or its int
id): then the members are the robots registered in the barrier (every member registers when
it creates the barrier) plus those gossiped as members of the swarm; give ``count`` (the
number of members expected) so the barrier cannot pass before a slow member registered.

Failures: ``forget(robot_id)`` removes a member known dead (the VM does it for every robot
in ``TickIn.dead``). With ``timeout`` (s, counted from this robot's ``ready()``) the barrier
reports ``timed_out()`` and ``missing()`` lists the members not ready; the VM logs a
``barrier_timeout`` event naming them once per epoch. A timed-out barrier does not pass:
the script decides (forget the missing members, or give up); ``arrive()`` is the common
choice in one call: ready, and on a timeout forget the missing members and go on.
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Any, Callable, Iterable

if TYPE_CHECKING:
    from runtime.stigmergy import StigmergyHub
    from runtime.swarm import Swarm, SwarmState

PREFIX = "!bar:"


class Barrier:
    """One barrier as seen by this robot (see the module docs)."""

    def __init__(self, hub: "StigmergyHub", swarms: "SwarmState", robot_id: int, name: str,
                 members: "Iterable[int] | Swarm | int", timeout: float | None,
                 count: int | None, dead: Iterable[int] = ()) -> None:
        self.name = name
        self._hub = hub
        self._robot_id = robot_id
        self._stig = hub.open(PREFIX + name, "max", cls="barrier")
        self._swarm: Swarm | None = None
        self._explicit: frozenset[int] | None = None
        self.timeout: float | None = None
        self.count: int | None = None
        self.configure(swarms, members, timeout, count)
        self.epoch = 0
        self._passed_epoch = -1
        self._since: float | None = None     # time of this robot's ready() in this epoch
        self._timeout_reported = -1
        self._callbacks: list[Callable[[], Any]] = []
        self.forgotten: set[int] = set(dead)   # robots already known lost
        if self._is_member():
            self._stig.put(robot_id, 0)      # registration

    def configure(self, swarms: "SwarmState", members: Any, timeout: float | None,
                  count: int | None) -> None:
        from runtime.swarm import Swarm
        if members is None:
            pass  # keep the membership given at creation
        elif isinstance(members, Swarm):
            self._swarm, self._explicit = members, None
        elif type(members) is int:
            self._swarm, self._explicit = swarms.get(members), None
        else:
            try:
                ids = frozenset(members)
            except TypeError:
                raise TypeError(f"barrier {self.name!r} members: expected a swarm, a swarm id "
                                f"or an iterable of robot ids, not {type(members).__name__}"
                                ) from None
            if not all(type(i) is int for i in ids):
                raise TypeError(f"barrier {self.name!r} members: robot ids must be ints")
            self._swarm, self._explicit = None, ids
        if timeout is not None and not (isinstance(timeout, (int, float)) and timeout > 0):
            raise ValueError(f"barrier {self.name!r} timeout: expected a number of seconds > 0 "
                             f"or None, got {timeout!r}")
        if count is not None and (type(count) is not int or count < 1):
            raise ValueError(f"barrier {self.name!r} count: expected an int >= 1, got {count!r}")
        if timeout is not None:
            self.timeout = float(timeout)
        if count is not None:
            self.count = count

    def _is_member(self) -> bool:
        if self._explicit is not None:
            return self._robot_id in self._explicit
        return self._swarm is not None and self._swarm.in_()

    def members(self) -> set[int]:
        """The robots this barrier waits for (forgotten ones excluded)."""
        if self._explicit is not None:
            m = set(self._explicit)
        else:
            m = set(self._swarm.members()) if self._swarm is not None else set()
            m.update(k for k in self._stig.entries if type(k) is int)
        m.difference_update(self.forgotten)
        return m

    def _reached(self, rid: int) -> int:
        e = self._stig.entries.get(rid)
        if e is None or e.dtime is not None:
            return -1
        v = e.value
        return v if type(v) is int else -1

    def ready(self) -> None:
        """Declare this robot ready for the current epoch (idempotent)."""
        if self._since is None or self._reached(self._robot_id) < self.epoch + 1:
            self._since = self._hub.time
        self._stig.put(self._robot_id, self.epoch + 1)

    def next(self) -> int:
        """Open the next epoch (after this one passed); returns the new epoch number."""
        if self._passed_epoch != self.epoch and not self.passed():
            raise RuntimeError(f"barrier {self.name!r}: next() before epoch {self.epoch} "
                               f"passed (missing {self.missing()})")
        self.epoch += 1
        self._since = None
        return self.epoch

    def is_ready(self) -> bool:
        """True if this robot declared itself ready for the current epoch."""
        return self._reached(self._robot_id) >= self.epoch + 1

    def missing(self) -> list[int]:
        """Members not (yet known to be) ready for the current epoch, sorted."""
        need = self.epoch + 1
        return sorted(m for m in self.members() if self._reached(m) < need)

    def passed(self) -> bool:
        """True once every member is ready for the current epoch (stays true until
        ``next()``)."""
        if self._passed_epoch == self.epoch:
            return True
        m = self.members()
        if self.count is not None and len(m) + len(self.forgotten) < self.count:
            return False
        if not m or self.missing():
            return False
        self._passed_epoch = self.epoch
        return True

    def timed_out(self) -> bool:
        """True if ``timeout`` s passed since this robot's ``ready()`` without passing."""
        return (self.timeout is not None and self._since is not None
                and self._passed_epoch != self.epoch
                and self._hub.time - self._since > self.timeout)

    def arrive(self) -> bool:
        """Ready, then passed: the usual pattern in one call (call it every step).

        Marks this robot ready and returns True once the barrier passed. When it times out,
        the members still missing are forgotten, so one broken member cannot hold the rest
        forever (the VM has logged ``barrier_timeout`` naming them), and it passes with those
        left.
        """
        if not self.is_ready():
            self.ready()
        if self.passed():
            return True
        if self.timed_out():
            for rid in self.missing():
                self.forget(rid)
            return self.passed()
        return False

    def wait(self, fn: Callable[[], Any]) -> None:
        """Call ``fn()`` (before a step) once the current epoch passes."""
        self._callbacks.append(fn)

    def forget(self, rid: int) -> None:
        """Stop waiting for robot ``rid`` (known dead)."""
        self.forgotten.add(rid)

    def poll(self, log: Callable[..., None]) -> None:
        """Run by the VM before each step: callbacks and timeout reports."""
        if self._callbacks and self.passed():
            cbs, self._callbacks = self._callbacks, []
            for fn in cbs:
                fn()
        if self._timeout_reported != self.epoch and self.timed_out():
            self._timeout_reported = self.epoch
            log("barrier_timeout", barrier=self.name, epoch=self.epoch, missing=self.missing())

    def snapshot(self) -> dict:
        return {"epoch": self.epoch, "passed": self._passed_epoch == self.epoch,
                "members": sorted(self.members()), "missing": self.missing(),
                "forgotten": sorted(self.forgotten)}
