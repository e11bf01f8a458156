"""Aggregation: every robot drifts toward its neighbours and keeps a rest distance from them.

An example of writing your own behaviour on the runtime API (``smartswarm run --script
agents.examples.aggregate:Aggregate``). It uses only what a real robot senses: the range and
bearing of the neighbours it hears. Each step the robot moves along the mean of
``k * (d - rest) * unit(bearing)`` over its neighbours (a spring toward ``rest`` m), with
``k`` in 1/s, so the command is a speed in m/s; the world clamps it to the speed limit.

Parameters (``robot.params``, all optional): ``rest`` (m, default 0.5), ``gain`` (1/s,
default 2.0).
"""
from __future__ import annotations

import numpy as np

from runtime import Robot, Script


class Aggregate(Script):
    """Spring-like aggregation toward the neighbours heard this step."""

    def init(self, robot: Robot) -> None:
        self.rest = float(robot.params.get("rest", 0.5))
        self.gain = float(robot.params.get("gain", 2.0))
        robot.status["state"] = "aggregating"

    def step(self, robot: Robot) -> None:
        # A tiny beacon so that every neighbour hears us even if the script sends nothing else.
        robot.neighbors.broadcast("hi", robot.step_count)
        ids, dist, azi = robot.neighbors.arrays()
        if len(ids) == 0:
            robot.goto(0.0, 0.0)
            return
        dist = np.asarray(dist, dtype=np.float64)
        azi = np.asarray(azi, dtype=np.float64)
        pull = self.gain * (dist - self.rest)
        vx = float(np.mean(pull * np.cos(azi)))
        vy = float(np.mean(pull * np.sin(azi)))
        robot.goto(vx, vy)
