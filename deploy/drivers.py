"""Drivers: what stands between a robot's VM and its hardware (``smartswarm robot --driver``).

A driver is small on purpose: the robot process reads the robot's pose estimate before each
step, sends the script's velocity command after it, and stops the wheels when it must::

    driver.open()
    reading = driver.odometry()      # Reading(pose=(x m, y m, theta rad), at=monotonic s) | None
    driver.command(vx, vy)           # m/s, robot frame (x ahead, y to the left): goto's vector
    driver.stop()                    # wheels to zero now (also on every way out)
    driver.close()

Poses are in the swarm's world frame (m, rad). A robot stack whose odometry starts at zero
(ROS ``odom``) says ``frame = "start"``: the driver then composes it with the robot's starting
pose from the mission. Drivers:

- ``sim``: this robot alone, simulated in-process (``world.physics``: the same Khepera IV
  model and Buzz ``goto`` wheel mapping as the simulated world, no other robots, no collisions);
  for trying a robot process without hardware.
- ``zenoh``: odometry from and commands to the plain drive keys (``runtime.platform.keys.drive_odom``,
  ``drive_cmd``; schema in ``runtime.platform.robotwire``), on a session of its own (the robot's local
  router, or the swarm's): any robot stack can plug in; ``smartswarm fake-robot`` speaks it.
- ``ros2``: a ROS 2 robot on the Zenoh RMW (``deploy.ros2``, extra ``[ros2]``).
"""
from __future__ import annotations

import math
import threading
import time as _time
from abc import ABC, abstractmethod
from typing import NamedTuple

import numpy as np

DRIVERS = ("sim", "zenoh", "ros2")
FRAMES = ("world", "start")


class Reading(NamedTuple):
    """A pose estimate (world frame: x m, y m, theta rad) and when it arrived (monotonic s)."""

    pose: tuple[float, float, float]
    at: float


def compose(origin: tuple[float, float, float], pose: tuple[float, float, float]
            ) -> tuple[float, float, float]:
    """``pose`` given in the frame whose origin is the world pose ``origin``, in the world frame."""
    c, s = math.cos(origin[2]), math.sin(origin[2])
    th = origin[2] + pose[2]
    return (origin[0] + c * pose[0] - s * pose[1], origin[1] + s * pose[0] + c * pose[1],
            math.atan2(math.sin(th), math.cos(th)))


class Driver(ABC):
    """The interface (see the module doc). Methods are called from the robot's loop thread."""

    name = "?"

    def open(self) -> None:
        """Connect to the robot (default: nothing to do)."""

    @abstractmethod
    def odometry(self) -> Reading | None:
        """The latest pose estimate, or None before the first one."""

    @abstractmethod
    def command(self, vx: float, vy: float) -> None:
        """Drive with the robot-frame velocity vector (vx, vy) m/s."""

    def stop(self) -> None:
        """Stop the wheels now."""
        self.command(0.0, 0.0)

    def close(self) -> None:
        """Release the connection (the wheels are stopped first)."""

    def stats(self) -> dict:
        """Counters for the robot's state line and its snapshot."""
        return {}


class LatestOdometry(Driver):
    """A driver whose odometry arrives on another thread: keeps the latest, in the world
    frame (``frame`` ``start``: composed with the starting pose ``origin``)."""

    def __init__(self, frame: str, origin: tuple[float, float, float]) -> None:
        if frame not in FRAMES:
            raise ValueError(f"driver.frame: {frame!r}; accepted: {', '.join(FRAMES)}")
        self.frame = frame
        self.origin = origin
        self._latest: Reading | None = None
        self._lock = threading.Lock()
        self.received = 0
        self.malformed = 0

    def _take(self, pose: tuple[float, float, float]) -> None:
        """One odometry pose, as the robot's stack gives it."""
        if self.frame == "start":
            pose = compose(self.origin, pose)
        with self._lock:
            self._latest = Reading(pose, _time.monotonic())
            self.received += 1

    def odometry(self) -> Reading | None:
        with self._lock:
            return self._latest

    def stats(self) -> dict:
        return {"odom_received": self.received, "odom_malformed": self.malformed}


class SimDriver(Driver):
    """One simulated robot (``world.physics.Physics`` with one body), advanced in wall time."""

    name = "sim"

    def __init__(self, start: tuple[float, float, float], *, model: str, radius: float,
                 vmax: float, dt: float) -> None:
        from world.physics import Physics

        self.physics = Physics(np.array([start[:2]]), np.array([start[2]]), model=model,
                               radius=radius, vmax=vmax, dt=dt)
        self.dt = float(dt)
        self.cmd = np.zeros((1, 2))
        self.t = _time.monotonic()

    def _advance(self) -> None:
        now = _time.monotonic()
        steps = int((now - self.t) / self.dt)
        for _ in range(min(steps, 100)):  # after a long stall: at most 10 s of motion
            self.physics.step(self.cmd)
        self.t += steps * self.dt

    def odometry(self) -> Reading:
        self._advance()
        p = self.physics
        return Reading((float(p.xy[0, 0]), float(p.xy[0, 1]), float(p.theta[0])), _time.monotonic())

    def command(self, vx: float, vy: float) -> None:
        self._advance()
        self.cmd[0] = (vx, vy)


class ZenohDriver(LatestOdometry):
    """The plain drive keys over a zenoh session of its own (see the module doc).

    ``connect`` is the endpoint of the robot stack's router (None: ``zenoh_config`` alone);
    ``frame`` ``world`` or ``start`` (then ``origin`` is the robot's starting world pose).
    """

    name = "zenoh"

    def __init__(self, robot: int, *, connect: str | None, zenoh_config: str | None = None,
                 frame: str = "world", origin: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
        super().__init__(frame, origin)
        self.robot = int(robot)
        self.connect = connect
        self.zenoh_config = zenoh_config
        self.tx = None
        self.seq = 0

    def open(self) -> None:
        from runtime.platform import keys
        from runtime.platform.transport import Transport

        self.tx = Transport.client(self.connect or "", self.zenoh_config)
        self.tx.subscribe_callback(keys.drive_odom(self.robot), self._on_odom)
        self._cmd_key = keys.drive_cmd(self.robot)

    def _on_odom(self, payload: bytes) -> None:
        from runtime.platform.robotwire import RobotWireError, decode_odometry

        try:
            o = decode_odometry(payload)
        except RobotWireError:
            self.malformed += 1
            return
        if o.robot != self.robot:
            self.malformed += 1
            return
        self._take((o.x, o.y, o.theta))

    def command(self, vx: float, vy: float) -> None:
        from runtime.platform.robotwire import encode_command

        if self.tx is None or self.tx.closed:
            return
        self.seq += 1
        self.tx.put(self._cmd_key, encode_command(self.robot, self.seq, vx, vy))

    def close(self) -> None:
        if self.tx is not None:
            try:
                self.stop()
            finally:
                self.tx.close()
