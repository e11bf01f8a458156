"""The worker script: a smart particle (SPEC.md sections 2-3).

A worker senses only its neighbours (range and bearing, swarm gossip) and the control
parameters (CP) the guides put in the virtual stigmergy. It stands still until it holds every
CP. Each step it computes u = α·w + β·g (or w with no guide within rfov), overridden by the
safety repulsion when anything is closer than ``safety`` m. Guides are the neighbours
heard on the guides' beacon (agents.roles):

- ``loose``: bonds with every worker neighbour closer than fov + margin, rest = density;
- ``shape``: on entering, stores {j: d_ij} of the worker neighbours within fov + margin and
  afterwards bonds only with stored neighbours still within it, rest = density; with
  ``shape_table = "grow"`` (the paper's text) new neighbours within reach join the table,
  with ``"fixed"`` (the reference code) they do not;
- ``rigid``: the table is frozen on entering; bonds with every stored neighbour heard,
  rest = its stored distance, no fov check, output × ``rigid_gain``.

Params (``robot.params["worker"]``, from the mission): k, alpha, beta, safety, rigid_gain,
fov_margin, shape_table, steering (``"turn_first"``, the default, or ``"plain"``: how a
differential-drive worker, ``robot.params["drive"] == "khepera"``, follows its command; see
agents.steering).
"""
from __future__ import annotations

import numpy as np

from agents import WORKERS
from agents.cp import CP_STIGMERGY, CPReader
from agents.potential import command, units
from agents.roles import GuideTracker
from agents.steering import steer
from runtime import Robot, Script

DEFAULTS = {"k": 2.0, "alpha": 0.1, "beta": 0.9, "safety": 0.30, "rigid_gain": 5.0,
            "fov_margin": 0.20, "shape_table": "grow", "steering": "turn_first"}


class Worker(Script):
    """Worker robot: shaped-harmonic bonds with its worker neighbours, flees nearby guides."""

    def init(self, robot: Robot) -> None:
        self.p = {**DEFAULTS, **robot.params.get("worker", {})}
        # turn on the spot before driving (agents.steering): without it a Khepera worker arcs
        # for seconds along its old heading, the rigid formation flows and leaks between guides
        self.differential = robot.params.get("drive") == "khepera" and \
            self.p["steering"] == "turn_first"
        self.cp_stig = robot.stigmergy(CP_STIGMERGY)
        self.cp = CPReader(self.cp_stig)
        self.guides = GuideTracker(robot)
        robot.swarm(WORKERS).join()
        self.mode: str | None = None
        # stored neighbours (shape, rigid) and their distances when stored (m)
        self._set_table(np.zeros(0, dtype=np.int64), np.zeros(0))

    def _store(self, ids: np.ndarray, dist: np.ndarray, reach: float) -> None:
        keep = dist < reach
        self._set_table(ids[keep].astype(np.int64), dist[keep].astype(float))

    def _set_table(self, ids: np.ndarray, dist: np.ndarray) -> None:
        self.table_ids = ids
        self.table_dist = dist
        # ids sorted, for membership and rest-distance lookups by searchsorted (table ids are
        # distinct: only neighbours not in it join it)
        self._order = np.argsort(ids, kind="stable")
        self._sorted = ids[self._order]

    def _lookup(self, wid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(known, pos)``: which of ``wid`` are in the table, and their table rows."""
        srt = self._sorted
        if not len(srt):
            return np.zeros(len(wid), dtype=bool), np.zeros(len(wid), dtype=np.intp)
        at = np.minimum(np.searchsorted(srt, wid), len(srt) - 1)
        return srt[at] == wid, self._order[at]

    def step(self, robot: Robot) -> None:
        cp = self.cp.read()
        if cp is None:
            return  # no CP yet: stand still
        p = self.p
        nb = robot.neighbors
        ids, dist, _ = nb.arrays()
        xy = nb.xy()
        u, d = units(xy)   # once per step: the law takes its subsets' rows from these
        is_g = self.guides.mask(ids)
        widx = (~is_g).nonzero()[0]
        wid, wd = ids[widx], dist[widx].astype(float)
        reach = float(cp["fov"]) + p["fov_margin"]
        density = float(cp["density"])
        mode = cp["mode"]
        if mode != self.mode:
            if mode in ("shape", "rigid"):
                self._store(wid, wd, reach)
            self.mode = mode
        gain = 1.0
        rest: np.ndarray | float = density
        if mode == "loose":
            sel = wd < reach
        else:
            known, pos = self._lookup(wid)
            if mode == "shape":
                if p["shape_table"] == "grow":
                    new = ~known & (wd < reach)
                    if new.any():
                        self._set_table(np.concatenate([self.table_ids, wid[new]]),
                                        np.concatenate([self.table_dist, wd[new]]))
                        known = known | new
                sel = known & (wd < reach)
            else:  # rigid: every stored neighbour heard, at its stored distance
                sel = known
                rest = self.table_dist[pos[sel]]
                gain = p["rigid_gain"]
        v = command(u, d, slice(None), widx[sel], rest, is_g.nonzero()[0], k=p["k"],
                    alpha=p["alpha"], beta=p["beta"], rfov=float(cp["rfov"]), density=density,
                    safety=p["safety"], gain=gain)
        robot.goto(*steer(float(v[0]), float(v[1]), self.differential))
