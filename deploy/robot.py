"""One physical robot's process: its script as the only VM, on its own 10 Hz clock.

``smartswarm robot --id ID --mission FILE`` (``deploy.cmd_robot``) ends in :func:`run_robot`.
The robot process runs on the robot's computer (or, in tests, one per fake robot). Per control
period (``dt`` of the mission, wall time, ``runtime.platform.rtclock.PeriodClock``; late steps counted
as missed deadlines, not hidden) it:

1. reads its pose estimate from the driver (``deploy.drivers``),
2. builds its range-and-bearing view from the other robots' beacons heard since the last step
   (``runtime.platform.rab``: the deployment medium),
3. steps the VM (``runtime.platform.hostcore.HostCore`` with one robot: the same path a simulated host
   takes), sends the command to the driver (zero if the odometry is older than
   ``odom_timeout``), broadcasts its beacon (pose estimate + packet) on ``robot/<id>/radio``,
   and its status, events and done on ``act/robot<id>`` (the act message of the simulated
   hosts, so the bridge world records them the same way; the full status once a second, so a
   bridge that missed a change catches up).

It prints its state once a second. While its router is unreachable it stops the wheels and
holds its VM (no step without neighbours to hear: a paused period, counted); it goes on when
the router is back (zenoh reconnects), and exits, wheels stopped, when the router has been gone
longer than ``router_grace`` s (exit code 3). SIGINT/SIGTERM and the bridge's ``end`` message
stop the wheels and end it with code 0. With ``start = "world"`` (the default) it waits for the
bridge world's liveliness token before its first step, so the swarm starts together.
"""
from __future__ import annotations

import re
import signal as _signal
import sys
import threading
import time as _time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from runtime.platform import auth, keys, signals, wire
from runtime.platform.hostcore import HostCore, ScriptError
from runtime.platform.rab import RabMedium, encode_beacon
from runtime.platform.rtclock import PeriodClock
from runtime.platform.robotwire import RobotWireError, decode_end
from runtime.platform.wire import TickBatch

STARTS = ("world", "now")
POLL = 0.5  # s between checks of the router while waiting to start


@dataclass
class RobotOptions:
    """A robot process's settings (``--config`` file, then the command line's flags)."""

    run: str
    router: str
    zenoh_config: str | None = None
    driver: str = "zenoh"
    driver_connect: str | None = None     # the robot stack's router; None: the swarm's
    driver_zenoh_config: str | None = None
    frame: str = "world"                  # odometry frame: world or start
    namespace: str = "robot{id}"          # ros2: the robot's ROS namespace ({id}: its id)
    router_grace: float = 10.0            # s without a router before the process gives up
    odom_timeout: float = 0.5             # s: older odometry stops the wheels
    start: str = "world"
    status_every: float = 1.0             # s between state lines
    stale: float = 0.5                    # s a neighbour's beacon stays in the table


def run_id_of(mission_name: str) -> str:
    """The default run id of a deployment: the mission name's letters and digits."""
    return re.sub(r"[^A-Za-z0-9]", "", mission_name) or "swarm"


def mission_config(mission: str, *, run: str | None, seed: int | None = None) -> dict:
    """The resolved run config of a deployment of ``mission`` (real-time clock, one robot per
    process); raises ``agents.missions.MissionError`` or ``world.config.ConfigError``."""
    from agents.missions import load_mission
    from world.config import resolve

    m = load_mission(mission)
    cfg = m.run_config(seed)
    cfg["clock"] = "realtime"
    cfg["hosts"] = [{"name": host_name(int(r["id"])), "robots": [int(r["id"])]}
                    for r in cfg["robots"]]
    return resolve(cfg, run=run or run_id_of(m.name))


def host_name(rid: int) -> str:
    """The host name of robot ``rid``'s process (its act key and liveliness token)."""
    return f"robot{rid}"


def make_driver(opts: RobotOptions, robot: dict, cfg: dict):  # noqa: ANN201 - a Driver
    """The driver ``opts.driver`` for the run config's robot entry ``robot``."""
    from deploy import drivers

    start = (float(robot["x"]), float(robot["y"]), float(robot["theta"]))
    if opts.driver == "sim":
        w = cfg["world"]
        return drivers.SimDriver(start, model=w["model"], radius=float(w["radius"]),
                                 vmax=float(w["vmax"]), dt=float(cfg["dt"]))
    connect = opts.driver_connect if opts.driver_connect is not None else opts.router
    if opts.driver == "zenoh":
        return drivers.ZenohDriver(int(robot["id"]), connect=connect,
                                   zenoh_config=opts.driver_zenoh_config, frame=opts.frame,
                                   origin=start)
    if opts.driver == "ros2":
        from deploy.ros2 import Ros2Driver

        w = cfg["world"]
        return Ros2Driver(connect=connect, zenoh_config=opts.driver_zenoh_config,
                          namespace=opts.namespace.format(id=int(robot["id"])), frame=opts.frame,
                          origin=start,
                          vmax=float(w["vmax"]))
    raise ValueError(f"driver: {opts.driver!r}; accepted: {', '.join(drivers.DRIVERS)}")


