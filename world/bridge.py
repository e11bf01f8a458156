"""The world as a bridge to physical robots (``smartswarm world --bridge``).

No physics: the robots move themselves. The bridge waits until every robot process of the
mission is up (its ``alive/host/robot<id>`` token), then declares the world's liveliness token
(the robots' start signal) and, on its own period clock of ``dt`` s, records ground truth in
the usual recording (``world.recording``: ``trajectory.csv``, ``events.jsonl``, ``summary.json``
with the same metrics as a simulated run) and serves the progress line. Poses come from each
robot's ground-truth source when it has one (``drive/<id>/truth``: a motion-capture system, or
a fake robot's true pose), else from the pose estimate in its beacons (``robot/<id>/radio``:
its odometry); ``summary.json``'s ``pose_source`` says which per robot. Status, events and
done come in the robots' act messages, as from simulated hosts (``world.realtime``).

A robot silent (no act) for ``lost_after`` s is declared lost; one whose link drops for less
(its liveliness token gone, e.g. a Wi-Fi cut) is not: it is expected back. At the end the
bridge puts ``end`` (``runtime.platform.robotwire``) so every robot stops its wheels and exits.
"""
from __future__ import annotations

import signal as _signal
import sys
import threading
import time as _time
from typing import Callable

import numpy as np

from runtime.platform import keys, wire
from runtime.platform.rab import BeaconError, decode_beacon
from runtime.platform.rtclock import PeriodClock
from runtime.platform.robotwire import RobotWireError, decode_odometry, encode_end
from world.core import WorldCore
from world.realtime import RealtimeCore, RealtimeWorld

LOST_AFTER = 30.0  # s without an act after which a robot counts as lost


class PoseBoard:
    """Stands in for the physics: the latest known pose of every robot (m, rad)."""

    def __init__(self, xy: np.ndarray, theta: np.ndarray) -> None:
        self.xy = np.array(xy, dtype=np.float64).reshape(-1, 2)
        self.theta = np.array(theta, dtype=np.float64).reshape(-1)

    def step(self, cmd: np.ndarray) -> None:
        """Nothing to integrate: poses arrive from the robots."""


class BridgeCore(RealtimeCore):
    """:class:`RealtimeCore` whose poses are set by the robots' reports."""

    def __init__(self, config: dict, recorder: object = None) -> None:
        super().__init__(config, recorder)
        self.physics = PoseBoard(self.physics.xy, self.physics.theta)  # type: ignore[assignment]
        self.truth = np.zeros(self.n, dtype=bool)  # robot has a ground-truth source
        self.reports = np.zeros(self.n, dtype=np.int64)

    def place(self, rid: int, pose: tuple[float, float, float], truth: bool) -> None:
        """A pose report of robot ``rid`` (estimates are ignored once it has a truth source)."""
        k = self.index.get(int(rid))
        if k is None or (self.truth[k] and not truth):
            return
        self.truth[k] |= truth
        self.physics.xy[k] = pose[:2]
        self.physics.theta[k] = pose[2]
        self.reports[k] += 1

    def summary(self, completed: bool, reason: str, wall: float) -> dict:
        out = super().summary(completed, reason, wall)
        out["bridge"] = True
        out["pose_source"] = {str(int(i)): ("truth" if t else "odometry" if n else "none")
                              for i, t, n in zip(self.ids, self.truth, self.reports)}
        return out


