"""Rigid-body physics of the robots: a pymunk space of discs and the two robot models.

Models (docs/algorithm.md, "Robots and world"), both taking a velocity vector in the robot
frame (m/s):

- ``holonomic``: the command is the body's velocity, clamped to ``vmax``; the heading never
  changes (a point-mass double integrator with ideal velocity control, as in the paper's
  analysis).
- ``khepera``: a differential-drive disc (Khepera IV, wheel base 0.1054 m). The command is
  turned into wheel speeds the way Buzz's ``goto`` does on the Khepera IV
  (``CBuzzControllerKheperaIV::SetWheelSpeedsFromVector``): a three-state turning mechanism
  with hysteresis, turn on the spot when the heading error exceeds 90 deg, arc while it is
  between 10 and 70..90 deg, straight below 10 deg. Unlike the reference, wheel speeds are
  then scaled down together so neither exceeds the wheel speed limit ``vmax`` (keeps the
  arc's curvature, respects the motor limit).

Bodies collide (frictionless discs, so contacts never spin a robot). Every step reads and
writes all bodies at once through ``pymunk.batch`` and numpy: no Python loop over bodies.
Body order is robot order (bodies are only ever added, in robot order, so pymunk's native
iteration order is stable; checked at construction).
"""
from __future__ import annotations

import math

import numpy as np
import pymunk
import pymunk.batch as pb

MODELS = ("holonomic", "khepera")

KHEPERA_WHEEL_BASE = 0.1054  # m, distance between the wheels of a Khepera IV
# Buzz/ARGoS Khepera IV goto thresholds (rad).
HARD_TURN_ON = math.radians(90.0)
SOFT_TURN_ON = math.radians(70.0)
NO_TURN = math.radians(10.0)
# Turning mechanism states (per robot, kept between steps for the hysteresis).
_NO_TURN, _SOFT_TURN, _HARD_TURN = 0, 1, 2

_POSE = pb.BodyFields.POSITION | pb.BodyFields.ANGLE
_VEL = pb.BodyFields.VELOCITY | pb.BodyFields.ANGULAR_VELOCITY


def khepera_wheels(
    cmd: np.ndarray, state: np.ndarray, vmax: float
) -> tuple[np.ndarray, np.ndarray]:
    """Wheel speeds (left, right) in m/s for robot-frame commands ``cmd`` (n, 2) in m/s.

    ``state`` (n,) int8 is the turning mechanism, updated in place.
    """
    angle = np.arctan2(cmd[:, 1], cmd[:, 0])
    absa = np.abs(angle)
    base = np.minimum(np.hypot(cmd[:, 0], cmd[:, 1]), vmax)
    # Same cascade as Buzz: HARD -> SOFT -> NO_TURN can happen within one call.
    s = state
    s[(s == _HARD_TURN) & (absa <= SOFT_TURN_ON)] = _SOFT_TURN
    soft = s == _SOFT_TURN
    s[soft & (absa > HARD_TURN_ON)] = _HARD_TURN
    s[soft & (absa <= NO_TURN)] = _NO_TURN
    none = s == _NO_TURN
    s[none & (absa > HARD_TURN_ON)] = _HARD_TURN
    s[none & (absa > NO_TURN) & (absa <= HARD_TURN_ON)] = _SOFT_TURN

    factor = (HARD_TURN_ON - absa) / HARD_TURN_ON
    slow = np.where(s == _SOFT_TURN, base * factor, base)
    fast = np.where(s == _SOFT_TURN, base * (2.0 - factor), base)
    hard = s == _HARD_TURN
    slow = np.where(hard, -vmax, slow)
    fast = np.where(hard, vmax, fast)
    left_turn = angle > 0.0
    left = np.where(left_turn, slow, fast)
    right = np.where(left_turn, fast, slow)
    # Respect the wheel speed limit, keeping the ratio (hence the curvature).
    peak = np.maximum(np.abs(left), np.abs(right))
    scale = np.where(peak > vmax, vmax / np.maximum(peak, 1e-12), 1.0)
    return left * scale, right * scale


