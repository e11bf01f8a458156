"""Test script: every robot finishes at step 3."""
from runtime import Robot, Script


class Finisher(Script):
    def step(self, robot: Robot) -> None:
        if robot.step_count >= 3:
            robot.finish("done")
