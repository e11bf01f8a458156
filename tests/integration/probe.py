"""Test script: a seeded random walk that logs every neighbour it perceives, each step."""
from runtime import Robot, Script


class Probe(Script):
    def step(self, robot: Robot) -> None:
        robot.neighbors.broadcast("hi", robot.id)
        ids, dist, _ = robot.neighbors.arrays()
        robot.log("nbr", ids=[int(i) for i in ids], dist=[float(d) for d in dist])
        vx, vy = robot.rng.uniform(-0.1, 0.1, 2)
        robot.goto(float(vx), float(vy))