class Physics:
    """A pymunk space holding one disc per robot.

    ``xy`` (n, 2) m and ``theta`` (n,) rad are the initial poses in robot order.
    ``step(cmd)`` applies robot-frame commands (n, 2) m/s for ``dt`` seconds.
    """

    def __init__(
        self,
        xy: np.ndarray,
        theta: np.ndarray,
        *,
        model: str,
        radius: float,
        vmax: float,
        dt: float,
        substeps: int = 1,
    ) -> None:
        if model not in MODELS:
            raise ValueError(f"world.model: {model!r} is not one of {', '.join(MODELS)}")
        if radius <= 0 or vmax <= 0 or dt <= 0 or substeps < 1:
            raise ValueError("world: radius, vmax and dt must be > 0 and substeps >= 1")
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        theta = np.asarray(theta, dtype=np.float64).reshape(-1)
        self.n = len(xy)
        self.model = model
        self.radius = float(radius)
        self.vmax = float(vmax)
        self.dt = float(dt)
        self.substeps = int(substeps)
        self.space = pymunk.Space()
        self.space.iterations = 10
        self._turn = np.zeros(self.n, dtype=np.int8)
        moment = math.inf if model == "holonomic" else pymunk.moment_for_circle(1.0, 0, radius)
        for (x, y), th in zip(xy, theta):
            body = pymunk.Body(1.0, moment)
            body.position = (float(x), float(y))
            body.angle = float(th)
            shape = pymunk.Circle(body, self.radius)
            shape.friction = 0.0
            shape.elasticity = 0.0
            self.space.add(body, shape)
        self._native()
        self._vel = np.zeros((self.n, self._vel_layout.float_stride), dtype=np.float64)
        self.xy = np.zeros((self.n, 2))
        self.theta = np.zeros(self.n)
        self._read()

    def _native(self) -> None:
        """The batch API's layouts and buffer (native memory: made again after a pickle)."""
        # the batch API reads bodies in the space's native order; rows are robots in order
        ids = [b.id for b in self.space.bodies]
        buf = pb.Buffer()
        pb.get_space_bodies(self.space, pb.BodyFields.BODY_ID, buf)
        if list(memoryview(buf.int_buf()).cast("P")) != ids:
            raise RuntimeError("pymunk body iteration order differs from insertion order")
        self._pose_layout = pb.get_body_layout(_POSE)
        self._vel_layout = pb.get_body_layout(_VEL)
        self._buf = pb.Buffer()

    # A pickled Physics is the space pymunk pickles (bodies in order, shapes, arbiters) plus
    # the arrays here; the batch buffer is native memory and is made again.
    def __getstate__(self) -> dict:
        return {k: v for k, v in self.__dict__.items() if k not in ("_buf", "_pose_layout", "_vel_layout")}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._native()

    def _read(self) -> None:
        self._buf.clear()
        pb.get_space_bodies(self.space, _POSE, self._buf)
        rec = np.frombuffer(self._buf.float_buf(), dtype=np.float64).reshape(
            self.n, self._pose_layout.float_stride
        )
        p = self._pose_layout[pb.BodyFields.POSITION][0]
        a = self._pose_layout[pb.BodyFields.ANGLE][0]
        self.xy = rec[:, p : p + 2].copy()
        # Wrap to (-pi, pi] for the recording; pymunk keeps the unwrapped angle.
        self.theta = np.arctan2(np.sin(rec[:, a]), np.cos(rec[:, a]))

    def body_velocities(self, cmd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World-frame linear velocities (n, 2) m/s and angular velocities (n,) rad/s."""
        cmd = np.nan_to_num(np.asarray(cmd, dtype=np.float64).reshape(self.n, 2))
        c, s = np.cos(self.theta), np.sin(self.theta)
        if self.model == "holonomic":
            speed = np.hypot(cmd[:, 0], cmd[:, 1])
            scale = np.where(speed > self.vmax, self.vmax / np.maximum(speed, 1e-12), 1.0)
            vx, vy = cmd[:, 0] * scale, cmd[:, 1] * scale
            vel = np.stack([c * vx - s * vy, s * vx + c * vy], axis=1)
            return vel, np.zeros(self.n)
        left, right = khepera_wheels(cmd, self._turn, self.vmax)
        forward = 0.5 * (left + right)
        omega = (right - left) / KHEPERA_WHEEL_BASE
        return np.stack([c * forward, s * forward], axis=1), omega

    def step(self, cmd: np.ndarray) -> None:
        """Apply robot-frame commands ``cmd`` (n, 2) m/s for one step of ``dt`` s."""
        if self.n == 0:
            return
        vel, omega = self.body_velocities(cmd)
        v = self._vel_layout[pb.BodyFields.VELOCITY][0]
        w = self._vel_layout[pb.BodyFields.ANGULAR_VELOCITY][0]
        self._vel[:, v : v + 2] = vel
        self._vel[:, w] = omega
        h = self.dt / self.substeps
        for _ in range(self.substeps):
            # Re-impose the commanded velocities each substep: the motors hold them,
            # contacts only push bodies apart.
            upd = pb.Buffer()
            upd.set_float_buf(self._vel.tobytes())
            pb.set_space_bodies(self.space, _VEL, upd)
            self.space.step(h)
        self._read()
