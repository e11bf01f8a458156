"""The CP propagation experiment (docs/algorithm.md, "Placement and experiments"): how fast a
change of a worker control parameter spreads through the virtual stigmergy.

Workers stand uniformly at random in a square at ``DENSITY`` robots/m² (side
L = sqrt(N / DENSITY) m, centred on the origin); no robot moves. Guide k of G (G = 1..4)
stands at half the side from the centre, on the midpoint of an edge: +x, −x, +y, −y in that
order, so two guides face each other. The run has two phases on ``runtime.localsim.LocalSwarm``
(the same VMs and radio medium as the world, without physics):

1. every guide puts ``CP_KEY = OLD`` and the swarm runs until every worker holds it, so that
   phase 2 measures a *change* of a value every replica already has;
2. at step s0 every guide puts ``CP_KEY = NEW``; the result is the number of steps from s0 until
   the first step at which every worker holds NEW (one step = 0.1 s). A packet sent in step t
   is heard in step t + 1, so a worker in range of a guide holds it after 1 step, and without
   loss the result equals the hop distance from the guides to the farthest worker.
"""
from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass

import numpy as np

from runtime import Script
from runtime.localsim import LocalSwarm
from runtime.medium import Medium
from runtime.vm import VM, VMConfig

DENSITY = 0.5            # robots per m² (docs/algorithm.md, "Placement and experiments")
RANGE = 4.0              # m, communication range
DT = 0.1                 # s per step
CP_SID = 1               # the CP stigmergy id (as agents.cp.CP_STIGMERGY)
CP_KEY = "density"
OLD, NEW = 0.70, 0.60    # m: the value before and after the change
GUIDE_DIRECTIONS = ((1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0))
WORKERS_GRID = (10, 50, 100, 250, 500, 1000, 2000, 5000)
GUIDES_GRID = (1, 2, 3, 4)


class Board:
    """What the experiment watches: which workers hold which value (shared, in-process)."""

    def __init__(self, workers: int) -> None:
        self.value = np.full(workers, math.nan)
        self.target = OLD           # the value guides put now
        self.put_now = True         # guides put ``target`` at their next step


class CPWorker(Script):
    """Reads the CP every step (as the paper's workers do) and shows it on the board."""

    def __init__(self, board: Board, index: int) -> None:
        self.board, self.index = board, index

    def init(self, robot) -> None:
        self.stig = robot.stigmergy(CP_SID)

    def step(self, robot) -> None:
        v = self.stig.get(CP_KEY)
        if v is not None:
            self.board.value[self.index] = v


class CPGuide(Script):
    """Puts the board's target value when told to."""

    def __init__(self, board: Board) -> None:
        self.board = board

    def init(self, robot) -> None:
        self.stig = robot.stigmergy(CP_SID)

    def step(self, robot) -> None:
        if self.board.put_now:
            self.stig.put(CP_KEY, self.board.target)


def placement(workers: int, guides: int, seed: int) -> tuple[np.ndarray, float]:
    """Positions (m) of the workers then the guides, and the square's side (m)."""
    side = math.sqrt(workers / DENSITY)
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0xC0]))
    w = rng.uniform(-side / 2, side / 2, size=(workers, 2))
    g = np.array(GUIDE_DIRECTIONS[:guides], dtype=float) * side / 2
    return np.vstack([w, g]), side


@dataclass
class CPResult:
    workers: int
    guides: int
    seed: int
    loss: float
    side_m: float
    steps: int            # steps from the put until every worker holds the new value
    seconds: float        # steps * DT
    reached: bool         # False: max_steps ran out first (steps is then max_steps)
    setup_steps: int      # phase 1: steps until every worker held the old value
    wall_seconds: float

    def row(self) -> dict:
        return asdict(self)


def run_cp(workers: int, guides: int, seed: int = 1, loss: float = 0.0,
           max_steps: int = 600) -> CPResult:
    """Run the experiment once; ``loss`` is the per-packet, per-receiver drop probability."""
    if workers < 1:
        raise ValueError(f"workers: expected an integer >= 1, got {workers}")
    if not 1 <= guides <= len(GUIDE_DIRECTIONS):
        raise ValueError(f"guides: expected 1..{len(GUIDE_DIRECTIONS)}, got {guides}")
    if not 0.0 <= loss < 1.0:
        raise ValueError(f"loss: expected a probability in [0, 1), got {loss}")
    started = time.perf_counter()
    board = Board(workers)
    xy, side = placement(workers, guides, seed)
    config = VMConfig(dt=DT)
    vms = [VM(i, CPWorker(board, i), role="worker", seed=seed, params={}, localization=False,
              config=config) for i in range(workers)]
    vms += [VM(workers + k, CPGuide(board), role="guide", seed=seed, params={}, localization=True,
               config=config) for k in range(guides)]
    medium = Medium(range_m=RANGE, loss=loss, seed=seed)
    swarm = LocalSwarm(vms, xy, np.zeros(len(vms)), medium, kinematics="static")

    def run_until_all(value: float) -> tuple[int, bool]:
        # The guides put in the first step (n = 0); a worker at k hops holds the value after
        # step n = k, so without loss the result is the hop depth of the guides' flood.
        for n in range(max_steps + 1):
            swarm.step()
            board.put_now = False  # one put is enough: the stigmergy floods it
            if np.all(board.value == value):
                return n, True
        return max_steps, False

    try:
        setup, ok = run_until_all(OLD)
        if not ok:
            raise RuntimeError(f"CP propagation: the old value did not reach every worker in "
                               f"{max_steps} steps (is the swarm connected at range {RANGE} m?)")
        board.target, board.put_now = NEW, True
        steps, reached = run_until_all(NEW)
    finally:
        swarm.stop()
    return CPResult(workers, guides, int(seed), float(loss), side, steps, round(steps * DT, 6), reached,
                    setup, time.perf_counter() - started)
