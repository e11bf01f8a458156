"""Test script: every robot finishes at step 3, with the reason in its params (default "done")."""
from runtime import Robot, Script


class Finisher(Script):
    def step(self, robot: Robot) -> None:
        if robot.step_count >= 3:
            robot.finish(robot.params.get("reason", "done"))
