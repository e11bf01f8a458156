"""Task allocation: the consensus and auction protocols run over the in-memory medium
(LocalSwarm).

For 4-32 guides at random positions the decentralized assignment must be valid; by consensus
its total cost is scipy's optimum in every case, by auction within 10 % of it on at least 95 %
of 200 random cases.
"""
import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from agents.allocation import MERGE, Auction, Consensus
from runtime import VM, LocalSwarm, Medium, Script


class Bidder(Script):
    """A guide doing only the allocation: the same Auction or Consensus the Guide script runs."""

    def init(self, robot):
        p = robot.params
        stig = robot.stigmergy(3, merge=MERGE)
        if p.get("method") == "consensus":
            self.allocator = Consensus(robot.id, p["ids"], stig, 0, p["targets"], p["xy"], (0, 0))
        else:
            self.allocator = Auction(robot.id, p["ids"], p["costs"], stig, round_id=0,
                                   quiet=p["quiet"], eps=p.get("eps", 0.01))

    def step(self, robot):
        if robot.finished is None and self.allocator.step():
            robot.finish("allocated")


def run_auction(xy, costs, quiet=20, max_steps=3000, loss=0.0, seed=0, eps=0.2,
                method="auction", targets=None, speaking=None):
    """Run the allocation among guides at ``xy``; ``speaking`` (default all): the guides that
    take part (the others are absent from the swarm but listed among the guides)."""
    g = len(xy)
    ids = list(range(100, 100 + g))  # guide ids do not start at 0 in missions
    params = [{"ids": ids, "costs": costs[i].tolist(), "quiet": quiet, "eps": eps,
               "method": method, "targets": targets, "xy": list(xy[i])} for i in range(g)]
    keep = range(g) if speaking is None else speaking
    xy = np.asarray(xy)[list(keep)]
    vms = [VM(ids[i], Bidder(), role="guide", seed=seed, localization=True, params=params[i])
           for i in keep]
    g = len(vms)
    swarm = LocalSwarm(vms, xy, np.zeros(g), Medium(range_m=4.0, loss=loss, seed=seed),
                       kinematics="static")
    swarm.run(max_steps, until=lambda s: all(v.robot.finished for v in s.vms))
    assert all(v.robot.finished for v in vms), "auction did not finish"
    return [v.script.allocator.result() for v in vms], swarm


def _case(rng, g, t, polar=False):
    """Guides in a square as the placement of docs/algorithm.md puts them, targets around a
    cluster at the origin: ``(xy, costs)``, and with ``polar`` the targets as (angle,
    distance) about the origin (what the consensus shares)."""
    side = np.sqrt(np.pi * 0.085 ** 2 * g / 0.1)
    xy = rng.uniform(0, side, (g, 2))
    targets = rng.uniform(-6, 6, (t, 2))
    costs = np.hypot(*(xy[:, None, :] - targets[None]).transpose(2, 0, 1))
    if polar:
        return xy, costs, _polar(targets)
    return xy, costs


def _polar(points):
    return [(float(np.arctan2(y, x)), float(np.hypot(x, y))) for x, y in points]


def _check_valid(assign, g, t):
    got = [a for a in assign if a is not None]
    assert len(got) == len(set(got)), "a target went to two guides"
    assert len(got) == min(g, t), "a guide or target was left out"
    assert all(0 <= a < t for a in got)


def test_auction_is_valid_and_near_optimal_on_200_random_cases():
    rng = np.random.default_rng(2024)
    within = 0
    for case in range(200):
        g = int(rng.integers(4, 33))
        xy, costs = _case(rng, g, g)
        assign, _ = run_auction(xy, costs, quiet=5)
        _check_valid(assign, g, g)
        total = sum(costs[i, a] for i, a in enumerate(assign))
        r, c = linear_sum_assignment(costs)
        within += total <= 1.10 * costs[r, c].sum()
    assert within >= 190, f"only {within}/200 cases within 10 % of the optimum"


@pytest.mark.parametrize("g,t", [(6, 4), (4, 7), (1, 3), (5, 1)])
def test_more_or_fewer_guides_than_targets(g, t):
    rng = np.random.default_rng(g * 10 + t)
    xy, costs = _case(rng, g, t)
    assign, _ = run_auction(xy, costs)
    _check_valid(assign, g, t)
    if g > t:
        assert sum(a is None for a in assign) == g - t  # the others stand by


def test_auction_converges_despite_packet_loss():
    rng = np.random.default_rng(5)
    xy, costs = _case(rng, 12, 12)
    assign, _ = run_auction(xy, costs, quiet=40, loss=0.3, seed=3)
    _check_valid(assign, 12, 12)