def run_robot(cfg: dict, rid: int, opts: RobotOptions, *,
              say: Callable[[str], None] | None = None) -> int:
    """Run robot ``rid`` of the resolved run config ``cfg`` until the run ends; the exit code
    (0: stopped or the run ended; 2: bad input; 3: the router was gone too long)."""
    out = say or (lambda line: print(line, flush=True))
    entry = next((r for r in cfg["robots"] if int(r["id"]) == rid), None)
    if entry is None:
        ids = ", ".join(str(r["id"]) for r in cfg["robots"])
        print(f"robot: --id {rid}: not in the mission; accepted: {ids}", file=sys.stderr)
        return 2
    name = host_name(rid)
    try:
        core = HostCore(name, [entry], seed=int(cfg["seed"]))
    except (ValueError, ScriptError) as exc:
        print(f"robot {rid}: error: {exc}", file=sys.stderr)
        return 2
    vm = core.vms[0]
    dt = float(cfg["dt"])
    run = cfg["run"]
    medium = RabMedium(rid, float(cfg["world"]["range"]), stale=opts.stale)
    stopping = threading.Event()
    why = ["stopped"]

    def on_signal(*_: object) -> None:
        why[0] = "signal"
        stopping.set()

    # Threads started before the mask (a BLAS pool) may take a signal: then Python runs this
    # handler in the main thread, which wakes every period; else the watch thread takes it.
    for sig in signals.SIGNALS:
        _signal.signal(sig, on_signal)
    signals.block()  # zenoh's threads inherit the mask; signals go to the watch thread
    from runtime.platform.transport import Transport

    driver = make_driver(opts, entry, cfg)
    tx = None
    lock = threading.Lock()
    code = 0
    try:
        if not _retrying(driver.open, f"the driver's router {opts.driver_connect or opts.router}",
                         stopping, out):
            return 0
        tx = _retrying(lambda: Transport.client(opts.router, opts.zenoh_config),
                       f"the router {opts.router}", stopping, out)
        if tx is None:
            return 0
        radios = tx.channel(keys.radio(run, "*"), capacity=4096)
        ends = tx.subscribe(keys.end(run))
        world = tx.watch(keys.alive_world(run))

        def snapshot() -> bytes:
            with lock:
                snap = vm.snapshot()
            snap["driver"] = {"name": driver.name, **driver.stats()}
            snap["radio"] = {"heard": medium.heard, "malformed": medium.malformed,
                             "dropped": medium.dropped, "out_of_range": medium.out_of_range}
            return wire.pack({"robot": rid, "state": snap})

        tx.serve(keys.robot_state(run, rid), snapshot)
        tx.token(keys.alive_robot(run, rid))
        tx.token(keys.alive_host(run, name))  # the bridge world starts when every robot is up
        watch = signals.SignalWatch(on_signal=on_signal, poll=0.2)
        watch.start()
        core.start()
        if opts.start == "world":
            out(f"robot {rid} ({entry['role']}): waiting for the world on {opts.router} (run {run})")
            seen = False
            while not seen and not stopping.is_set():
                ev = world.recv(timeout=POLL)
                seen = ev is not None and ev[1] == b"1"
        if not stopping.is_set():
            out(f"robot {rid} ({entry['role']}): started, driver {driver.name}, {1 / dt:g} Hz")
            loop = _Loop(core, run, dt, driver, tx, radios, ends, medium, opts, stopping, lock,
                         out)
            code = loop.run()
            why[0] = loop.why or why[0]
        watch.stop()
    finally:
        try:
            driver.stop()
        except Exception:  # noqa: BLE001 - the driver's link may be gone; still close the rest
            pass
        driver.close()
        with lock:
            core.stop()
        if tx is not None:
            tx.close()
    out(f"robot {rid}: exit ({why[0]}), wheels stopped")
    return code


def _retrying(open_: Callable[[], object], what: str, stopping: threading.Event,
              out: Callable[[str], None]) -> object:
    """``open_()``'s result, retried every second while it fails (a robot may boot before
    its router); None if a stop came first. True for an ``open_`` that returns None."""
    said = False
    while not stopping.is_set():
        try:
            got = open_()
            return True if got is None else got
        except Exception as exc:  # zenoh.ZError: nothing listening there (yet)
            if not said:
                out(f"robot: cannot reach {what} ({str(exc).split('!')[0]}); retrying every second")
                said = True
        stopping.wait(1.0)
    return None