class BridgeWorld(RealtimeWorld):
    """The bridge's loop over a transport (see the module doc)."""

    def __init__(self, cfg: dict, out_dir: str, transport: object, stopping: threading.Event,
                 lost_after: float = LOST_AFTER, progress: Callable[[dict], None] | None = None
                 ) -> None:
        super().__init__(cfg, out_dir, transport, stopping)
        self.lost_after = float(lost_after)
        self.show = progress
        self.beacons = transport.channel(keys.radio(self.run, "*"), capacity=1 << 14)  # type: ignore[attr-defined]
        self.truths = transport.channel(keys.drive_truth("*"), capacity=1 << 14)  # type: ignore[attr-defined]
        self.bad_reports = 0
        self.last_seen: dict[str, float] = {}

    def make_core(self, cfg: dict, recorder: object) -> WorldCore:
        return BridgeCore(cfg, recorder)

    def _alive(self, ev: tuple[str, bytes]) -> None:
        host = keys.last_chunk(ev[0])
        if ev[1] == b"1":
            self.up.add(host)
        else:
            self.up.discard(host)  # a link drop is not a loss: silence for lost_after is

    def _reports(self) -> None:
        core: BridgeCore = self.core  # type: ignore[assignment]
        while (data := self.beacons.try_recv()) is not None:
            if not data:
                continue
            try:
                b = decode_beacon(data)
            except BeaconError:
                self.bad_reports += 1
                continue
            if b.pose is not None:
                core.place(b.sender, b.pose, truth=False)
        while (data := self.truths.try_recv()) is not None:
            if not data:
                continue
            try:
                o = decode_odometry(data, "truth")
            except RobotWireError:
                self.bad_reports += 1
                continue
            core.place(o.robot, (o.x, o.y, o.theta), truth=True)

    def run_clock(self, t0: float) -> tuple[bool, str] | None:
        """Record every ``dt`` s of wall time until the run ends (its (completed, reason)) or
        a stop (None)."""
        core: BridgeCore = self.core  # type: ignore[assignment]
        dt = float(self.cfg["dt"])
        self.tx.token(keys.alive_world(self.run))  # every robot is up: the start signal
        clock = self.clock = PeriodClock(dt, _time.monotonic())
        start = _time.monotonic()
        for host in core.live_hosts():
            self.last_seen[host] = start
        last = t0
        shown = 0.0
        while not self.stopping.is_set():
            if clock.wait(self.stopping):
                break
            now = _time.monotonic()
            self._events()
            before = dict(core.last_act)
            self._drain(now)
            for host, t in core.last_act.items():
                if before.get(host) != t or host not in before:
                    self.last_seen[host] = now
            self._reports()
            if self.stopping.is_set():
                break
            core.advance(now)
            for host in core.live_hosts():
                if now - self.last_seen.get(host, start) > self.lost_after:
                    core.mark_lost(host, f"no act for {self.lost_after:g} s")
            end = core.finished()
            if end is not None:
                return end
            clock.finish(_time.monotonic())
            last = self.progress_due(last, t0)
            if self.show is not None and now - shown >= 1.0:
                shown = now
                self.show(core.progress(_time.perf_counter() - t0))
        return None

    def end(self, completed: bool, reason: str, t0: float, extra: dict | None = None) -> dict:
        self.tx.put(keys.end(self.run), self.sealer.seal("control", encode_end(completed, reason)))
        extra = {**(extra or {}), "malformed_reports": self.bad_reports}
        return super().end(completed, reason, t0, extra)


def run_bridge(cfg: dict, out_dir: str, *, connect: str, zenoh_config: str | None = None,
               startup_timeout: float = 120.0, lost_after: float = LOST_AFTER,
               progress: Callable[[dict], None] | None = None) -> dict:
    """Record a physical run of the resolved config ``cfg`` into ``out_dir``; its summary.
    SIGINT/SIGTERM end it early (recorded as interrupted)."""
    from runtime.platform import signals
    from world.recording import write_config

    write_config(out_dir, cfg)
    stopping = threading.Event()
    world = None

    def on_signal(*_: object) -> None:
        stopping.set()
        if world is not None:
            world.nudge()

    # A thread started before the mask (a BLAS pool) may take a signal: then Python runs the
    # handler in the main thread (it wakes every period); else the watch thread takes it.
    for sig in signals.SIGNALS:
        _signal.signal(sig, on_signal)
    signals.block()
    from runtime.platform.transport import Transport

    tx = Transport.client(connect, zenoh_config)
    try:
        world = BridgeWorld(cfg, out_dir, tx, stopping, lost_after=lost_after, progress=progress)
        watch = signals.SignalWatch(on_signal, poll=0.2)
        watch.start()
        summary = world.loop(startup_timeout)
        watch.stop()
    finally:
        if world is not None:
            world.timer.close()
        tx.close()
    if summary.get("reason") == "hosts did not start":
        missing = sorted(set(world.core.hosts) - world.up) if world is not None else []
        print(f"world: robots did not come up in {startup_timeout:g} s: {', '.join(missing)}",
              file=sys.stderr)
    return summary
