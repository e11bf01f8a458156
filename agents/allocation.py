"""Decentralized task allocation over the virtual stigmergy (docs/algorithm.md).

Two methods, both of which the paper names for its single-assignment problem; the mission's
``[guide] allocation`` picks one (``ALLOCATIONS``):

- ``"consensus"`` (the default, the paper's method): each guide puts its position and the
  centroid it knows once; every guide that holds every guide's row builds the same costs and
  solves the same assignment problem exactly (:class:`Consensus`). One small stigmergy
  version per guide and round, whatever the swarm's size.
- ``"auction"``: Bertsekas' auction through the stigmergy (:class:`Auction`): ε-optimal, one
  version per bid, and bids grow with the guides competing for repeated shape points.

Auction: guides solve min Σ c_ij·a_ij (c_ij = distance in m from guide i to target j), each guide at
most one target and each target at most one guide, with Bertsekas' auction run through a
shared stigmergy opened with the merge rule :data:`MERGE`. Key ``"a<round>/<j>"`` holds the
best bid ``{"b": [price, −guide_id]}`` for object j; the rule keeps the larger ``b`` (higher
price, ties: the lower id), so every replica converges to the same winners whatever order
bids arrive in, and a put of a bid below the one held is refused. An unassigned guide bids on
its best object j* = argmax(−c_ij − p_j), raising the price by the gap to the second-best
value plus ε; a guide that sees itself outbid is unassigned again. The result is
ε-optimal: total cost ≤ optimum + G·ε.

With more guides than targets, G − T stand-by objects of equal cost fill the gap (the
guides left over stand by; bids on these identical objects rise by a larger step so that they
do not start a price war of ε increments); with fewer, the surplus targets stay unassigned. Among
objects of equal value (stand-by objects, copies of one shape point when several guides share
it) each guide bids on its own, chosen by its rank among the guides, rather than all on the
first: every bid is a stigmergy version the whole swarm relays (``python -m bench.auction``
counts them; bench/README.md has the figures). A guide considers the auction over once its replica shows every guide
holding a distinct object and nothing has changed for ``quiet`` steps; the caller then meets
the others at a barrier.
"""
from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np

#: the allocation methods (``[guide] allocation``)
ALLOCATIONS = ("consensus", "auction")

STANDBY_COST = 0.0   # m: the same for every guide, so it does not change the optimum
STANDBY_EPS = 0.1    # m: bid increment on stand-by objects, which are all alike (no price war)
TIE = 1e-9           # m: values closer than this are equal (identical targets, stand-by objects)


MERGE = "max:b"  # built-in rule, so robots relaying the stigmergy apply it too


class Auction:
    """One guide's side of one allocation round.

    ``costs[j]``: this guide's cost (m) for target j; ``guides``: every guide's id;
    ``stig``: the shared stigmergy replica (``get``/``put``); ``eps``: bid increment (m);
    ``quiet``: steps without a change before the auction counts as settled.
    """

    def __init__(self, me: int, guides: Sequence[int], costs: Sequence[float], stig: Any,
                 round_id: int | str, eps: float, quiet: int) -> None:
        self.me = int(me)
        self.guides = sorted(int(g) for g in guides)
        self.rank = self.guides.index(self.me) if self.me in self.guides else 0
        n_obj = max(len(self.guides), len(costs))
        self.costs = np.full(n_obj, STANDBY_COST)
        self.costs[:len(costs)] = np.asarray(costs, dtype=float)
        self.n_targets = len(costs)
        self.stig = stig
        self.prefix = f"a{round_id}/"
        self.eps = float(eps)
        self.quiet = int(quiet)
        self._last_view: tuple | None = None
        self._stable = 0
        self.bids = 0

    def key(self, j: int) -> str:
        return f"{self.prefix}{j}"

    def view(self) -> list[tuple[float, int]]:
        """``[(price, holder)]`` per object from the local replica (holder −1 = none)."""
        out = []
        for j in range(len(self.costs)):
            v = self.stig.get(self.key(j))
            b = v.get("b") if isinstance(v, dict) else None
            ok = isinstance(b, (list, tuple)) and len(b) == 2
            out.append((float(b[0]), -int(b[1])) if ok else (0.0, -1))
        return out

    def holding(self, view: list[tuple[float, int]] | None = None) -> int | None:
        """The object this guide holds in its replica, or None."""
        view = self.view() if view is None else view
        for j, (_, h) in enumerate(view):
            if h == self.me:
                return j
        return None

    def step(self) -> bool:
        """Bid if unassigned; True once the auction looks finished from here."""
        view = self.view()
        if self.holding(view) is None:
            prices = np.array([p for p, _ in view])
            values = -self.costs - prices
            order = np.argsort(-values, kind="stable")
            j = int(order[0])
            gap = values[j] - values[order[1]] if len(order) > 1 else 0.0
            if gap <= TIE:
                # Objects of equal value (stand-by objects, or one shape point given to several
                # guides): each guide takes its own among them, by its rank, instead of all
                # taking the first and outbidding one another every step.
                tied = order[values[order] >= values[j] - TIE]
                j = int(tied[self.rank % len(tied)])
            eps = self.eps if j < self.n_targets else max(self.eps, STANDBY_EPS)
            self.stig.put(self.key(j), {"b": [float(prices[j] + gap + eps), -self.me]})
            self.bids += 1
            view = self.view()
        holders = [h for _, h in view if h >= 0]
        complete = len(set(holders)) == len(holders) and set(holders) == set(self.guides)
        snap = tuple(view)
        self._stable = self._stable + 1 if snap == self._last_view else 0
        self._last_view = snap
        return complete and self._stable >= self.quiet

    def result(self) -> int | None:
        """This guide's target index (< number of targets), or None (stand-by / none)."""
        j = self.holding()
        return j if j is not None and j < self.n_targets else None


