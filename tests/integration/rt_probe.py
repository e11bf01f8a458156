"""Test script for real-time runs: logs, each step, the neighbours it perceives and the
senders of the beacons it heard since its last step; a seeded random walk."""
from runtime import Robot, Script


class RtProbe(Script):
    def init(self, robot: Robot) -> None:
        self.heard: list[int] = []
        robot.neighbors.listen("hi", lambda topic, value, sender: self.heard.append(int(sender)))

    def step(self, robot: Robot) -> None:
        robot.neighbors.broadcast("hi", robot.id)
        ids, dist, _ = robot.neighbors.arrays()
        robot.log("nbr", ids=[int(i) for i in ids], dist=[float(d) for d in dist],
                  heard=self.heard, period=robot.step_count)
        self.heard = []
        vx, vy = robot.rng.uniform(-0.1, 0.1, 2)
        robot.goto(float(vx), float(vy))
