"""Test script: a robot whose steps 5 to 12 take 1 s each (a host slowed down, still
answering; each reports its step in ``status["slow"]``), else standing still."""
import time

from runtime import Robot, Script


class Slowdown(Script):
    def step(self, robot: Robot) -> None:
        if 5 <= robot.step_count <= 12 and robot.role == "slow":
            time.sleep(1.0)
            robot.status["slow"] = robot.step_count
