"""Fake robots for hardware-in-the-loop tests (``smartswarm fake-robot``).

A :class:`FakeLab` holds one or more Khepera-IV-like robots and steps them in wall time at
``rate`` Hz. Each robot is a differential drive (wheel base 0.1054 m, wheel speed limit
``vmax``, 0.10 m/s by default, body radius 0.0704 m): the last velocity command (robot frame,
m/s, the drive keys of ``runtime.platform.robotwire``) is turned into wheel speeds by the same Buzz
``goto`` mapping the simulated world uses (``world.physics.khepera_wheels``), and the true pose
is integrated exactly (an arc per step). A command older than ``cmd_timeout`` s stops the wheels
(the watchdog a real robot has). Fake robots do not collide with each other.

Odometry is what a robot's own wheel encoders would give: the wheel speeds as measured (the
right wheel's scaled by ``1 + drift``: a wheel radius error, the classic systematic odometry
error; Gaussian noise of ``noise`` m/s on each wheel) integrated the same way, published every
step unless dropped (probability ``dropout``), after ``latency`` s. The true pose goes out on
``drive_truth`` (a motion-capture stand-in the bridge world records as ground truth).
Protocols: ``zenoh`` (the plain drive keys) and ``ros2`` (``deploy.ros2``: ``cmd_vel`` Twist in,
``odom`` Odometry out, CDR over the Zenoh RMW's keys). Units: m, s, rad.
"""
from __future__ import annotations

import heapq
import math
import threading
import time as _time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from runtime.platform import keys
from runtime.platform.robotwire import Odometry, RobotWireError, decode_command, encode_odometry
from world.physics import KHEPERA_WHEEL_BASE, khepera_wheels

PROTOCOLS = ("zenoh", "ros2")


def arc(pose: np.ndarray, v: float, omega: float, h: float) -> None:
    """Advance ``pose`` (x, y, theta) in place by forward speed ``v`` (m/s) and turn rate
    ``omega`` (rad/s) held for ``h`` s (exact for constant wheel speeds)."""
    th = pose[2]
    if abs(omega) < 1e-9:
        pose[0] += v * h * math.cos(th)
        pose[1] += v * h * math.sin(th)
    else:
        r = v / omega
        pose[0] += r * (math.sin(th + omega * h) - math.sin(th))
        pose[1] -= r * (math.cos(th + omega * h) - math.cos(th))
    t = th + omega * h
    pose[2] = math.atan2(math.sin(t), math.cos(t))


@dataclass
class FakeRobot:
    """One fake robot's state: true pose, odometry estimate (both world frame), command."""

    rid: int
    start: tuple[float, float, float]
    truth: np.ndarray = field(init=False)
    odom: np.ndarray = field(init=False)
    cmd: np.ndarray = field(default_factory=lambda: np.zeros((1, 2)))
    cmd_at: float = -math.inf
    turn: np.ndarray = field(default_factory=lambda: np.zeros(1, np.int8))
    seq: int = 0
    commands: int = 0
    v_lin: float = 0.0
    omega: float = 0.0

    def __post_init__(self) -> None:
        self.truth = np.array(self.start, dtype=np.float64)
        self.odom = np.array(self.start, dtype=np.float64)


