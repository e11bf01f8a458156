"""``LocalSwarm``: step VMs in-process with ideal kinematics (no collisions, no network).

For unit tests, the CP propagation experiment and developing agents without the platform::

    swarm = LocalSwarm(vms, xy, theta, Medium(range_m=4.0))
    swarm.run(100, until=lambda s: all(v.robot.finished for v in s.vms))

Kinematics: ``"holonomic"`` (the robot-frame command is rotated into the world frame,
clamped to ``vmax`` m/s and integrated for ``dt``; headings do not change) or ``"static"``
(robots never move). The medium routes the packets of step t into the inboxes of step t+1.
"""
from __future__ import annotations

from typing import Callable, Sequence

import numpy as np

from runtime.medium import Medium
from runtime.vm import VM, TickIn

KINEMATICS = ("holonomic", "static")


class LocalSwarm:
    """A set of VMs stepped in lockstep through one ``Medium``."""

    def __init__(self, vms: Sequence[VM], xy: np.ndarray, theta: np.ndarray, medium: Medium,
                 kinematics: str = "holonomic", vmax: float = 0.1, start: bool = True) -> None:
        if kinematics not in KINEMATICS:
            raise ValueError(f"LocalSwarm kinematics: expected one of {KINEMATICS}, "
                             f"got {kinematics!r}")
        if not vmax > 0:
            raise ValueError(f"LocalSwarm vmax: expected m/s > 0, got {vmax!r}")
        self.vms = list(vms)
        n = len(self.vms)
        self.xy = np.array(xy, dtype=np.float64).reshape(n, 2)
        self.theta = np.array(theta, dtype=np.float64).reshape(n)
        self.ids = np.array([v.id for v in self.vms], dtype=np.int32)
        if len(set(self.ids.tolist())) != n:
            raise ValueError("LocalSwarm vms: robot ids must be unique")
        self.medium = medium
        self.kinematics = kinematics
        self.vmax = float(vmax)
        self.dt = self.vms[0].config.dt if n else 0.1
        self.step_count = 0
        self.alive = np.ones(n, dtype=bool)
        self.packets: list[bytes | None] = [None] * n
        self.cmd = np.zeros((n, 2))
        self.events: list[tuple[int, int, str, dict]] = []   # (step, robot, kind, fields)
        self.errors: list[tuple[int, int, str]] = []         # (step, robot, traceback)
        self.done: dict[int, str] = {}
        self.status: dict[int, dict] = {}
        self._dead_news: list[int] = []
        if start:
            for v in self.vms:
                v.start()

    def index(self, robot_id: int) -> int:
        return int(np.flatnonzero(self.ids == robot_id)[0])

    def kill(self, robot_id: int) -> None:
        """Remove a robot: it stops, and the others get it in ``TickIn.dead`` next step."""
        i = self.index(robot_id)
        if self.alive[i]:
            self.alive[i] = False
            self.packets[i] = None
            self._dead_news.append(robot_id)

    def step(self) -> None:
        """One control step for every live robot."""
        live = np.flatnonzero(self.alive)
        step = self.step_count
        time = step * self.dt
        deliveries = self.medium.route(self.ids[live], self.xy[live], self.theta[live],
                                       [self.packets[i] for i in live.tolist()], step=step)
        dead, self._dead_news = self._dead_news, []
        for i, dl in zip(live.tolist(), deliveries):
            vm = self.vms[i]
            x, y = self.xy[i]
            out = vm.tick(TickIn(step, time, (x, y, self.theta[i]), dl.nbr_ids, dl.nbr_dist,
                                 dl.nbr_azi, dl.inbox, dead))
            self.packets[i] = out.packet
            self.cmd[i] = out.cmd
            if out.status is not None:
                self.status[vm.id] = out.status
            for kind, fields in out.events:
                self.events.append((step, vm.id, kind, fields))
            if out.error is not None:
                self.errors.append((step, vm.id, out.error))
            if out.done is not None:
                self.done[vm.id] = out.done
        if self.kinematics == "holonomic":
            c, s = np.cos(self.theta), np.sin(self.theta)
            v = np.column_stack((c * self.cmd[:, 0] - s * self.cmd[:, 1],
                                 s * self.cmd[:, 0] + c * self.cmd[:, 1]))
            speed = np.hypot(v[:, 0], v[:, 1])
            scale = np.where(speed > self.vmax, self.vmax / np.maximum(speed, 1e-12), 1.0)
            v *= scale[:, None]
            v[~self.alive] = 0.0
            self.xy += v * self.dt
        self.step_count += 1

    def run(self, steps: int, until: Callable[["LocalSwarm"], bool] | None = None) -> int:
        """Step at most ``steps`` times, stopping early once ``until(self)`` is true after a
        step; returns the number of steps taken."""
        for k in range(steps):
            self.step()
            if until is not None and until(self):
                return k + 1
        return steps

    def stop(self) -> None:
        for i, v in enumerate(self.vms):
            if self.alive[i]:
                v.stop()
