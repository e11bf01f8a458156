"""The world in real-time mode (config ``"clock": "realtime"``; docs/architecture.md,
"Real-time clock").

The world simulates physics in wall-clock time, one step of ``dt`` per period of its own
:class:`runtime.platform.rtclock.PeriodClock`, while every robot host steps on its own clock. Nothing
waits for anything: per period the world takes every ``act/<host>`` that arrived since the last
period (the latest command of a robot wins; its packets queue, one relayed per period, so none
is lost or repeated), steps physics and publishes one ``tick`` for every host: every robot's
pose and the packets relayed this period, from which each host routes its robots with
:class:`runtime.medium.Medium` (the one place that decides who hears whom, as in lockstep):
their poses (simulated odometry), neighbour tables and the packets they hear. A host that
steps late simply finds the latest delivery; a robot whose host sent
nothing for ``STALE`` s gets a zero command (a robot that stops talking stops moving).

Missed deadlines are counted, not hidden: hosts report theirs as ``deadline_missed`` events
(recorded in ``events.jsonl``), the world counts its own late periods, and ``summary.json``
gets ``clock``, ``deadline_misses`` (robot periods without a step done in time),
``deadline_misses_by_robot``, ``robot_periods``, ``missed_deadline_pct`` and
``world_late_periods``. A host silent for ``world.misses_lost`` times ``world.deadline`` s (in
world periods) counts as lost.
"""
from __future__ import annotations

import time as _time
from collections import deque

import numpy as np

from runtime.platform.rtclock import PeriodClock
from runtime.platform.wire import ActBatch
from world.core import WorldCore
from world.world import WorldProcess

STALE = 1.0  # s without an act after which a robot's command is zero
PACKET_BACKLOG = 8  # packets of one robot waiting to be relayed at most (then the oldest goes)


class RealtimeCore(WorldCore):
    """:class:`WorldCore` fed asynchronously: :meth:`take` acts as they come, :meth:`advance`
    once per period."""

    def __init__(self, config: dict, recorder: object = None) -> None:
        super().__init__(config, recorder)  # type: ignore[arg-type]
        self.cmd = np.zeros((self.n, 2), dtype=np.float64)
        self.cmd_at = np.full(self.n, -np.inf)  # monotonic s of each robot's last command
        self.queue: list[deque] = [deque() for _ in range(self.n)]
        self.rows: list[dict] = []
        self.status_changed = False
        self.periods = np.zeros(self.n, dtype=np.int64)  # per robot, as its host reports
        self.missed = np.zeros(self.n, dtype=np.int64)
        self.acts = 0
        self.packets_dropped = 0
        self.last_act: dict[str, int] = {}  # host -> the world period of its last act

    def take(self, act: ActBatch, now: float) -> None:
        """One host's act (its step ``act.t``), whenever it arrives."""
        idx = self.hosts.get(act.host)
        if idx is None or act.host not in self._live:
            return  # unknown or already lost
        if not np.array_equal(act.ids, self.ids[idx]):
            raise ValueError(f"act from {act.host}: robots {act.ids.tolist()} do not match")
        self.acts += 1
        self.last_act[act.host] = self.t
        self.cmd[idx] = act.cmd
        self.cmd_at[idx] = now
        self.periods[idx] = np.maximum(self.periods[idx], int(act.t) + 1)
        for j, k in enumerate(idx):
            p = act.pkt[j]
            if p is not None:
                q = self.queue[k]
                if len(q) >= PACKET_BACKLOG:
                    q.popleft()
                    self.packets_dropped += 1
                q.append(p)
        for robot, kind, fields in act.events:
            if kind == "deadline_missed" and robot in self.index:
                # The periods the late step ran into count as elapsed (missed) periods.
                k = self.index[robot]
                self.missed[k] = max(int(self.missed[k]), int(fields.get("total", 0)))
                self.periods[k] = max(int(self.periods[k]), int(fields.get("periods", 0)))
        self.status_changed |= self._absorb(act, idx, self.rows)

    def advance(self, now: float) -> None:
        """End the period: record, step physics on the latest commands, relay one queued
        packet per robot; ``t += 1``."""
        cmd = self.cmd.copy()
        cmd[now - self.cmd_at > STALE] = 0.0
        if self.dead:
            cmd[self._dead_mask] = 0.0
        if self.recorder is not None:
            self.recorder.events(self.rows)
            if self.status_changed or self.t % self.record_every == 0:
                self.record()
        self.rows = []
        self.status_changed = False
        self.physics.step(cmd)
        self.t += 1
        self._packets = [q.popleft() if q else None for q in self.queue]

    def summary(self, completed: bool, reason: str, wall: float) -> dict:
        out = super().summary(completed, reason, wall)
        periods = int(self.periods.sum())
        missed = int(self.missed.sum())
        out.update({
            "clock": "realtime",
            "deadline_misses": missed,
            "deadline_misses_by_robot": {str(int(i)): int(m) for i, m in zip(self.ids, self.missed)},
            "robot_periods": periods,
            "robot_steps": int(periods - missed),
            "missed_deadline_pct": round(100.0 * missed / periods, 4) if periods else 0.0,
            "acts_received": self.acts,
            "packets_dropped": self.packets_dropped,
        })
        return out


class RealtimeWorld(WorldProcess):
    """The real-time loop over a transport (see the module doc)."""

    ACT_QUEUE = 1 << 16  # acts of a few hundred hosts for several periods, never dropped
    clock: PeriodClock | None = None  # set when the periods start

    def make_core(self, cfg: dict, recorder: object) -> WorldCore:
        return RealtimeCore(cfg, recorder)

    def _drain(self, now: float) -> None:
        core = self.core
        while (data := self.acts.try_recv()) is not None:
            if not data:
                self._events()  # a wake: liveliness or control
                continue
            act = self.accept(data)
            if act is not None:
                core.take(act, now)  # type: ignore[attr-defined]

    def _publish(self) -> None:
        self.put_tick(self.core.state())

    def run_clock(self, t0: float) -> tuple[bool, str] | None:
        """Real time: one period per dt of wall time until the run ends or a stop (None)."""
        core = self.core
        dt = float(self.cfg["dt"])
        last = t0
        clock = self.clock = PeriodClock(dt, _time.monotonic())
        silent_s = self.deadline * self.misses_lost
        silent = max(1, int(round(silent_s / dt)))  # periods
        for host in core.live_hosts():
            core.last_act[host] = core.t  # type: ignore[attr-defined]
        self._publish()
        clock.finish(_time.monotonic())  # period 0: the first tick is out
        while not self.stopping.is_set():
            # Period k starts with step k: physics to t = k dt, ticks out; done
            # before period k + 1 starts, or it is a late period.
            if clock.wait(self.stopping):
                break
            now = _time.monotonic()
            self._events()
            self._drain(now)
            if self.stopping.is_set():
                break
            core.advance(now)  # type: ignore[attr-defined]
            for host in core.live_hosts():
                # Counted in the world's periods, so a world that fell behind (no
                # drain for a while) does not take every host for silent.
                if core.t - core.last_act.get(host, core.t) > silent:  # type: ignore[attr-defined]
                    core.mark_lost(host, f"no act for {silent_s} s")
            end = core.finished()
            if end is not None:
                return end
            self._publish()
            clock.finish(_time.monotonic())
            last = self.progress_due(last, t0)
        return None

    def end_extra(self) -> dict:
        return {"world_late_periods": self.clock.missed if self.clock is not None else 0}