class FakeLab:
    """Fake robots ``starts`` (id -> world pose) on one zenoh session ``tx`` (see module doc)."""

    def __init__(self, tx, starts: dict[int, tuple[float, float, float]], *,  # noqa: ANN001
                 protocol: str = "zenoh", rate: float = 20.0, vmax: float = 0.10,
                 noise: float = 0.0, drift: float = 0.0, latency: float = 0.0,
                 dropout: float = 0.0, frame: str = "world", cmd_timeout: float = 0.5,
                 seed: int = 0, namespaces: dict[int, str] | None = None,
                 ros_connect: str | None = None) -> None:
        if protocol not in PROTOCOLS:
            raise ValueError(f"protocol: {protocol!r}; accepted: {', '.join(PROTOCOLS)}")
        self.tx = tx
        self.protocol = protocol
        self.robots = {rid: FakeRobot(rid, tuple(p)) for rid, p in sorted(starts.items())}
        self.h = 1.0 / rate
        self.vmax, self.noise, self.drift = vmax, noise, drift
        self.latency, self.dropout, self.frame = latency, dropout, frame
        self.cmd_timeout = cmd_timeout
        self.rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0xFA4E]))
        self.lock = threading.Lock()
        self.delayed: list[tuple[float, int, Callable[[], None]]] = []  # (due, n, send) heap
        self._n = 0
        self.published = self.dropped = self.malformed = 0
        self.ros = None
        self.last: float | None = None
        if protocol == "ros2":
            from deploy.ros2 import Ros2Robot

            ns = namespaces or {}
            self.ros = {rid: Ros2Robot(ros_connect, ns.get(rid, f"robot{rid}"))
                        for rid in self.robots}
            for rid, ros in self.ros.items():
                ros.on_twist(lambda v, w, rid=rid: self._twist(rid, v, w))
        else:
            for rid in self.robots:
                tx.subscribe_callback(keys.drive_cmd(rid), lambda d, rid=rid: self._cmd(rid, d))

    def _cmd(self, rid: int, data: bytes) -> None:
        try:
            robot, _, vx, vy = decode_command(data)
        except RobotWireError:
            self.malformed += 1
            return
        if robot != rid:
            self.malformed += 1
            return
        r = self.robots[rid]
        with self.lock:
            r.cmd[0] = (vx, vy)
            r.cmd_at = _time.monotonic()
            r.commands += 1

    def _twist(self, rid: int, v: float, w: float) -> None:
        """A ROS Twist (forward m/s, turn rad/s): wheel speeds directly (see ``step``)."""
        r = self.robots[rid]
        with self.lock:
            r.cmd[0] = (math.nan, 0.0)  # marks a (v, omega) command, kept in v_lin/omega
            r.v_lin, r.omega = v, w
            r.cmd_at = _time.monotonic()
            r.commands += 1

    def step(self, now: float) -> None:
        """Move every robot by the time since the last step (at most 0.5 s: a stalled
        machine does not teleport them) and publish its odometry and truth."""
        h = self.h if self.last is None else min(max(now - self.last, 0.0), 0.5)
        self.last = now
        for r in self.robots.values():
            with self.lock:
                cmd = r.cmd.copy()
                live = now - r.cmd_at <= self.cmd_timeout
                v_cmd, w_cmd = r.v_lin, r.omega
            if not live:
                left = right = 0.0
            elif math.isnan(cmd[0, 0]):  # ROS: (v, omega) -> wheels, within the limit
                half = 0.5 * w_cmd * KHEPERA_WHEEL_BASE
                left, right = v_cmd - half, v_cmd + half
                peak = max(abs(left), abs(right))
                if peak > self.vmax:
                    left, right = left * self.vmax / peak, right * self.vmax / peak
            else:
                lw, rw = khepera_wheels(cmd, r.turn, self.vmax)
                left, right = float(lw[0]), float(rw[0])
            arc(r.truth, 0.5 * (left + right), (right - left) / KHEPERA_WHEEL_BASE, h)
            # What the encoders say: a systematic right-wheel error and Gaussian noise.
            ml = left + (self.rng.normal(0.0, self.noise) if self.noise > 0 and left else 0.0)
            mr = right * (1.0 + self.drift)
            mr += self.rng.normal(0.0, self.noise) if self.noise > 0 and right else 0.0
            v, w = 0.5 * (ml + mr), (mr - ml) / KHEPERA_WHEEL_BASE
            arc(r.odom, v, w, h)
            r.seq += 1
            self._publish(r, now, v, w)

    def _publish(self, r: FakeRobot, now: float, v: float, w: float) -> None:
        truth = Odometry(r.rid, r.seq, now, *r.truth.tolist(), v, w)
        self.tx.put(keys.drive_truth(r.rid), encode_odometry(truth))
        if self.dropout > 0 and self.rng.random() < self.dropout:
            self.dropped += 1
            return
        pose = r.odom.tolist()
        if self.frame == "start":  # as ROS odometry: the starting pose is the origin
            pose = _relative(r.start, pose)
        if self.ros is not None:
            ros, stamp = self.ros[r.rid], _time.time()
            send: Callable[[], None] = lambda: ros.publish_odometry(stamp, pose, v, w)  # noqa: E731
        else:
            key, payload = keys.drive_odom(r.rid), encode_odometry(Odometry(r.rid, r.seq, now, *pose, v, w))
            send = lambda: self.tx.put(key, payload)  # noqa: E731
        if self.latency > 0:
            self._n += 1
            heapq.heappush(self.delayed, (now + self.latency, self._n, send))
        else:
            send()
            self.published += 1

    def flush(self, now: float) -> None:
        """Publish the delayed odometry that is due."""
        while self.delayed and self.delayed[0][0] <= now:
            heapq.heappop(self.delayed)[2]()
            self.published += 1

    def close(self) -> None:
        """Undeclare the ROS 2 ends (the zenoh session is the caller's)."""
        if self.ros is not None:
            from deploy.ros2 import _close_session

            for ros in self.ros.values():
                ros.close()
            _close_session()

    def run(self, stopping: threading.Event) -> None:
        """Step in wall time until ``stopping`` is set."""
        t0 = _time.monotonic()
        k = 0
        while not stopping.is_set():
            k += 1
            due = t0 + k * self.h
            if self.latency > 0:
                while self.delayed and self.delayed[0][0] < due and not stopping.is_set():
                    wait = self.delayed[0][0] - _time.monotonic()
                    if wait > 0 and stopping.wait(wait):
                        return
                    self.flush(_time.monotonic())
            wait = due - _time.monotonic()
            if wait > 0 and stopping.wait(wait):
                return
            if wait < -1.0:  # far behind (a stalled machine): skip ahead, do not burst
                t0, k = _time.monotonic(), 0
            now = _time.monotonic()
            self.flush(now)
            self.step(now)


def _relative(origin: tuple[float, float, float], pose: list[float]) -> list[float]:
    """The world pose ``pose`` in the frame whose origin is the world pose ``origin``."""
    c, s = math.cos(origin[2]), math.sin(origin[2])
    dx, dy = pose[0] - origin[0], pose[1] - origin[1]
    th = pose[2] - origin[2]
    return [c * dx + s * dy, -s * dx + c * dy, math.atan2(math.sin(th), math.cos(th))]
