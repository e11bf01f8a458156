"""Test script: hangs for 3 s in its 5th step (a robot that stops answering), else stands still."""
import time

from runtime import Robot, Script


class Sleeper(Script):
    def step(self, robot: Robot) -> None:
        if robot.step_count == 5 and robot.role == "sleeper":
            time.sleep(3.0)
