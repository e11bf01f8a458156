"""``Robot``: the context handed to every script hook; all a script can see and do.

Attributes (read them, do not assign them): ``id`` (int), ``role`` (str), ``params`` (dict,
mission data from the launcher), ``dt`` (s, one control step), ``step_count`` (int),
``time`` (s), ``rng`` (``numpy.random.Generator``, one stream per robot derived from the run
seed and the id), ``pose`` (``Pose(x, y, theta)`` in the world frame, m and rad, or ``None``
on a robot without localization), ``neighbors`` (``runtime.neighbors.Neighbors``),
``lost`` (ids the platform reported lost), ``finished`` (the reason given to ``finish``).

Read-write: ``status`` (dict of scalars the world records when it changes).

Actions: ``goto(vx, vy)`` (m/s, robot frame; last call in a step wins, no call stands still),
``goto_by(law, item)`` (the command ``law([item])[0]``, which a host computes for all its
robots using the same ``law`` in one call), ``log(kind, **fields)``, ``finish(reason)``, and
the primitives ``stigmergy(sid, merge=...)``, ``swarm(sid)``, ``barrier(name, members=...,
timeout=...)``.

The VM's side: ``runtime/vm.py`` drives the robot through the ``vm_*`` methods only (start a
step, report lost robots, poll the barriers, collect the step's output); a script never
calls them.
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, Callable, Iterable, NamedTuple, Sequence

import numpy as np

from runtime.barrier import Barrier
from runtime.packet import pack
from runtime.script import Pose

if TYPE_CHECKING:
    from runtime.neighbors import Neighbors
    from runtime.merge import MergeFn
    from runtime.stigmergy import Stigmergy, StigmergyHub
    from runtime.swarm import Swarm, SwarmState


#: a command law: the (n, 2) velocities (m/s, robot frame) of n robots' inputs
Law = Callable[[Sequence[Any]], np.ndarray]


class Deferred(NamedTuple):
    """A step's command still to compute: ``law([item])[0]`` (:meth:`Robot.goto_by`)."""
    law: Law
    item: Any


def resolve(pending: Sequence[Deferred]) -> list[tuple[tuple[float, float] | None, str | None]]:
    """The commands of ``pending`` (m/s), computed per law in one call for all that share it:
    per entry ``(cmd, None)``, or ``(None, error)`` when its law raised or gave a velocity that
    is not finite. A law that raises for the batch is asked again item by item, so one robot's
    bad input fails that robot only."""
    out: list[tuple[tuple[float, float] | None, str | None]] = [(None, None)] * len(pending)
    groups: dict[int, list[int]] = {}
    for i, d in enumerate(pending):
        groups.setdefault(id(d.law), []).append(i)
    for rows in groups.values():
        law = pending[rows[0]].law
        try:
            v = law([pending[i].item for i in rows])
            got = [(i, v[j]) for j, i in enumerate(rows)]
        except Exception:
            got = []
            for i in rows:
                try:
                    got.append((i, law([pending[i].item])[0]))
                except Exception as exc:  # noqa: BLE001 (the robot's error, reported)
                    out[i] = (None, f"goto_by: {type(exc).__name__}: {exc}")
        for i, row in got:
            vx, vy = row.tolist() if isinstance(row, np.ndarray) else (row[0], row[1])
            vx, vy = float(vx), float(vy)
            out[i] = ((vx, vy), None) if math.isfinite(vx) and math.isfinite(vy) else \
                (None, f"goto_by: velocity must be finite, got ({vx}, {vy})")
    return out


