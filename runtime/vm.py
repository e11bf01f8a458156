"""The VM: runs one robot's script, one control step per ``tick``.

Hosts (one per process, or many packed in one process) and the local simulator drive VMs::

    vm = VM(7, Aggregate(), role="worker", seed=1, params={}, localization=False)
    vm.start()                           # script.init
    out = vm.tick(TickIn(step=0, time=0.0, pose=None, nbr_ids=..., nbr_dist=...,
                         nbr_azi=..., inbox=[], dead=[]))
    out.cmd, out.packet                  # (vx, vy) m/s robot frame; bytes | None
    vm.stop()                            # script.destroy

A tick: refresh the neighbour table, forget the dead, decode the inbox (malformed packets
are counted and dropped) and run the listeners and stigmergy merges, poll the barriers, run
``step()``, then build at most one outgoing packet of at most ``VMConfig.packet_budget``
bytes. A tick taking more than ``VMConfig.step_budget`` s is counted and logged
(``overrun`` event, at most once per 100 steps). An exception in a hook is caught: the tick
reports it in ``TickOut.error`` (robot id and traceback; a failure repeating at the same
place is reported once and counted in ``stats["errors"]``), commands zero velocity, and the
VM keeps going.
"""
from __future__ import annotations

import sys
import traceback
from dataclasses import dataclass, field, fields
from time import perf_counter
from typing import Any

import numpy as np

from runtime.neighbors import Neighbors
from runtime.packet import MalformedPacket, Outbox, decode, decode_shared
from runtime.robot import Deferred, Robot, resolve
from runtime.script import Pose, Script
from runtime.stigmergy import StigmergyHub
from runtime.swarm import SwarmState


@dataclass(frozen=True)
class VMConfig:
    """Runtime limits and periods. Steps are control steps (``dt`` s each)."""

    dt: float = 0.1                  # s per control step
    packet_budget: int = 4096        # bytes per outgoing packet (one packet per step)
    digest_period: int = 10          # steps: shortest digest interval (Trickle's Imin)
    digest_period_max: int | None = None  # steps: longest interval (Trickle's Imax);
    #                                       None = 8 x digest_period
    digest_redundancy: int = 2       # matching digests heard that suppress our own
    digest_max: int = 8              # stigmergy digests per packet at most
    echo_delay: int = 2              # steps before resending a version too few echoed; 0 = off
    relay_fanout: int = 4            # robots per neighbourhood that relay a new version of a
    #                                  stigmergy they never opened at once (the others relay it
    #                                  at the echo check if too few echoed it), and that answer
    #                                  a differing digest with their own; 0 = all do
    swarm_period: int = 20           # steps between swarm membership gossips
    swarm_max_age: int = 60          # steps before a silent neighbour's swarm list expires
    query_backoff: int = 50          # steps between queries of one unknown key; 0 = never
    tombstone_ttl: float = 60.0      # s a deleted key's tombstone is kept
    broadcast_queue: int = 64        # pending broadcast topics at most
    stigmergy_queue: int = 4096      # pending stigmergy items at most
    barrier_queue: int = 256         # pending barrier items at most
    step_budget: float = 0.05        # s of CPU a tick (listeners + step) may take

    def __post_init__(self) -> None:
        limits = {"dt": (1e-4, 10.0), "packet_budget": (256, 1 << 20),
                  "digest_period": (1, 10**6), "digest_period_max": (1, 10**7),
                  "digest_redundancy": (1, 1000), "digest_max": (1, 1024),
                  "echo_delay": (0, 1000), "relay_fanout": (0, 10**6),
                  "swarm_period": (1, 10**6),
                  "swarm_max_age": (1, 10**6), "query_backoff": (0, 10**6),
                  "tombstone_ttl": (0.0, 1e9), "broadcast_queue": (1, 10**6),
                  "stigmergy_queue": (1, 10**7), "barrier_queue": (1, 10**6),
                  "step_budget": (1e-6, 1e3)}
        for f in fields(self):
            v = getattr(self, f.name)
            if v is None and f.name == "digest_period_max":
                continue
            lo, hi = limits[f.name]
            kind = float if f.type == "float" else int
            ok = (isinstance(v, (int, float)) if kind is float else type(v) is int)
            if not ok or not lo <= v <= hi:
                raise ValueError(f"VMConfig.{f.name}: expected {kind.__name__} in "
                                 f"[{lo}, {hi}], got {v!r}")
        if self.digest_period_max is not None and self.digest_period_max < self.digest_period:
            raise ValueError(f"VMConfig.digest_period_max: expected >= digest_period "
                             f"({self.digest_period}), got {self.digest_period_max}")


