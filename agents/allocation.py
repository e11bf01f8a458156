"""Decentralized task allocation: an auction over the virtual stigmergy (docs/algorithm.md).

Guides solve min Σ c_ij·a_ij (c_ij = distance in m from guide i to target j), each guide at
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


def target_positions(centroid: Sequence[float], targets: Sequence[Sequence[float]]) -> np.ndarray:
    """World positions (m) of shaping targets ``(angle, distance)`` around ``centroid``."""
    c = np.asarray(centroid, dtype=float)
    return np.array([[c[0] + d * math.cos(a), c[1] + d * math.sin(a)] for a, d in targets])