class Consensus:
    """One guide's side of one allocation round by consensus on the problem's data.

    The guide puts what its costs follow from, ``{"b": [0, −id], "p": [x, y, cx, cy]}`` (its
    position and the worker centroid it knows, m, world frame), under ``"c<round>/<id>"``
    once: four numbers whatever the number of guides, so the rows of G guides are O(G) bytes
    for every robot that relays them. When its replica holds a row from every guide of
    ``guides``, it builds every guide's costs (the distance from guide i to target j placed
    around guide i's centroid, :func:`cost_matrix`) and solves min Σ c_ij·a_ij exactly
    (``scipy.optimize.linear_sum_assignment``, rows sorted by guide id): every guide solves
    the same problem from the same rows, so all reach the same assignment without a further
    message. Costs are rounded to 1 µm first, so robots whose maths libraries round the last
    bit differently still build the same problem. Guides beyond the number of targets stand
    by; with fewer guides, the surplus targets stay unassigned. Targets that are the same
    point (a shape's repeated lobe angles) go to the guides given that point in the order of
    their ids, so the result never depends on the solver's choice among equal costs. A guide
    still missing rows when the caller's timeout ends the round solves with the rows it holds
    (:meth:`result`). Same interface as :class:`Auction`; ``bids`` counts the puts (1).
    """

    def __init__(self, me: int, guides: Sequence[int], stig: Any, round_id: int | str,
                 targets: Sequence[Sequence[float]], position: Sequence[float],
                 centroid: Sequence[float]) -> None:
        self.me = int(me)
        self.guides = sorted(int(g) for g in guides)
        self.targets = [(float(a), float(d)) for a, d in targets]
        self.row = [float(v) for v in (*position, *centroid)]
        self.stig = stig
        self.prefix = f"c{round_id}/"
        # which targets are one point: copies share a class (the first copy's index)
        pts = [(round(a, 9), round(d, 9)) for a, d in self.targets]
        self.classes = [pts.index(p) for p in pts]
        self.bids = 0
        self._result: int | None = None
        self._solved = False

    def rows(self) -> dict[int, list[float]]:
        """``{guide id: [x, y, cx, cy]}`` of the rows in the local replica (well-formed only)."""
        out = {}
        for g in self.guides:
            v = self.stig.get(f"{self.prefix}{g}")
            r = v.get("p") if isinstance(v, dict) else None
            if isinstance(r, (list, tuple)) and len(r) == 4 and all(
                    isinstance(x, (int, float)) and math.isfinite(x) for x in r):
                out[g] = [float(x) for x in r]
        return out

    def step(self) -> bool:
        """Put this guide's row (first call); True once every guide's row is here and solved."""
        if not self.bids:
            self.stig.put(f"{self.prefix}{self.me}", {"b": [0.0, -self.me], "p": self.row})
            self.bids = 1
        if self._solved:
            return True
        rows = self.rows()
        if len(rows) < len(self.guides):
            return False
        self._solve(rows)
        return True

    def _solve(self, rows: dict[int, list[float]]) -> None:
        from scipy.optimize import linear_sum_assignment  # only guides need scipy

        ids = sorted(rows)
        self._solved, self._result = True, None
        if not ids or not self.targets or self.me not in rows:
            return
        costs = cost_matrix([rows[g] for g in ids], self.targets)
        got = dict(zip(*(a.tolist() for a in linear_sum_assignment(costs))))
        mine = got.get(ids.index(self.me))
        if mine is None:
            return  # stand-by
        # the guides given a point, in id order, take its first copies in index order
        cls = self.classes[mine]
        members = [ids[i] for i in sorted(got) if self.classes[got[i]] == cls]
        copies = [j for j, c in enumerate(self.classes) if c == cls]
        self._result = copies[members.index(self.me)]

    def result(self) -> int | None:
        """This guide's target index, or None (stand-by); solves with the rows held if the
        round has not been solved yet (a guide whose row never came)."""
        if not self._solved:
            rows = self.rows()
            rows.setdefault(self.me, self.row)
            self._solve(rows)
        return self._result


def cost_matrix(rows: Sequence[Sequence[float]], targets: Sequence[Sequence[float]]) -> np.ndarray:
    """c_ij (m, rounded to 1 µm): the distance from guide i at ``rows[i][:2]`` to target j
    ``(angle, distance)`` placed around guide i's centroid ``rows[i][2:]``."""
    out = np.empty((len(rows), len(targets)))
    for i, (x, y, cx, cy) in enumerate(rows):
        tp = target_positions((cx, cy), targets)
        out[i] = np.hypot(tp[:, 0] - x, tp[:, 1] - y)
    return np.round(out, 6)


def target_positions(centroid: Sequence[float], targets: Sequence[Sequence[float]]) -> np.ndarray:
    """World positions (m) of shaping targets ``(angle, distance)`` around ``centroid``."""
    c = np.asarray(centroid, dtype=float)
    return np.array([[c[0] + d * math.cos(a), c[1] + d * math.sin(a)] for a, d in targets])