@dataclass(slots=True)
class TickIn:
    """What a VM receives each step (see docs/CONTRACTS.md section 2)."""

    step: int
    time: float                                  # s
    pose: tuple[float, float, float] | None      # world frame m, rad; None = no localization
    nbr_ids: np.ndarray                          # int32[k]
    nbr_dist: np.ndarray                         # float32[k], m
    nbr_azi: np.ndarray                          # float32[k], rad, robot frame
    inbox: list[bytes] = field(default_factory=list)   # raw packets, by sender id
    dead: list[int] = field(default_factory=list)      # robots known lost
    nbr_xy: np.ndarray | None = None             # float64[k, 2] m, robot frame, read-only:
                                                 # dist·(cos, sin)(azi), if the host has it


@dataclass(slots=True)
class TickOut:
    """What a VM answers each step."""

    cmd: tuple[float, float] | Deferred          # (vx, vy) m/s, robot frame; Deferred
                                                 # only with ``VM.defer`` (the host resolves)
    packet: bytes | None                         # at most one per step
    status: dict | None                          # only when changed
    events: list                                 # [(kind, fields)]
    done: str | None                             # reason, reported once
    error: str | None                            # traceback of a hook that raised


_ZERO = (0.0, 0.0)
_STATUS_TYPES = (int, float, str, bool, type(None))


