"""Messages between a robot process, its robot's stack and the bridge world (msgpack, ``"v": 1``).

Schema (every field SI; a map, unknown fields ignored, so a stack may add its own):

- **odometry** on ``smartswarm/drive/<id>/odom`` (robot stack -> driver), and the same map as
  **ground truth** on ``smartswarm/drive/<id>/truth`` (motion capture or a fake robot -> the
  bridge world): ``{"v": 1, "id": int, "seq": int, "stamp": float s (the sender's clock),
  "x": m, "y": m, "theta": rad, "v_lin": m/s forward, "omega": rad/s}``; the pose is in the
  frame the robot's config names (``world``: the swarm's frame; ``start``: the pose the robot
  started at is the origin, as ROS odometry is), ``v_lin`` and ``omega`` optional.
- **command** on ``smartswarm/drive/<id>/cmd`` (driver -> robot stack): ``{"v": 1, "id": int,
  "seq": int, "vx": m/s, "vy": m/s}``, the script's ``goto`` vector in the robot frame (x
  ahead, y to the left); the stack turns it into wheel speeds (``world.physics.khepera_wheels``
  is the Khepera IV's mapping). ``vx = vy = 0`` stops the wheels. A stack should stop its
  wheels when no command came for a while (its own watchdog).
- **end** on ``smartswarm/<run>/end`` (bridge world -> robots): ``{"v": 1, "completed": bool,
  "reason": str}``: the run is over, robots stop their wheels and exit.

Decoders raise :class:`RobotWireError` (a ``ValueError``) with a one-line message naming the
field; receivers count and drop such messages.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import msgpack

from runtime.platform.wire import VERSION, WireError, unpack


class RobotWireError(WireError):
    """A malformed robot message (one-line message naming the field)."""


class Odometry(NamedTuple):
    """A pose estimate: x, y (m), theta (rad), the sender's stamp (s) and sequence number."""

    robot: int
    seq: int
    stamp: float
    x: float
    y: float
    theta: float
    v_lin: float = 0.0
    omega: float = 0.0


def _map(data: bytes, what: str) -> dict:
    try:
        return unpack(data, what)  # the one msgpack + version check of every message
    except RobotWireError:
        raise
    except WireError as exc:
        raise RobotWireError(str(exc)) from None


def _num(msg: dict, key: str, what: str, default: float | None = None) -> float:
    v = msg.get(key, default)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise RobotWireError(f"{what}.{key}: expected a finite number")
    return float(v)


def _id(msg: dict, key: str, what: str) -> int:
    v = msg.get(key)
    if type(v) is not int or v < 0:
        raise RobotWireError(f"{what}.{key}: expected an integer >= 0")
    return v


def encode_odometry(o: Odometry) -> bytes:
    return msgpack.packb({"v": VERSION, "id": int(o.robot), "seq": int(o.seq),
                          "stamp": float(o.stamp), "x": float(o.x), "y": float(o.y),
                          "theta": float(o.theta), "v_lin": float(o.v_lin),
                          "omega": float(o.omega)}, use_bin_type=True)


def decode_odometry(data: bytes, what: str = "odometry") -> Odometry:
    msg = _map(data, what)
    return Odometry(_id(msg, "id", what), _id(msg, "seq", what), _num(msg, "stamp", what),
                    _num(msg, "x", what), _num(msg, "y", what), _num(msg, "theta", what),
                    _num(msg, "v_lin", what, 0.0), _num(msg, "omega", what, 0.0))


def encode_command(robot: int, seq: int, vx: float, vy: float) -> bytes:
    return msgpack.packb({"v": VERSION, "id": int(robot), "seq": int(seq), "vx": float(vx),
                          "vy": float(vy)}, use_bin_type=True)


def decode_command(data: bytes) -> tuple[int, int, float, float]:
    """``(robot, seq, vx, vy)`` of a command."""
    msg = _map(data, "command")
    return (_id(msg, "id", "command"), _id(msg, "seq", "command"), _num(msg, "vx", "command"),
            _num(msg, "vy", "command"))


def encode_end(completed: bool, reason: str) -> bytes:
    return msgpack.packb({"v": VERSION, "completed": bool(completed), "reason": str(reason)},
                         use_bin_type=True)


def decode_end(data: bytes) -> tuple[bool, str]:
    msg = _map(data, "end")
    c, r = msg.get("completed"), msg.get("reason")
    if not isinstance(c, bool):
        raise RobotWireError("end.completed: expected true or false")
    if not isinstance(r, str):
        raise RobotWireError("end.reason: expected a string")
    return c, r
