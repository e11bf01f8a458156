"""The guide script: the state machine of docs/algorithm.md, "Guides".

States (``robot.status["state"]``, docs/CONTRACTS.md): ``task_allocation`` →
``shaping_setup`` → ``shaping`` → ``movement`` → (next shape: ``task_allocation`` again) →
``done``. Each state has phases (:class:`Phase`, ``robot.status["phase"]``), broadcast every
step on the guides' beacon (agents.roles) so workers know them as guides and guides can
yield and follow each other. :data:`PHASES` is the one table of phases: the state each
belongs to and the phases it may go to.

- task_allocation: ``bidding`` (consensus on the costs or an auction, ``[guide] allocation``,
  agents.allocation), then ``allocated``;
- shaping_setup: ``approach`` the cluster, ``edge``/``yield`` (edge following,
  agents.edgefollow) to the target angle, ``inward`` until touching it, ``reached``;
- shaping: ``pulse`` (density pulse), ``press`` (inward at the shaping speed to dˢ),
  ``shaped``;
- movement: ``loose`` (a few s), ``moving`` to each waypoint (agents.movement), ``arrived``.

Every transition between states, and each goal of the target sequence, waits at a runtime
barrier of all guides (``Barrier.arrive``: a barrier that times out forgets the missing
guides, so one broken guide cannot hold the swarm until the end of the run; the runtime also
forgets robots the world declared lost). A lost guide shrinks the mission: its target stays
unguided and the others go on without it (the run then ends degraded). Guides need their pose (localization); the workers'
centroid comes from agents.centroid. Params: the mission's ``[guide]``, ``[cp]`` and
``[timeouts]`` tables (agents.missions owns the defaults). Distances in m, speeds in m/s,
angles in rad, times in s.
"""
from __future__ import annotations

import math
from enum import Enum

import numpy as np

from agents import GUIDES
from agents.allocation import MERGE, Auction, Consensus, cost_matrix
from agents.centroid import CENTROID_STIGMERGY, CentroidKnowledge
from agents.cp import CP_STIGMERGY, put_cp
from agents.edgefollow import EdgeFollower
from agents.missions import section_defaults
from agents.movement import movement_command, wrap
from agents.potential import phi
from agents.roles import GuideTracker
from runtime import Robot, Script

TASK_STIGMERGY = 3


class Phase(str, Enum):
    """A guide's phase; its value is what the beacon and ``status["phase"]`` carry."""

    BIDDING = "bidding"
    ALLOCATED = "allocated"
    APPROACH = "approach"
    EDGE = "edge"
    YIELD = "yield"
    INWARD = "inward"
    REACHED = "reached"
    PULSE = "pulse"
    PRESS = "press"
    SHAPED = "shaped"
    LOOSE = "loose"
    MOVING = "moving"
    ARRIVED = "arrived"
    DONE = "done"


P = Phase
#: phase -> (its state, the phases it may go to)
PHASES: dict[Phase, tuple[str, frozenset[Phase]]] = {
    P.BIDDING: ("task_allocation", frozenset({P.ALLOCATED})),
    P.ALLOCATED: ("task_allocation", frozenset({P.APPROACH, P.REACHED})),
    P.APPROACH: ("shaping_setup", frozenset({P.EDGE})),
    P.EDGE: ("shaping_setup", frozenset({P.YIELD, P.INWARD})),
    P.YIELD: ("shaping_setup", frozenset({P.EDGE, P.INWARD})),
    P.INWARD: ("shaping_setup", frozenset({P.REACHED})),
    P.REACHED: ("shaping_setup", frozenset({P.PULSE})),
    P.PULSE: ("shaping", frozenset({P.PRESS, P.SHAPED})),
    P.PRESS: ("shaping", frozenset({P.SHAPED})),
    P.SHAPED: ("shaping", frozenset({P.LOOSE})),
    P.LOOSE: ("movement", frozenset({P.MOVING})),
    P.MOVING: ("movement", frozenset({P.ARRIVED})),
    P.ARRIVED: ("movement", frozenset({P.MOVING, P.BIDDING, P.DONE})),
    P.DONE: ("done", frozenset()),
}
#: the phases in which guides share what they see of the workers (in every phase with
#: ``centroid = "estimated"``): movement starts from the shared centroid, not the mission's
#: initial one, which the cluster has drifted from while it was shaped
SHARE_CENTROID = frozenset({P.PRESS, P.SHAPED, P.LOOSE})
#: with ``[guide] movement_centroid = "shared"`` the guides keep sharing while they move
SHARE_MOVING = SHARE_CENTROID | {P.MOVING, P.ARRIVED}
#: the phases of a guide that stands at its target: others may edge-follow it
AFTER_REACHED = frozenset({P.REACHED, P.PULSE, P.PRESS, P.SHAPED, P.LOOSE, P.MOVING, P.ARRIVED})


