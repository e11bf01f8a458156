"""Test script for real-time runs: a robot of role "sleeper" hangs for 1 s once (from its
5th period on), so its host misses about ten 0.1 s deadlines; the others stand still."""
import time

from runtime import Robot, Script


class RtSleeper(Script):
    def init(self, robot: Robot) -> None:
        self.slept = False

    def step(self, robot: Robot) -> None:
        robot.neighbors.broadcast("hi", robot.id)
        if robot.role == "sleeper" and robot.step_count >= 5 and not self.slept:
            self.slept = True
            time.sleep(1.0)