class VM:
    """One robot's script runtime (see the module docs)."""

    # packets decoded through the process's cache (runtime.packet.decode_shared), which pays
    # where several VMs of one process hear the same packet; a host of one robot, which
    # hears each packet once, turns it off (a class default: a checkpointed VM has none)
    shared_decode = True

    def __init__(self, robot_id: int, script: Script, *, role: str, seed: int, params: dict,
                 localization: bool, config: VMConfig = VMConfig()) -> None:
        if type(robot_id) is not int or not 0 <= robot_id < 2**31:
            raise ValueError(f"VM robot_id: expected an int in [0, 2**31), got {robot_id!r}")
        if not isinstance(script, Script):
            raise TypeError(f"VM script: expected a runtime.Script, got {type(script).__name__}")
        self.id = robot_id
        self.script = script
        self.localization = bool(localization)
        self.config = config
        c = config
        self.outbox = Outbox(robot_id, c.packet_budget,
                             {"broadcast": c.broadcast_queue, "stigmergy": c.stigmergy_queue,
                              "barrier": c.barrier_queue, "swarm": 4})
        self.swarms = SwarmState(robot_id, self.outbox, c.swarm_max_age)
        self.hub = StigmergyHub(robot_id, self.outbox, on_error=self._fail,
                                digest_period=c.digest_period,
                                digest_max=c.digest_max, query_backoff=c.query_backoff,
                                tombstone_ttl=c.tombstone_ttl,
                                digest_period_max=c.digest_period_max,
                                digest_redundancy=c.digest_redundancy,
                                echo_delay=c.echo_delay, relay_fanout=c.relay_fanout)
        self.neighbors = Neighbors(self.outbox, self.swarms.table, self.swarms.joined)
        self.robot = Robot(robot_id, role, params, c.dt, seed, self.neighbors, self.hub,
                           self.swarms)
        self.stats = {"ticks": 0, "packets_in": 0, "malformed": 0, "errors": 0, "overruns": 0}
        self._overrun_logged = -(10**9)
        self._last_status: dict = {}
        self._pending_error: str | None = None
        self._last_error: tuple | None = None
        self._started = False
        # a host stepping several VMs sets this: a ``goto_by`` command is left in TickOut.cmd
        # for it to compute with the others' (runtime.robot.resolve); else computed here
        self.defer = False

    # -- lifecycle --

    def start(self) -> None:
        """Run ``script.init``; an exception is reported in the first ``TickOut``."""
        self._started = True
        self._guard(self.script.init)

    def stop(self) -> None:
        """Run ``script.destroy`` (exceptions are swallowed and counted)."""
        if self._started:
            self._started = False
            self._guard(self.script.destroy)

    def _guard(self, hook: Any) -> bool:
        try:
            hook(self.robot)
            return True
        except Exception:
            self._fail()
            return False

    def _fail(self) -> None:
        self.stats["errors"] += 1
        exc = sys.exc_info()[1]
        tb = exc.__traceback__
        while tb is not None and tb.tb_next is not None:
            tb = tb.tb_next
        # A script failing every step is reported once: skip formatting repeats (it is slow).
        # (plain values only: a VM pickles, for world.checkpoint)
        code = tb.tb_frame.f_code if tb else None
        sig = (f"{type(exc).__module__}.{type(exc).__qualname__}", str(exc),
               (code.co_filename, code.co_name) if code else None, tb.tb_lineno if tb else 0)
        if sig == self._last_error or self._pending_error is not None:
            return
        self._last_error = sig
        self._pending_error = f"robot {self.id}: " + traceback.format_exc()

    def forget(self, rid: int) -> None:
        """Stop waiting for robot ``rid`` in barriers and drop its swarm gossip."""
        self.robot.vm_forget(rid)
        self.swarms.table.forget(rid)

    # -- one step --

    def tick(self, t: TickIn) -> TickOut:
        """Listeners, then ``step()``; returns the command and the outgoing packet."""
        r = self.robot
        step = t.step
        p = t.pose
        r.vm_begin(step, t.time, Pose(float(p[0]), float(p[1]), float(p[2]))
                   if self.localization and p is not None else None)
        self.neighbors.vm_refresh(t.nbr_ids, t.nbr_dist, t.nbr_azi, t.nbr_xy)
        if t.dead:
            forget = self.swarms.table.forget
            for d in t.dead:
                if r.vm_lost(d):
                    forget(d)
        c = self.config
        self.hub.tick(step, t.time, (step + self.id) % c.digest_period == 0, t.nbr_ids)
        if (step + self.id) % c.swarm_period == 0:
            self.swarms.table.age(step)
            if self.swarms.mine:
                self.swarms.gossip()
        t0 = perf_counter()
        if t.inbox:
            self._receive(t.inbox, step)
        self.hub.resend()
        try:
            r.vm_poll_barriers()
        except Exception:
            self._fail()
        ok = self._guard(self.script.step)
        self.stats["ticks"] += 1
        took = perf_counter() - t0
        if took > self.config.step_budget:
            self._overrun(step, took)
        return self._out(ok)

    def _overrun(self, step: int, took: float) -> None:
        # Counted every time, logged at most once per 100 steps so a slow host is not
        # buried in its own reports.
        self.stats["overruns"] += 1
        if step - self._overrun_logged >= 100:
            self._overrun_logged = step
            self.robot.log("overrun", seconds=round(took, 6),
                           budget=self.config.step_budget, count=self.stats["overruns"])

    def _receive(self, inbox: list[bytes], step: int) -> None:
        stats = self.stats
        stats["packets_in"] += len(inbox)
        hub = self.hub
        heard = self.swarms.table.heard
        deliver = self.neighbors.vm_deliver
        me = self.id
        shared = self.shared_decode
        for pkt in inbox:
            try:
                msg = decode_shared(pkt, step) if shared else decode(pkt)
            except MalformedPacket:
                stats["malformed"] += 1
                continue
            sender = msg["s"]
            if sender == me:
                continue
            rest = len(msg) - 2      # fields besides v and s
            w = msg.get("w")
            if w is not None:
                heard(sender, w, step)
                rest -= 1
            b = msg.get("b")
            if b is not None:
                rest -= 1
            if rest:                 # stigmergy traffic (the common packet has w and b only)
                try:
                    g = msg.get("g")
                    if g:
                        hub.on_entries(g)
                    q = msg.get("q")
                    if q:
                        hub.on_queries(q)
                    z = msg.get("z")
                    d = msg.get("d")
                    if z is not None or d:
                        hub.on_sync(z, d)
                except Exception:
                    self._fail()  # a runtime bug must not take the robot down; next packet
            if b:
                for topic, value in b:
                    try:
                        deliver(topic, value, sender)
                    except Exception:
                        self._fail()  # the listener raised; the other messages still go

    def _out(self, ok: bool) -> TickOut:
        r = self.robot
        cmd, events, done = r.vm_output()
        if not ok:
            cmd = _ZERO
        elif type(cmd) is Deferred and not self.defer:
            cmd, error = resolve([cmd])[0]
            if error is not None:
                self.stats["errors"] += 1
                self._pending_error = self._pending_error or f"robot {self.id}: {error}"
                cmd = _ZERO
        status = None
        if r.status != self._last_status:
            status = {k: (v.item() if isinstance(v, np.generic) else v)
                      for k, v in r.status.items()}
            self._last_status = dict(r.status)
            bad = [k for k, v in status.items()
                   if not isinstance(k, str) or not isinstance(v, _STATUS_TYPES)]
            if bad:
                k = bad[0]
                self._pending_error = self._pending_error or (
                    f"robot {self.id}: status[{k!r}] = {status[k]!r}: expected str keys and "
                    f"scalar values (int, float, str, bool, None)")
                status = {k: v for k, v in status.items() if k not in bad}
        error = self._pending_error
        self._pending_error = None
        return TickOut(cmd, self.outbox.build(), status, events, done, error)

    # -- introspection --

    def snapshot(self) -> dict:
        """The robot's state: status, stigmergy replicas, swarms, barriers and counters."""
        r = self.robot
        stats = dict(self.stats)
        stats.update(self.hub.stats)
        stats["packets_out"] = self.outbox.sent_packets
        stats["bytes_out"] = self.outbox.sent_bytes
        stats["relay_oversize_dropped"] = self.outbox.oversize_dropped
        stats["queue_dropped"] = {c: q.dropped for c, q in self.outbox.queues.items()}
        return {"id": self.id, "role": r.role, "step": r.step_count, "time": r.time,
                "status": dict(r.status), "done": r.finished,
                "stigmergy": self.hub.snapshot(),
                "swarms": {"mine": sorted(self.swarms.mine),
                           "heard": {str(k): v for k, v in self.swarms.table.snapshot().items()}},
                "barriers": r.vm_barriers(),
                "stats": stats}
