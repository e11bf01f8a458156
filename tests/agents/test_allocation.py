"""Task allocation: the auction protocol run over the in-memory medium (LocalSwarm).

For 4-32 guides at random positions the decentralized assignment must be valid and its total
cost within 10 % of scipy's optimum on at least 95 % of 200 random cases.
"""
import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from agents.allocation import MERGE, Auction
from runtime import VM, LocalSwarm, Medium, Script


class Bidder(Script):
    """A guide doing only the allocation: the same Auction the Guide script runs."""

    def init(self, robot):
        p = robot.params
        self.auction = Auction(robot.id, p["ids"], p["costs"], robot.stigmergy(3, merge=MERGE),
                               round_id=0, quiet=p["quiet"], eps=p.get("eps", 0.01))  # fine bids: near-optimal

    def step(self, robot):
        if robot.finished is None and self.auction.step():
            robot.finish("allocated")


def run_auction(xy, costs, quiet=20, max_steps=3000, loss=0.0, seed=0, eps=0.2):
    g = len(xy)
    ids = list(range(100, 100 + g))  # guide ids do not start at 0 in missions
    vms = [VM(ids[i], Bidder(), role="guide", seed=seed, localization=True,
              params={"ids": ids, "costs": costs[i].tolist(), "quiet": quiet, "eps": eps}) for i in range(g)]
    swarm = LocalSwarm(vms, xy, np.zeros(g), Medium(range_m=4.0, loss=loss, seed=seed),
                       kinematics="static")
    swarm.run(max_steps, until=lambda s: all(v.robot.finished for v in s.vms))
    assert all(v.robot.finished for v in vms), "auction did not finish"
    return [v.script.auction.result() for v in vms], swarm


def _case(rng, g, t):
    # guides in a square as the placement of docs/algorithm.md puts them, targets around a cluster
    side = np.sqrt(np.pi * 0.085 ** 2 * g / 0.1)
    xy = rng.uniform(0, side, (g, 2))
    targets = rng.uniform(-6, 6, (t, 2))
    costs = np.hypot(*(xy[:, None, :] - targets[None]).transpose(2, 0, 1))
    return xy, costs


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
    bids = sum(v.script.auction.bids for v in swarm.vms)
    assert bids <= 2 * g, f"{bids} bids for {g} guides"
    total = sum(costs[i, a] for i, a in enumerate(assign))
    r, c = linear_sum_assignment(costs)
    assert total <= costs[r, c].sum() + g * 0.01 + 1e-9  # ε-optimal
