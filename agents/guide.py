"""The guide script: the state machine of SPEC.md section 4.

States (``robot.status["state"]``, CONTRACTS.md): ``task_allocation`` → ``shaping_setup`` →
``shaping`` → ``movement`` → (next shape: ``task_allocation`` again) → ``done``. Each state
has phases (``robot.status["phase"]``), broadcast every step on the guides' beacon
(agents.roles) so workers know them as guides and guides can yield and follow each other:

- task_allocation: ``bidding`` (auction, agents.allocation), then ``allocated``;
- shaping_setup: ``approach`` the cluster, ``edge``/``yield`` (edge following,
  agents.edgefollow) to the target angle, ``inward`` until touching it, ``reached``;
- shaping: ``pulse`` (density pulse), ``press`` (inward at the shaping speed to dˢ),
  ``shaped``;
- movement: ``loose`` (a few s), ``moving`` to each waypoint (agents.movement), ``arrived``.

Every transition between states, and each goal of the target sequence, waits at a runtime
barrier of all guides. A barrier that times out is logged and passed over (the missing guides
are forgotten) so one broken guide cannot hold the swarm until the end of the run.
Guides need their pose (localization); the workers' centroid comes from agents.centroid.
Distances in m, speeds in m/s, angles in rad, times in s.
"""
from __future__ import annotations

import math

import numpy as np

from agents import GUIDES
from agents.allocation import MERGE, Auction, target_positions
from agents.centroid import CENTROID_STIGMERGY, CentroidKnowledge
from agents.cp import CP_STIGMERGY, put_cp
from agents.edgefollow import EdgeFollower
from agents.movement import movement_command, wrap
from agents.potential import phi
from agents.roles import GuideTracker
from agents.steering import steer
from runtime import Robot, Script

TASK_STIGMERGY = 3
AFTER_REACHED = ("reached", "pulse", "press", "shaped", "loose", "moving", "arrived")
STATE_OF = {
    "bidding": "task_allocation", "allocated": "task_allocation",
    "approach": "shaping_setup", "edge": "shaping_setup", "yield": "shaping_setup",
    "inward": "shaping_setup", "reached": "shaping_setup",
    "pulse": "shaping", "press": "shaping", "shaped": "shaping",
    "loose": "movement", "moving": "movement", "arrived": "movement", "done": "done",
}