class Robot:
    """The per-robot script context (see the module docs)."""

    def __init__(self, robot_id: int, role: str, params: dict, dt: float, seed: int,
                 neighbors: "Neighbors", hub: "StigmergyHub", swarms: "SwarmState") -> None:
        self.id = robot_id
        self.role = role
        self.params = params
        self.dt = dt
        self.step_count = 0
        self.time = 0.0
        self.rng: np.random.Generator = np.random.default_rng(
            np.random.SeedSequence([seed, robot_id]))
        self.pose: Pose | None = None
        self.neighbors = neighbors
        self.status: dict[str, Any] = {}
        self._hub = hub
        self._swarms = swarms
        self._barriers: dict[str, Barrier] = {}
        self._dead: set[int] = set()          # robots the VM was told are lost
        self._cmd = (0.0, 0.0)
        self._events: list[tuple[str, dict]] = []
        self._done: str | None = None
        self._done_reported = False

    def goto(self, vx: float, vy: float) -> None:
        """Command the velocity vector ``(vx, vy)`` m/s in the robot frame (x forward, y left)."""
        vx = float(vx)
        vy = float(vy)
        if not (math.isfinite(vx) and math.isfinite(vy)):
            raise ValueError(f"goto: velocity must be finite, got ({vx}, {vy})")
        self._cmd = (vx, vy)

    def goto_by(self, law: Law, item: Any) -> None:
        """Command the velocity ``law([item])[0]`` (m/s, robot frame), as ``goto`` would.
        ``law`` computes the commands of many robots' items at once and must give each the
        command it gives it alone: a host evaluates it once for all its robots that used it
        this step, after every script's step. A law that fails or gives a velocity that is not
        finite is this robot's error (it stands still), as a failing ``goto``."""
        self._cmd = Deferred(law, item)

    def log(self, kind: str, **fields: Any) -> None:
        """Record an event ``kind`` with msgpack-able ``fields`` in the run's event log."""
        pack(fields)  # a field the event log cannot hold fails here, not in the host
        self._events.append((str(kind), fields))

    def finish(self, reason: str = "done") -> None:
        """Declare this robot's mission complete (reported once)."""
        if self._done is None:
            self._done = str(reason)

    @property
    def lost(self) -> frozenset[int]:
        """Robots the platform reported lost (``TickIn.dead``); barriers already ignore them."""
        return frozenset(self._dead)

    @property
    def finished(self) -> str | None:
        """The reason given to ``finish``, or ``None``."""
        return self._done

    def stigmergy(self, sid: int | str, merge: "str | MergeFn | None" = None) -> "Stigmergy":
        """The virtual stigmergy ``sid`` (created on first use); see ``runtime.stigmergy``.
        Ids are ints or strs; strs starting with "!" are reserved for the runtime."""
        if isinstance(sid, str) and sid.startswith("!"):
            raise ValueError(f"stigmergy id {sid!r}: ids starting with '!' are reserved for "
                             f"the runtime (barriers)")
        return self._hub.open(sid, merge)

    def swarm(self, sid: int) -> "Swarm":
        """The swarm ``sid`` (created on first use, this robot not a member); see
        ``runtime.swarm``."""
        return self._swarms.get(sid)

    def barrier(self, name: str, members: "Iterable[int] | Swarm | int | None" = None, *,
                timeout: float | None = None, count: int | None = None) -> Barrier:
        """The barrier ``name`` (created on first use; later calls update members and
        timeout when given); see ``runtime.barrier``."""
        if not isinstance(name, str) or not name:
            raise ValueError(f"barrier name must be a non-empty str, got {name!r}")
        b = self._barriers.get(name)
        if b is None:
            if members is None:
                raise ValueError(f"barrier {name!r}: members are required when it is created "
                                 f"(a swarm, a swarm id or an iterable of robot ids)")
            b = self._barriers[name] = Barrier(self._hub, self._swarms, self.id, name, members,
                                               timeout, count, dead=self._dead)
        else:
            b.configure(self._swarms, members, timeout, count)
        return b

    # -- the VM's side (runtime/vm.py calls these; scripts do not) --

    def vm_begin(self, step: int, time: float, pose: Pose | None) -> None:
        """Start control step ``step`` at ``time`` s with ``pose`` (``None`` without
        localization); the command is reset to stand still."""
        self.step_count = step
        self.time = time
        self.pose = pose
        self._cmd = (0.0, 0.0)

    def vm_lost(self, rid: int) -> bool:
        """Robot ``rid`` is reported lost: barriers stop waiting for it. ``True`` if that is
        news (it was not known lost)."""
        if rid in self._dead:
            return False
        self._dead.add(rid)
        for b in self._barriers.values():
            b.forget(rid)
        return True

    def vm_forget(self, rid: int) -> None:
        """Barriers stop waiting for robot ``rid`` (without marking it lost)."""
        for b in self._barriers.values():
            b.forget(rid)

    def vm_poll_barriers(self) -> None:
        """Poll every barrier (timeouts are logged as events); an exception propagates."""
        if self._barriers:
            log = self.log
            for b in self._barriers.values():
                b.poll(log)

    def vm_output(self) -> tuple[tuple[float, float], list[tuple[str, dict]], str | None]:
        """The step's ``(cmd, events, done)``: the last ``goto`` (m/s, robot frame), the
        events logged since the last call (handed over, the log starts empty again), and the
        ``finish`` reason the first time it is asked after ``finish`` (else ``None``)."""
        events = self._events
        if events:
            self._events = []
        else:
            events = []
        done = None
        if self._done is not None and not self._done_reported:
            self._done_reported = True
            done = self._done
        return self._cmd, events, done

    def vm_barriers(self) -> dict[str, dict]:
        """``{name: snapshot}`` of every barrier, for ``VM.snapshot``."""
        return {n: b.snapshot() for n, b in self._barriers.items()}
