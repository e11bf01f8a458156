"""Test script: the runtime's shared state in use, so that a checkpoint losing any of it shows
in the trajectory. Every robot aggregates toward its neighbours (contacts), writes its epoch
into a stigmergy, reads every value held there, hears its neighbours' broadcasts, and passes
a barrier of all robots once per epoch; the values it read and heard steer it. Values
written once before the first checkpoint (5 s) are first read after it, so a checkpoint
holds versions received and never read."""
from __future__ import annotations

import numpy as np

from runtime import Robot, Script


class Meet(Script):
    def init(self, robot: Robot) -> None:
        self.n = int(robot.params["n"])
        self.marks = robot.stigmergy(7)
        self.notes = robot.stigmergy(8)
        self.heard: dict[int, int] = {}
        self.epoch = 0
        self.seen = 0
        robot.neighbors.listen("hi", self.on_hi)

    def on_hi(self, topic: str, value: int, sender: int) -> None:
        self.heard[sender] = value

    def step(self, robot: Robot) -> None:
        robot.neighbors.broadcast("hi", self.epoch)
        self.marks.put(robot.id, self.epoch)
        if robot.step_count == 40 + robot.id % 8:  # written once before the checkpoint at 5 s,
            self.notes.put(robot.id, robot.id % 5 + 1)  # first read after it
        barrier = robot.barrier("all", members=range(self.n), timeout=30.0)
        if barrier.arrive():
            barrier.next()
            self.epoch += 1
        if robot.step_count % 7 == 0:  # so a checkpoint finds values received, not yet read
            self.seen = sum(int(self.marks.get(k) or 0) for k in range(self.n))
        seen = self.seen
        if robot.step_count >= 70:
            seen += sum(int(self.notes.get(k) or 0) for k in range(self.n))
        robot.status["state"] = f"epoch {self.epoch}"
        robot.status["seen"] = seen
        ids, dist, azi = robot.neighbors.arrays()
        turn = 0.3 * ((seen + sum(self.heard.values())) % 7 - 3)  # rad, from what it read
        if len(ids) == 0:
            robot.goto(0.02 * np.cos(turn), 0.02 * np.sin(turn))
            return
        pull = 2.0 * (np.asarray(dist) - 0.3)
        a = np.asarray(azi) + turn
        robot.goto(float(np.mean(pull * np.cos(a))), float(np.mean(pull * np.sin(a))))