class _Loop:
    """The control loop of :func:`run_robot` (see the module doc)."""

    def __init__(self, core, run, dt, driver, tx, radios, ends, medium, opts,  # noqa: ANN001
                 stopping, lock, out) -> None:
        self.core, self.vm, self.rid = core, core.vms[0], int(core.ids[0])
        self.dt, self.driver, self.tx, self.radios, self.ends = dt, driver, tx, radios, ends
        self.medium, self.opts, self.stopping, self.lock, self.out = medium, opts, stopping, lock, out
        self.radio_key, self.act_key = keys.radio(run, self.rid), keys.act(run, core.name)
        self.sealer = auth.Sealer(auth.key_from_env())
        self.why: str | None = None
        self.paused = self.stale = 0

    def _ended(self) -> bool:
        while (msg := self.ends.recv(timeout=0)) is not None:
            body = self.sealer.open("control", msg[1])  # an end is a control message
            if body is None:
                continue  # not the bridge's: nobody else may end the run
            try:
                _, reason = decode_end(bytes(body))
            except RobotWireError:
                continue
            self.why = f"run ended: {reason}"
            self.stopping.set()
        return self.stopping.is_set()

    def run(self) -> int:
        """Step until a stop, the run's end (0) or the router gone too long (3)."""
        dt, rid, opts, out = self.dt, self.rid, self.opts, self.out
        clock = PeriodClock(dt, _time.monotonic())
        every = max(1, int(round(opts.status_every / dt)))
        gone_since: float | None = None
        while not self.stopping.is_set():
            if clock.wait(self.stopping):
                break
            now = _time.monotonic()
            if self._ended():
                break
            while (data := self.radios.try_recv()) is not None:
                if data:
                    self.medium.hear(data, now)
            if not self.tx.connected():
                self.driver.stop()
                if gone_since is None:
                    gone_since = now
                    out(f"robot {rid}: router gone, wheels stopped, waiting up to "
                        f"{opts.router_grace:g} s")
                if now - gone_since > opts.router_grace:
                    self.why = f"router gone for {now - gone_since:.1f} s"
                    return 3
                self.paused += 1
                clock.finish(_time.monotonic())
                continue
            if gone_since is not None:
                out(f"robot {rid}: router back after {now - gone_since:.1f} s, going on")
                gone_since = None
            self.step(clock, now, clock.k % every == 0)
        return 0

    def step(self, clock: PeriodClock, now: float, report: bool) -> None:
        """One control period: sense, step the VM, command, broadcast, report."""
        k, dt, rid = clock.k, self.dt, self.rid
        reading = self.driver.odometry()
        pose = None if reading is None else reading.pose
        fresh = reading is not None and now - reading.at <= self.opts.odom_timeout
        view = self.medium.deliver(pose, now)
        p = np.full((1, 3), np.nan, np.float32) if pose is None else np.array([pose], np.float32)
        tick = TickBatch(k, round(k * dt, 9), self.core.ids, p,
                         nbr=[(view.nbr_ids, view.nbr_dist, view.nbr_azi)], inbox=[view.inbox])
        with self.lock:
            act = self.core.step(tick)
        cmd = (float(act.cmd[0, 0]), float(act.cmd[0, 1]))
        if fresh:
            self.driver.command(*cmd)
        else:  # no recent pose: neither the script nor the others know where we are
            self.driver.stop()
            self.stale += 1
            cmd = (0.0, 0.0)
        self.tx.put(self.radio_key, encode_beacon(rid, k, pose, act.pkt[0]))
        act.pkt = [None]  # the bridge relays nothing: the beacon carried the packet
        if report:
            act.status = [dict(self.vm.robot.status)]
        late = clock.close(_time.monotonic())
        if late is not None:
            act.events.append([rid, "deadline_missed", late])
        self.tx.put(self.act_key, self.sealer.seal("act", wire.encode_act(act)))
        if report:
            st = self.vm.robot.status.get("state", "-")
            ps = "-" if pose is None else f"({pose[0]:.3f}, {pose[1]:.3f}, {pose[2]:.2f})"
            self.out(f"robot {rid} t={k * dt:7.1f} s state={st} pose={ps} "
                     f"nbrs={len(view.nbr_ids)} cmd=({cmd[0]:.3f}, {cmd[1]:.3f}) "
                     f"missed={clock.missed} stale={self.stale} paused={self.paused}")
