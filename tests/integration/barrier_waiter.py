"""Test script: robots 0..2 are ready at once for a barrier of all four; robot 3 never is.
Each robot that sees the barrier pass logs ``passed`` with the robots it knows lost, and
finishes."""
from runtime import Robot, Script


class Waiter(Script):
    def step(self, robot: Robot) -> None:
        b = robot.barrier("all", members=[0, 1, 2, 3])
        if robot.id != 3:
            b.ready()
        if b.passed() and robot.finished is None:
            robot.log("passed", lost=sorted(robot.lost))
            robot.finish("passed")
