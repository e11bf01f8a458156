"""Steering for differential-drive robots (the Khepera model): turn first, then drive.

A differential-drive robot turns the robot-frame velocity vector into wheel speeds the way
Buzz's ``goto`` does: on the spot when the heading error is large, along an arc when it is
moderate. On an arc the turning rate is proportional to the commanded speed, so at the
controller's small speeds (a few cm/s) a robot drives for many seconds in the direction it
happens to face. When the command is at least ``min_speed`` and more than ``turn_first`` off
the robot's heading, :func:`steer` asks for a turn on the spot toward it instead (a vector
behind the robot on the same side), and gives the command back once the robot faces it.
It needs only the command itself (robot frame).

Who uses it (measured on the 50-worker clover, Khepera, seed 1, in-process):

- **Workers, by default** (``[worker] steering = "turn_first"``). With the plain drive a
  worker answering a small bond force drives for seconds along its old heading, the rigid
  formation flows like a liquid and, around 450 s into the run, leaks between two guides; the
  guides then follow the leaked centroid and the clover was 3 m south of its course at 700 s,
  a guide inside the cluster by 1100 s. Turning first, the guides' distances to the centroid
  stayed within 0.1 m of their values at the start of movement from 450 s to 1750 s and the
  course stayed within 0.6 m of the x axis over 2.7 m. ``"plain"`` gives the reference drive;
  the demo mission keeps it: over its short 2 m move the reference drive is faster and keeps
  the shape better (30 workers: 482 s and distortion 4.6 m, against 1133 s and 8.5 m).
- **Guides, on request** (``[guide] steering = "turn_first"``): measured, a turning rear
  guide ends up inside the cluster within 300 s, so by default guides keep the plain drive.

Holonomic robots get their command unchanged.
"""
from __future__ import annotations

import math

TURN_FIRST = math.radians(20.0)   # rad: heading error above which the robot turns on the spot
MIN_SPEED = 0.002                 # m/s: smaller commands are left alone (no spinning in place)
_BEHIND = math.radians(100.0)     # rad: a direction the drive treats as "turn on the spot"


def steer(vx: float, vy: float, differential: bool) -> tuple[float, float]:
    """The command (m/s, robot frame) to send for the wanted velocity ``(vx, vy)``."""
    if not differential:
        return vx, vy
    speed = math.hypot(vx, vy)
    a = math.atan2(vy, vx)
    if speed < MIN_SPEED or abs(a) <= TURN_FIRST:
        return vx, vy
    b = math.copysign(_BEHIND, a)
    return speed * math.cos(b), speed * math.sin(b)