def test_repeated_targets_do_not_start_a_bidding_war():
    """32 guides on a ring and the 4 clover points repeated 8 times (as a 300-robot clover's
    guides share points): guides tied on copies of one point each take their own copy, so
    the auction sends few bids (one per guide and some; all taking the first copy sent
    131 here), and the result is still one guide per copy."""
    g = 32
    ang = np.linspace(0, 2 * np.pi, g, endpoint=False)
    xy = np.c_[11.0 * np.cos(ang), 11.0 * np.sin(ang)]
    points = [(2.0 * np.cos(a), 2.0 * np.sin(a)) for a in (0, np.pi / 2, np.pi, -np.pi / 2)]
    targets = np.array(points * (g // 4))
    costs = np.hypot(*(xy[:, None, :] - targets[None]).transpose(2, 0, 1))
    assign, swarm = run_auction(xy, costs, quiet=30, eps=0.01)
    assert sorted(assign) == list(range(g))
    bids = sum(v.script.allocator.bids for v in swarm.vms)
    assert bids <= 2 * g, f"{bids} bids for {g} guides"
    total = sum(costs[i, a] for i, a in enumerate(assign))
    r, c = linear_sum_assignment(costs)
    assert total <= costs[r, c].sum() + g * 0.01 + 1e-9  # ε-optimal


# -- consensus ----------------------------------------------------------------------------


ROUNDING = 1e-6  # m: the consensus rounds its costs to 1 µm


def _optimum(costs):
    r, c = linear_sum_assignment(costs)
    return costs[r, c].sum()


def test_consensus_is_the_optimum_on_200_random_cases():
    """Every guide solves the same problem from the same rows: a valid assignment (no target
    twice: the replicas agree) of the optimal cost (to the costs' rounding), one row put per
    guide."""
    rng = np.random.default_rng(2024)
    for case in range(200):
        g = int(rng.integers(4, 33))
        xy, costs, targets = _case(rng, g, g, polar=True)
        assign, swarm = run_auction(xy, costs, method="consensus", targets=targets)
        _check_valid(assign, g, g)
        total = sum(costs[i, a] for i, a in enumerate(assign))
        assert total <= _optimum(costs) + ROUNDING * g, f"case {case}: {total} vs the optimum"
        assert sum(v.script.allocator.bids for v in swarm.vms) == g


@pytest.mark.parametrize("g,t", [(6, 4), (4, 7), (1, 3), (5, 1)])
def test_consensus_with_more_or_fewer_guides_than_targets(g, t):
    rng = np.random.default_rng(g * 10 + t)
    xy, costs, targets = _case(rng, g, t, polar=True)
    assign, _ = run_auction(xy, costs, method="consensus", targets=targets)
    _check_valid(assign, g, t)
    assert sum(costs[i, a] for i, a in enumerate(assign) if a is not None) \
        <= _optimum(costs) + ROUNDING * g
    if g > t:
        assert sum(a is None for a in assign) == g - t


def test_consensus_despite_packet_loss():
    rng = np.random.default_rng(5)
    xy, costs, targets = _case(rng, 12, 12, polar=True)
    assign, _ = run_auction(xy, costs, loss=0.3, seed=3, method="consensus", targets=targets)
    _check_valid(assign, 12, 12)
    assert sum(costs[i, a] for i, a in enumerate(assign)) <= _optimum(costs) + ROUNDING * 12


def test_consensus_gives_copies_of_a_point_in_id_order():
    """32 guides on a ring, the 4 clover points repeated 8 times: one row per guide (32
    versions where the auction sends more), the optimum, and the guides given one point hold
    its copies in the order of their ids (whatever the solver chose among equal costs)."""
    g = 32
    ang = np.linspace(0, 2 * np.pi, g, endpoint=False)
    xy = np.c_[11.0 * np.cos(ang), 11.0 * np.sin(ang)]
    points = [(2.0 * np.cos(a), 2.0 * np.sin(a)) for a in (0, np.pi / 2, np.pi, -np.pi / 2)]
    targets = points * (g // 4)
    costs = np.hypot(*(xy[:, None, :] - np.array(targets)[None]).transpose(2, 0, 1))
    assign, swarm = run_auction(xy, costs, method="consensus", targets=_polar(targets))
    assert sorted(assign) == list(range(g))
    assert sum(v.script.allocator.bids for v in swarm.vms) == g
    assert sum(costs[i, a] for i, a in enumerate(assign)) <= _optimum(costs) + ROUNDING * g
    for p in range(4):  # copies of point p: indices p, p + 4, ...; guides in id order
        holders = [i for i, a in enumerate(assign) if a % 4 == p]
        assert [assign[i] for i in holders] == sorted(assign[i] for i in holders)


def test_consensus_without_a_guide_solves_with_the_rows_held():
    """A guide listed but absent: the others never hold every row, so the round does not end
    by itself; at the caller's timeout each solves with the rows it holds and the present
    guides still get distinct targets."""
    rng = np.random.default_rng(7)
    xy, costs, targets = _case(rng, 6, 6, polar=True)
    g = len(xy)
    ids = list(range(100, 100 + g))
    present = [0, 1, 2, 4, 5]
    vms = [VM(ids[i], Bidder(), role="guide", seed=0, localization=True,
              params={"ids": ids, "targets": targets, "xy": list(xy[i]), "method": "consensus"})
           for i in present]
    swarm = LocalSwarm(vms, xy[present], np.zeros(len(present)), Medium(range_m=4.0),
                       kinematics="static")
    swarm.run(200)
    assert not any(v.robot.finished for v in vms)  # still waiting for guide 103's row
    assign = [v.script.allocator.result() for v in vms]
    assert len(set(assign)) == len(present) and None not in assign
    sub = costs[present]
    assert sum(sub[k, a] for k, a in enumerate(assign)) <= _optimum(sub) + ROUNDING * 5


def test_cost_matrix_places_targets_around_each_guides_own_centroid():
    """Row i's costs are guide i's distances to the targets around the centroid guide i
    knows (so a guide estimating another centroid is costed as it would cost itself)."""
    from agents.allocation import cost_matrix

    targets = [(0.0, 1.0), (np.pi / 2, 2.0)]
    rows = [[0.0, 0.0, 0.0, 0.0], [3.0, 4.0, 3.0, 3.0]]
    got = cost_matrix(rows, targets)
    assert got.tolist() == [[1.0, 2.0], [round(float(np.hypot(1.0, -1.0)), 6), 1.0]]
    assert cost_matrix([[0.1, 0.2, 0.0, 0.0]], [(0.0, 1.0)])[0, 0] == round(float(np.hypot(0.9, 0.2)), 6)