class Guide(Script):
    """Guide robot: allocates a shaping target, shapes the workers and moves them."""

    # --- set-up ------------------------------------------------------------------------------

    def init(self, robot: Robot) -> None:
        params = robot.params
        self.g = {**section_defaults("guide"), **params["guide"]}
        self.cpv = {**section_defaults("cp"), **params["cp"]}
        self.to = {**section_defaults("timeouts"), **params["timeouts"]}
        self.k = float(params["k"])
        self.ids = [int(i) for i in params["guide_ids"]]
        self.stages = params["stages"]
        robot.swarm(GUIDES).join()
        self.cp = robot.stigmergy(CP_STIGMERGY)
        self.bids = robot.stigmergy(TASK_STIGMERGY, merge=MERGE)
        self.know = CentroidKnowledge(params["centroid_mode"], params["centroid"], robot.id,
                                      self.ids, robot.stigmergy(CENTROID_STIGMERGY))
        self.tracker = GuideTracker(robot)
        self.handlers = {
            P.BIDDING: self._bidding, P.ALLOCATED: self._allocated, P.APPROACH: self._approach,
            P.EDGE: self._edge, P.YIELD: self._edge, P.INWARD: self._inward,
            P.REACHED: self._reached, P.PULSE: self._pulse, P.PRESS: self._press,
            P.SHAPED: self._shaped, P.LOOSE: self._loose, P.MOVING: self._moving,
            P.ARRIVED: self._arrived, P.DONE: self._done,
        }
        self.stage = 0          # index of the mission stage (shape) in progress
        self.goal = 0           # index of the stage's goal the formation is moving to
        self.phase = P.BIDDING
        self.since = 0.0        # time (s) the current phase began
        self.shape_targets: list = []
        self.allocator: Auction | Consensus | None = None
        self.target: int | None = None    # index of the allocated shape target; None: stand-by
        self.follower: EdgeFollower | None = None
        self.last_err: float | None = None   # last angle error (rad) while edge following
        # movement: own waypoints (m, world), the distance kept to the centroid (m) and the
        # world angle (rad) of (centroid -> guide) held, set when movement begins
        self.waypoints = np.zeros((0, 2))
        self.final_centroid = np.zeros(2)
        self.keep = 0.0
        self.angle0 = 0.0
        self.share = SHARE_MOVING if self.g["movement_centroid"] == "shared" else SHARE_CENTROID
        self.to_centroid = np.zeros(2)  # the last vector (m, world) movement kept
        # progress to the current waypoint: the closest distance (m) so far and when (s)
        self.best = math.inf
        self.best_time = 0.0
        self.unreached: list[str] = []   # "stage S goal G" whose waypoint this guide gave up
        # sensing, refreshed every step (robot frame unless named _world)
        self.n_ids = np.zeros(0, np.int64)
        self.n_xy = np.zeros((0, 2))
        self.n_d = np.zeros(0)
        self.is_guide = np.zeros(0, bool)
        self.pos = np.zeros(2)
        self.rot = np.eye(2)
        self._start_allocation(robot)

    def _set(self, robot: Robot, phase: Phase) -> None:
        if phase is not self.phase and phase not in PHASES[self.phase][1]:
            raise RuntimeError(f"guide {robot.id}: no transition {self.phase.value} -> {phase.value}")
        if phase is not self.phase or phase is P.BIDDING:
            self.since = robot.time
        self.phase = phase
        robot.status["state"] = PHASES[phase][0]
        robot.status["phase"] = phase.value
        robot.status["stage"] = self.stage
        robot.status["goal"] = self.goal

    def _barrier(self, robot: Robot, name: str) -> bool:
        """Arrived at barrier ``name`` of this stage; True once it passed."""
        return robot.barrier(f"s{self.stage}.{name}", members=self.ids,
                             timeout=float(self.to["barrier"])).arrive()

    # --- sensing helpers -----------------------------------------------------------------------

    def _sense(self, robot: Robot) -> None:
        nb = robot.neighbors
        self.n_ids, _, _ = nb.arrays()
        self.n_xy = nb.xy()
        self.is_guide = self.tracker.mask(self.n_ids)
        self.n_d = np.hypot(self.n_xy[:, 0], self.n_xy[:, 1])
        p = robot.pose
        self.pos = np.array([p.x, p.y])
        c, s = math.cos(p.theta), math.sin(p.theta)
        self.rot = np.array([[c, -s], [s, c]])  # robot frame -> world frame

    def _guides_in(self, phases: frozenset[Phase]) -> np.ndarray:
        """Mask of the neighbours that are guides in one of ``phases``."""
        values = {p.value for p in phases}
        return np.array([bool(g) and self.tracker.phase(int(r)) in values
                         for r, g in zip(self.n_ids.tolist(), self.is_guide.tolist())], bool)

    def _go_world(self, robot: Robot, v: np.ndarray) -> None:
        r = self.rot.T @ v
        robot.goto(float(r[0]), float(r[1]))

    def _workers_xy(self) -> np.ndarray:
        return self.n_xy[~self.is_guide]

    def _to_heard_centroid(self, fallback: np.ndarray) -> np.ndarray:
        """World vector (m) from this guide to the centroid of the workers it hears."""
        w = self._workers_xy()
        return self.rot @ w.mean(axis=0) if len(w) else fallback

    def _to_formation_centroid(self, fallback: np.ndarray) -> np.ndarray:
        """World vector (m) to the centroid movement keeps to (``[guide] movement_centroid``):
        of the workers this guide hears, or the guides' pooled estimate (which reaches the
        parts of a formation longer than the radio range that no one guide hears)."""
        if self.g["movement_centroid"] == "shared":
            return self.know.pooled() - self.pos
        return self._to_heard_centroid(fallback)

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
        if robot.pose is None:
            # no localization fix yet (a physical robot before its first odometry): wait
            self.tracker.announce(self.phase.value)
            return
        self._sense(robot)
        p = robot.pose
        self.know.observe(robot.step_count, (p.x, p.y, p.theta), self._workers_xy(),
                          share=self.phase in self.share)
        self.handlers[self.phase](robot)
        self.tracker.announce(self.phase.value)

    # task allocation

    def _start_allocation(self, robot: Robot) -> None:
        self.shape_targets = self.stages[self.stage]["targets"]
        self.allocator = None
        self.target = None
        self._loose_cp()
        self._set(robot, P.BIDDING)

    def _loose_cp(self) -> None:
        put_cp(self.cp, mode="loose", density=self.cpv["density"], fov=self.cpv["fov"],
               rfov=self.cpv["rfov"])

    def _bidding(self, robot: Robot) -> None:
        self._loose_cp()
        if self.allocator is None:
            if self.g["allocation"] == "consensus":
                self.allocator = Consensus(robot.id, self.ids, self.bids, self.stage,
                                         self.shape_targets, self.pos, self.know.get())
            else:
                # the costs the consensus builds, for this guide's row
                costs = cost_matrix([[*self.pos, *self.know.get()]], self.shape_targets)[0]
                quiet = max(1, int(round(self.to["allocation_quiet"] / robot.dt)))
                self.allocator = Auction(robot.id, self.ids, costs.tolist(), self.bids,
                                       round_id=self.stage, quiet=quiet,
                                       eps=self.g["auction_eps"])
        done = self.allocator.step()
        if done or robot.time - self.since > self.to["allocation"]:
            self.target = self.allocator.result()
            robot.log("allocated", stage=self.stage, target=-1 if self.target is None
                      else self.target, bids=self.allocator.bids)
            self._set(robot, P.ALLOCATED)

    def _allocated(self, robot: Robot) -> None:
        if not self._barrier(robot, "allocated"):
            return
        if self.target is None:
            self._set(robot, P.REACHED)  # stand-by guide: nothing to shape
            return
        g = self.g
        self.follower = EdgeFollower(
            distance=g["edge_distance"], speed=g["edge_speed"], size=g["recent_size"],
            forget=g["recent_forget"], yield_distance=g["yield_distance"],
            yield_angle=g["yield_angle"], yield_timeout=g["yield_timeout"])
        self.last_err = None
        self._set(robot, P.APPROACH)

    # shaping setup

    def _target_angle(self) -> float:
        return float(self.shape_targets[self.target][0])

    def _target_dist(self) -> float:
        return float(self.shape_targets[self.target][1])

    def _approach(self, robot: Robot) -> None:
        eligible = ~self.is_guide | self._guides_in(AFTER_REACHED)
        if (eligible & (self.n_d < self.g["edge_distance"])).any():
            self._set(robot, P.EDGE)
            return self._edge(robot)
        to_c = self.know.get() - self.pos
        n = float(np.hypot(*to_c))
        v = to_c / n * self.g["approach_speed"] if n > 1e-9 else np.zeros(2)
        self._go_world(robot, v + self._repel_guides(self.g["yield_distance"]))

    def _edge(self, robot: Robot) -> None:
        rel = self.pos - self.know.get()
        err = wrap(math.atan2(rel[1], rel[0]) - self._target_angle())
        # passing over the target angle within one step counts as reaching it
        crossed = self.last_err is not None and abs(err) < self.g["crossing_window"] and \
            (err > 0) != (self.last_err > 0)
        self.last_err = err
        if abs(err) < self.g["angle_tolerance"] or crossed:
            put_cp(self.cp, rfov=self.cpv["rfov_approach"])
            self._set(robot, P.INWARD)
            return self._inward(robot)
        eligible = ~self.is_guide | self._guides_in(AFTER_REACHED)
        following = {int(r): self.tracker.phase(int(r)) == P.YIELD.value
                     for r, g in zip(self.n_ids.tolist(), self.is_guide.tolist())
                     if g and self.tracker.phase(int(r)) in (P.EDGE.value, P.YIELD.value)}
        v = self.follower.command(robot.id, robot.time, self.n_ids, self.n_xy, eligible,
                                  following, self._guides_in(frozenset({P.INWARD})))
        self._set(robot, P.YIELD if self.follower.yielding else P.EDGE)
        robot.goto(float(v[0]), float(v[1]))

    def _inward(self, robot: Robot) -> None:
        to_c = self.know.get() - self.pos
        touching = int(((~self.is_guide) & (self.n_d < self.g["touch_distance"])).sum()) \
            >= self.g["touch_count"]
        if touching or self._blocked(to_c):
            self._set(robot, P.REACHED)
            return
        n = float(np.hypot(*to_c))
        self._go_world(robot, to_c / max(n, 1e-9) * self.g["approach_speed"])

    def _reached(self, robot: Robot) -> None:
        if self._barrier(robot, "reached"):
            self._set(robot, P.PULSE)

    # shaping

    def _pulse(self, robot: Robot) -> None:
        t = robot.time - self.since
        if t < self.cpv["pulse_seconds"]:
            put_cp(self.cp, fov=self.cpv["pulse_fov"], density=self.cpv["pulse_density"])
        elif t < self.cpv["settle_seconds"]:
            put_cp(self.cp, fov=self.cpv["fov"], density=self.cpv["density"])
        else:
            put_cp(self.cp, mode="shape", rfov=self.cpv["rfov"])
            self._set(robot, P.PRESS if self.target is not None else P.SHAPED)

    def _press(self, robot: Robot) -> None:
        to_c = self.know.get() - self.pos
        n = float(np.hypot(*to_c))
        if n <= self._target_dist() or self._blocked(to_c):
            self._set(robot, P.SHAPED)
            return
        self._go_world(robot, to_c / max(n, 1e-9) * self.g["shaping_speed"])

    def _shaped(self, robot: Robot) -> None:
        if self._barrier(robot, "shaped"):
            self.goal = 0
            self._set(robot, P.LOOSE)

    # movement

    def _loose(self, robot: Robot) -> None:
        if robot.time - self.since < self.g["loose_seconds"]:
            put_cp(self.cp, mode="loose")
            return
        put_cp(self.cp, mode="rigid")
        ref = self.know.pooled()
        goals = np.asarray(self.stages[self.stage]["goals"], dtype=float)
        self.waypoints = self.pos + (goals - ref)
        self.final_centroid = goals[-1]
        to_c = self._to_formation_centroid(ref - self.pos)
        self.keep = float(np.hypot(*to_c)) + self.g["formation_margin"]
        self.angle0 = math.atan2(-to_c[1], -to_c[0])  # world angle of (centroid -> guide)
        self._start_moving(robot)

    def _start_moving(self, robot: Robot) -> None:
        self.best = math.inf
        self.best_time = robot.time
        self._set(robot, P.MOVING)

    def _moving(self, robot: Robot) -> None:
        put_cp(self.cp, mode="rigid")
        to_wp = self.waypoints[self.goal] - self.pos
        dist = float(np.hypot(*to_wp))
        tol = self.g["target_tolerance"]
        if dist < tol:
            self._set(robot, P.ARRIVED)
            return
        if dist < self.best - tol:
            self.best, self.best_time = dist, robot.time
        elif robot.time - self.best_time > self.to["waypoint_stall"]:
            # Held short of the waypoint (typically keeping its distance to a few stragglers
            # it alone still hears): give this goal up and say so, rather than hold every
            # other guide at the goal barrier and the run to its time limit.
            self.unreached.append(f"stage {self.stage} goal {self.goal}")
            robot.log("waypoint_unreached", stage=self.stage, goal=self.goal,
                      distance=round(dist, 3))
            self._set(robot, P.ARRIVED)
            return
        self.to_centroid = self._to_formation_centroid(np.zeros(2))
        u = movement_command(to_wp, self.to_centroid, self.keep,
                             self.angle0, speed=self.g["move_speed"], k=self.k,
                             alpha_g=self.g["alpha_g"], beta_g=self.g["beta_g"],
                             gamma_g=self.g["gamma_g"])
        self._go_world(robot, u)

    def _arrived(self, robot: Robot) -> None:
        if not self._barrier(robot, f"goal{self.goal}"):
            return
        if self.goal + 1 < len(self.waypoints):
            self.goal += 1
            self._start_moving(robot)
        elif self.stage + 1 < len(self.stages):
            self.stage += 1
            self.goal = 0
            self.know.reset(self.final_centroid)
            self._start_allocation(robot)
        else:
            self._set(robot, P.DONE)
            robot.finish("waypoint not reached: " + ", ".join(self.unreached) if self.unreached
                         else "done")

    def _done(self, robot: Robot) -> None:
        pass
