"""The script model: what an agent author subclasses.

A script is a class with three hooks, each handed the robot context (``runtime.Robot``)::

    from runtime import Script, Robot

    class Aggregate(Script):
        def init(self, robot: Robot) -> None:      # once, before the first step
            robot.neighbors.listen("hello", self.on_hello)
        def step(self, robot: Robot) -> None:      # once per control step (dt = 0.1 s)
            robot.goto(0.05, 0.0)                  # m/s, robot frame
        def destroy(self, robot: Robot) -> None:   # once, when the robot stops

Listeners run before ``step()``: a message queued during step t is processed by its
receivers before their step t+1 (one hop per step). A hook that raises is reported with the
robot id and traceback; the robot then stands still for that step and keeps going.
"""
from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

if TYPE_CHECKING:
    from runtime.robot import Robot


class Pose(NamedTuple):
    """A pose in the world frame: ``x``, ``y`` in m, ``theta`` in rad (CCW from +x)."""

    x: float
    y: float
    theta: float


class Script:
    """Base class of agent scripts; override any of ``init``, ``step``, ``destroy``."""

    def init(self, robot: "Robot") -> None:
        """Called once before the first step."""

    def step(self, robot: "Robot") -> None:
        """Called once per control step, after the listeners."""

    def destroy(self, robot: "Robot") -> None:
        """Called once when the VM stops."""
