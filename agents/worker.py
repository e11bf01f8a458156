"""The worker script: a smart particle (docs/algorithm.md, "Workers").

A worker senses only its neighbours (range and bearing, swarm gossip) and the control
parameters (CP) the guides put in the virtual stigmergy. It stands still until it holds every
CP. Each step it bonds with some of its worker neighbours, depending on the mode, and follows
:func:`agents.potential.worker_command` (computed by the host for all its workers at once,
``worker_commands``). Guides are the neighbours heard on the guides'
beacon (agents.roles).

- ``loose``: bonds with every worker neighbour closer than fov + margin, rest = density;
- ``shape``: on entering, stores {j: d_ij} of the worker neighbours within fov + margin and
  afterwards bonds only with stored neighbours still within it, rest = density; with
  ``shape_table = "grow"`` (the paper's text) new neighbours within reach join the table,
  with ``"fixed"`` (the reference code) they do not;
- ``rigid``: the table is frozen on entering; bonds with every stored neighbour heard,
  rest = its stored distance, no fov check, output × ``rigid_gain``.

Status (``robot.status``, recorded when it changes): ``mode`` (loose, shape or rigid, from
the CP) and ``guide_in_sight`` (a guide among the neighbours heard); none before the worker
holds the CP.

Params: ``robot.params["worker"]``, the mission's ``[worker]`` table (agents.missions owns the
defaults). Distances in m, speeds in m/s.
"""
from __future__ import annotations

import numpy as np

from agents import WORKERS
from agents.cp import CP_STIGMERGY, CPReader
from agents.missions import section_defaults
from agents.potential import WorkerInput, worker_commands
from agents.roles import GuideTracker
from runtime import Robot, Script


class BondTable:
    """The neighbours a worker stored on entering ``shape`` or ``rigid``: ids and distances (m)."""

    def __init__(self, ids: np.ndarray | None = None, dist: np.ndarray | None = None) -> None:
        self.ids = np.zeros(0, np.int64) if ids is None else np.asarray(ids, np.int64)
        self.dist = np.zeros(0) if dist is None else np.asarray(dist, float)
        # sorted ids for vectorised membership: the ids are distinct (only neighbours not in
        # the table join it)
        self._order = np.argsort(self.ids, kind="stable")
        self._sorted = self.ids[self._order]
        # the last query and its answer: a formation's neighbour set rarely changes between
        # two steps, and comparing the ids is cheaper than looking them up
        self._asked: np.ndarray | None = None
        self._answer: tuple[np.ndarray, np.ndarray] = (np.zeros(0, bool), np.zeros(0))

    def lookup(self, ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(known, stored)``: which of ``ids`` are in the table, and their stored distances
        (m; meaningless where not known). The arrays are shared with the next identical
        query: do not modify them."""
        last = self._asked
        if last is not None and len(last) == len(ids) and (last == ids).all():
            return self._answer
        if not len(self._sorted):
            answer = np.zeros(len(ids), bool), np.zeros(len(ids))
        else:
            at = np.minimum(np.searchsorted(self._sorted, ids), len(self._sorted) - 1)
            answer = self._sorted[at] == ids, self.dist[self._order[at]]
        self._asked, self._answer = ids.copy(), answer
        return answer

    def joined(self, ids: np.ndarray, dist: np.ndarray) -> "BondTable":
        """The table with the neighbours ``ids`` (not in it yet) added at distances ``dist``."""
        return BondTable(np.concatenate([self.ids, ids]), np.concatenate([self.dist, dist]))


class Worker(Script):
    """Worker robot: shaped-harmonic bonds with its worker neighbours, flees nearby guides."""

    def init(self, robot: Robot) -> None:
        self.p = {**section_defaults("worker"), **robot.params.get("worker", {})}
        self.cp = CPReader(robot.stigmergy(CP_STIGMERGY))
        self.guides = GuideTracker(robot)
        robot.swarm(WORKERS).join()
        self.mode: str | None = None
        self.table = BondTable()

    def step(self, robot: Robot) -> None:
        cp = self.cp.read()
        if cp is None:
            return  # no CP yet: stand still
        p = self.p
        nb = robot.neighbors
        ids, dist, _ = nb.arrays()
        xy = nb.xy()
        is_guide = self.guides.mask(ids)
        # masks over every neighbour's row (not index arrays: cheaper at a few hundred rows)
        d = dist.astype(float)
        reach = float(cp["fov"]) + p["fov_margin"]
        density = float(cp["density"])
        within = ~is_guide & (d < reach)  # the worker neighbours within reach
        mode = cp["mode"]
        if mode != self.mode:
            if mode in ("shape", "rigid"):
                self.table = BondTable(ids[within], d[within])
            self.mode = mode
        # what the viewer colours a worker by (sent only when it changes)
        robot.status["mode"] = mode
        robot.status["guide_in_sight"] = np.count_nonzero(is_guide) > 0  # 3x cheaper than any()
        rest: np.ndarray | float = density
        if mode == "loose":
            bond = within
        else:
            # a robot heard as a guide is never bonded, even if the table holds its id
            known, stored = self.table.lookup(ids)
            if mode == "shape":
                if p["shape_table"] == "grow":
                    new = ~known & within
                    if new.any():
                        self.table = self.table.joined(ids[new], d[new])
                        known = known | new
                bond = known & within
            else:  # rigid: every stored neighbour heard, at its stored distance
                bond = known & ~is_guide
                rest = stored[bond]
        # the law's arithmetic for all of a host's workers at once (one call, not one each)
        robot.goto_by(worker_commands, WorkerInput(
            xy, bond, rest, is_guide, mode, p["law"], p["k"], p["alpha"], p["beta"],
            float(cp["rfov"]), density, p["safety"], p["rigid_gain"], p["guide_speed"]))