class Guide(Script):
    """Guide robot: allocates a shaping target, shapes the workers and moves them."""

    # --- set-up ------------------------------------------------------------------------------

    def init(self, robot: Robot) -> None:
        P = robot.params
        self.g = P["guide"]
        self.cpv = P["cp"]
        self.to = P["timeouts"]
        self.k = float(P.get("k", 2.0))
        self.ids = [int(i) for i in P["guide_ids"]]
        # turn-first steering only on request: measured, it slowed the Khepera demo down
        self.differential = P.get("drive") == "khepera" and self.g.get("steering") == "turn_first"
        self.stages = P["stages"]
        robot.swarm(GUIDES).join()
        self.cp = robot.stigmergy(CP_STIGMERGY)
        self.bids = robot.stigmergy(TASK_STIGMERGY, merge=MERGE)
        mode = P.get("centroid_mode", "given")
        self.know = CentroidKnowledge(
            mode, P["centroid"], robot.id, self.ids,
            robot.stigmergy(CENTROID_STIGMERGY) if mode == "estimated" else None)
        self.tracker = GuideTracker(robot)
        self.stage = 0
        self.goal = 0
        self._start_allocation(robot)

    def _set(self, robot: Robot, phase: str) -> None:
        self.phase = phase
        self.since = robot.time
        robot.status["state"] = STATE_OF[phase]
        robot.status["phase"] = phase
        robot.status["stage"] = self.stage

    def _barrier(self, robot: Robot, name: str) -> bool:
        """Ready at barrier ``name`` of this stage; True once it passed (or timed out)."""
        b = robot.barrier(f"s{self.stage}.{name}", members=self.ids,
                          timeout=float(self.to["barrier"]))
        if not b.is_ready():
            b.ready()
        if b.passed():
            return True
        if b.timed_out():
            robot.log("barrier_given_up", barrier=b.name, missing=list(b.missing()))
            for rid in b.missing():
                b.forget(rid)
            return b.passed()
        return False

    # --- sensing helpers -----------------------------------------------------------------------

    def _sense(self, robot: Robot) -> None:
        nb = robot.neighbors
        self.n_ids, _, _ = nb.arrays()
        self.n_xy = nb.xy()
        self.is_guide = self.tracker.mask(self.n_ids)
        self.n_d = np.hypot(self.n_xy[:, 0], self.n_xy[:, 1])
        p = robot.pose
        self.pos = np.array([p.x, p.y])
        self.theta = p.theta
        c, s = math.cos(p.theta), math.sin(p.theta)
        self.rot = np.array([[c, -s], [s, c]])  # robot frame -> world frame

    def _phase_of(self, rid: int) -> str | None:
        return self.tracker.phase(rid)

    def _guide_mask(self, phases: tuple[str, ...]) -> np.ndarray:
        return np.array([bool(g) and self._phase_of(int(r)) in phases
                         for r, g in zip(self.n_ids.tolist(), self.is_guide.tolist())], bool)

    def _go_world(self, robot: Robot, v: np.ndarray) -> None:
        r = self.rot.T @ v
        self._go(robot, float(r[0]), float(r[1]))

    def _go(self, robot: Robot, vx: float, vy: float) -> None:
        robot.goto(*steer(vx, vy, self.differential))

    def _workers_xy(self) -> np.ndarray:
        return self.n_xy[~self.is_guide]

    def _blocked(self, direction_world: np.ndarray) -> bool:
        """A guide ahead (within block_distance and ±block_angle of ``direction_world``)."""
        if not self.is_guide.any():
            return False
        d_r = self.rot.T @ direction_world
        head = math.atan2(d_r[1], d_r[0])
        for xy, dist in zip(self.n_xy[self.is_guide], self.n_d[self.is_guide]):
            if dist < self.g["block_distance"] and \
                    abs(wrap(math.atan2(xy[1], xy[0]) - head)) < self.g["block_angle"]:
                return True
        return False

    def _repel_guides(self, within: float) -> np.ndarray:
        """World-frame repulsion from guides closer than ``within`` (keeps guides apart)."""
        close = self.is_guide & (self.n_d < within)
        if not close.any():
            return np.zeros(2)
        u = self.n_xy[close] / np.maximum(self.n_d[close], 1e-9)[:, None]
        v = (phi(self.n_d[close] - within, self.k)[:, None] * u).sum(axis=0)
        return self.rot @ v

    # --- the state machine ---------------------------------------------------------------------

    def step(self, robot: Robot) -> None:
        self._step = robot.step_count
        self._sense(robot)
        self.know.observe(robot.step_count, (self.pos[0], self.pos[1], self.theta),
                          self._workers_xy())
        getattr(self, "_p_" + self.phase)(robot)
        self.tracker.announce(self.phase)

    # task allocation

    def _start_allocation(self, robot: Robot) -> None:
        st = self.stages[self.stage]
        self.shape_targets = st["targets"]
        self.auction: Auction | None = None
        self.target: int | None = None
        put_cp(self.cp, mode="loose", density=self.cpv["density"], fov=self.cpv["fov"],
               rfov=self.cpv["rfov"])
        self._set(robot, "bidding")

    def _p_bidding(self, robot: Robot) -> None:
        put_cp(self.cp, mode="loose", density=self.cpv["density"], fov=self.cpv["fov"],
               rfov=self.cpv["rfov"])
        if self.auction is None:
            tp = target_positions(self.know.get(), self.shape_targets)
            costs = np.hypot(*(tp - self.pos).T)
            quiet = max(1, int(round(self.to["allocation_quiet"] / robot.dt)))
            self.auction = Auction(robot.id, self.ids, costs.tolist(), self.bids,
                                   round_id=self.stage, quiet=quiet,
                                   eps=self.g["auction_eps"])
        done = self.auction.step()
        if done or robot.time - self.since > self.to["allocation"]:
            self.target = self.auction.result()
            robot.log("allocated", stage=self.stage, target=-1 if self.target is None
                      else self.target, bids=self.auction.bids)
            self._set(robot, "allocated")

    def _p_allocated(self, robot: Robot) -> None:
        if self._barrier(robot, "allocated"):
            if self.target is None:
                self._set(robot, "reached")  # stand-by guide: nothing to shape
            else:
                self.follower = EdgeFollower(
                    self.g["edge_distance"], self.g["edge_speed"], self.g["recent_size"],
                    self.g["recent_forget"], self.g["yield_distance"], self.g["yield_angle"],
                    self.g["yield_timeout"])
                self._last_err: float | None = None
                self._set(robot, "approach")

    # shaping setup

    def _target_angle(self) -> float:
        return float(self.shape_targets[self.target][0])

    def _target_dist(self) -> float:
        return float(self.shape_targets[self.target][1])

    def _p_approach(self, robot: Robot) -> None:
        eligible = ~self.is_guide | self._guide_mask(AFTER_REACHED)
        if (eligible & (self.n_d < self.g["edge_distance"])).any():
            self._set(robot, "edge")
            return self._p_edge(robot)
        to_c = self.know.get() - self.pos
        n = float(np.hypot(*to_c))
        v = to_c / n * self.g["approach_speed"] if n > 1e-9 else np.zeros(2)
        self._go_world(robot, v + self._repel_guides(self.g["yield_distance"]))

    def _p_edge(self, robot: Robot) -> None:
        rel = self.pos - self.know.get()
        err = wrap(math.atan2(rel[1], rel[0]) - self._target_angle())
        crossed = self._last_err is not None and abs(err) < 0.2 and \
            (err > 0) != (self._last_err > 0)
        self._last_err = err
        if abs(err) < self.g["angle_tolerance"] or crossed:
            put_cp(self.cp, rfov=self.cpv["rfov_approach"])
            self._set(robot, "inward")
            return self._p_inward(robot)
        eligible = ~self.is_guide | self._guide_mask(AFTER_REACHED)
        following = {int(r): self._phase_of(int(r)) == "yield"
                     for r, g in zip(self.n_ids.tolist(), self.is_guide.tolist())
                     if g and self._phase_of(int(r)) in ("edge", "yield")}
        v = self.follower.command(robot.id, robot.time, self.n_ids, self.n_xy, eligible,
                                  following, self._guide_mask(("inward",)))
        self.phase = "yield" if self.follower.yielding else "edge"
        robot.status["phase"] = self.phase
        self._go(robot, float(v[0]), float(v[1]))

    _p_yield = _p_edge

    def _p_inward(self, robot: Robot) -> None:
        to_c = self.know.get() - self.pos
        touching = int(((~self.is_guide) & (self.n_d < self.g["touch_distance"])).sum()) >= 2
        if touching or self._blocked(to_c):
            self._set(robot, "reached")
            return
        n = float(np.hypot(*to_c))
        self._go_world(robot, to_c / max(n, 1e-9) * self.g["approach_speed"])

    def _p_reached(self, robot: Robot) -> None:
        if self._barrier(robot, "reached"):
            self._set(robot, "pulse")

    # shaping

    def _p_pulse(self, robot: Robot) -> None:
        t = robot.time - self.since
        if t < self.cpv["pulse_seconds"]:
            put_cp(self.cp, fov=self.cpv["pulse_fov"], density=self.cpv["pulse_density"])
        elif t < self.cpv["settle_seconds"]:
            put_cp(self.cp, fov=self.cpv["fov"], density=self.cpv["density"])
        else:
            put_cp(self.cp, mode="shape", rfov=self.cpv["rfov"])
            self._set(robot, "press" if self.target is not None else "shaped")

    def _p_press(self, robot: Robot) -> None:
        to_c = self.know.get() - self.pos
        n = float(np.hypot(*to_c))
        if n <= self._target_dist() or self._blocked(to_c):
            self._set(robot, "shaped")
            return
        self._go_world(robot, to_c / max(n, 1e-9) * self.g["shaping_speed"])

    def _p_shaped(self, robot: Robot) -> None:
        if self._barrier(robot, "shaped"):
            self.goal = 0
            self._set(robot, "loose")

    # movement

    def _p_loose(self, robot: Robot) -> None:
        if robot.time - self.since < self.g["loose_seconds"]:
            put_cp(self.cp, mode="loose")
            return
        put_cp(self.cp, mode="rigid")
        ref = self.know.get()
        goals = np.asarray(self.stages[self.stage]["goals"], dtype=float)
        self.waypoints = self.pos + (goals - ref)
        self.final_centroid = goals[-1]
        w = self._workers_xy()
        to_c = self.rot @ w.mean(axis=0) if len(w) else ref - self.pos
        self.dist0 = float(np.hypot(*to_c))
        self.angle0 = math.atan2(-to_c[1], -to_c[0])  # world angle of (centroid -> guide)
        self._set(robot, "moving")

    def _p_moving(self, robot: Robot) -> None:
        put_cp(self.cp, mode="rigid")
        to_wp = self.waypoints[self.goal] - self.pos
        if float(np.hypot(*to_wp)) < self.g["target_tolerance"]:
            self._set(robot, "arrived")
            return
        w = self._workers_xy()
        to_c = self.rot @ w.mean(axis=0) if len(w) else np.zeros(2)
        u = movement_command(to_wp, to_c, self.dist0, 0.0, self.angle0,
                             speed=self.g["move_speed"], k=self.k, alpha_g=self.g["alpha_g"],
                             beta_g=self.g["beta_g"], gamma_g=self.g["gamma_g"])
        self._go_world(robot, u)

    def _p_arrived(self, robot: Robot) -> None:
        if not self._barrier(robot, f"goal{self.goal}"):
            return
        self.goal += 1
        if self.goal < len(self.waypoints):
            self._set(robot, "moving")
        elif self.stage + 1 < len(self.stages):
            self.stage += 1
            self.know.reset(self.final_centroid)
            self._start_allocation(robot)
        else:
            self._set(robot, "done")
            robot.finish("done")

    def _p_done(self, robot: Robot) -> None:
        pass
