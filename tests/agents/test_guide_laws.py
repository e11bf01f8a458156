"""The guides' pure laws: edge following, formation movement, centroid knowledge."""
import math

import numpy as np
import pytest

from agents.centroid import CentroidKnowledge
from agents.edgefollow import EdgeFollower, tangent
from agents.missions import section_defaults
from agents.movement import movement_command

_G = section_defaults("guide")
EDGE = dict(distance=_G["edge_distance"], speed=_G["edge_speed"], size=_G["recent_size"],
            forget=_G["recent_forget"], yield_distance=_G["yield_distance"],
            yield_angle=_G["yield_angle"], yield_timeout=_G["yield_timeout"])


class Dict:
    """A stand-in stigmergy replica (get/put) for pure tests."""

    def __init__(self):
        self.d = {}

    def get(self, k):
        return self.d.get(k)

    def put(self, k, v):
        self.d[k] = v
        return True


def test_tangent_moves_clockwise_and_keeps_the_distance():
    # neighbour straight ahead at the edge distance: move purely sideways (right turn = -y)
    v = tangent(np.array([0.0, 0.8]), 0.8)
    assert v == pytest.approx([-1.0, 0.0])
    closer = tangent(np.array([0.5, 0.0]), 0.8)
    assert closer[0] < 0  # too close: back off
    farther = tangent(np.array([1.2, 0.0]), 0.8)
    assert farther[0] > 0


def test_edge_follower_never_recommits_to_a_recent_neighbour():
    f = EdgeFollower(**EDGE)
    ids = np.array([1, 2])
    xy = np.array([[0.7, 0.0], [0.0, 0.9]])
    elig = np.array([True, True])
    f.command(0, 0.0, ids, xy, elig, {}, np.zeros(2, bool))
    assert f.current == 1
    xy2 = np.array([[0.95, 0.0], [0.0, 0.75]])   # 2 is now the nearest: switch, remember 1
    f.command(0, 0.1, ids, xy2, elig, {}, np.zeros(2, bool))
    assert f.current == 2 and 1 in f.recent
    xy3 = np.array([[0.6, 0.0], [0.0, 0.75]])    # 1 nearest again, but recent: stay on 2
    f.command(0, 0.2, ids, xy3, elig, {}, np.zeros(2, bool))
    assert f.current == 2
    f.command(0, 100.0, ids, xy3, elig, {}, np.zeros(2, bool))  # forgotten after 60 s
    assert f.current == 1


def test_edge_follower_yields_to_a_guide_ahead_lower_id_first():
    ids = np.array([1, 7])
    elig = np.array([True, False])
    xy = np.array([[0.0, 0.8], [-0.5, 0.3]])  # worker on the left, guide 7 ahead (-x)
    f = EdgeFollower(**EDGE)
    v = f.command(5, 0.0, ids, xy, elig, {7: False}, np.zeros(2, bool))
    assert f.yielding and not v.any()
    # both yielding: the lower id (5) goes first
    v = f.command(5, 0.1, ids, xy, elig, {7: True}, np.zeros(2, bool))
    assert not f.yielding and v.any()
    # never forever
    g = EdgeFollower(**{**EDGE, "yield_timeout": 1.0})
    g.command(9, 0.0, ids, xy, elig, {7: False}, np.zeros(2, bool))
    g.command(9, 2.0, ids, xy, elig, {7: False}, np.zeros(2, bool))
    assert not g.yielding


LAW = dict(speed=0.01, k=2.0, alpha_g=1.0, beta_g=0.1, gamma_g=0.1)


def test_movement_heads_for_the_waypoint_when_the_formation_holds():
    # centroid 1.5 m ahead, kept at 1.5 m, on the bearing held (guide behind it: angle pi)
    u = movement_command(np.array([5.0, 0.0]), np.array([1.5, 0.0]), 1.5, -math.pi, **LAW)
    assert u == pytest.approx([0.01, 0.0])


def test_movement_waits_for_a_lagging_cluster_unclamped():
    # front guide 2 m ahead of a centroid it keeps at 1.5 m: phi(0.5) = 0.25 m/s, times 0.1,
    # pulls it back (no clamp): 0.01 - 0.025 m/s
    u = movement_command(np.array([5.0, 0.0]), np.array([-2.0, 0.0]), 1.5, 0.0, **LAW)
    assert u == pytest.approx([0.01 - 0.025, 0.0])


def test_movement_turns_back_to_the_initial_bearing():
    # held angle 0 (in front of the centroid); now 0.5 rad CCW of it: a tangential
    # 0.1 * 0.01 m/s clockwise, along (sin 0.5, -cos 0.5)
    c = -1.5 * np.array([math.cos(0.5), math.sin(0.5)])
    u = movement_command(np.zeros(2), c, 1.5, 0.0, **LAW)
    assert u == pytest.approx([0.001 * math.sin(0.5), -0.001 * math.cos(0.5)])


def test_estimated_centroid_pools_the_guides_observations():
    st = Dict()
    a = CentroidKnowledge("estimated", [9.0, 9.0], 1, [1, 2], st)
    b = CentroidKnowledge("estimated", [9.0, 9.0], 2, [1, 2], st)
    assert a.get() == pytest.approx([9.0, 9.0])  # nothing heard yet: the hint
    a.observe(0, (0.0, 0.0, 0.0), np.array([[1.0, 0.0], [1.0, 2.0]]))
    b.observe(0, (4.0, 0.0, math.pi), np.array([[1.0, 0.0]]))   # sees a worker at (3, 0)
    assert a.get() == pytest.approx([5.0 / 3.0, 2.0 / 3.0])
    given = CentroidKnowledge("given", [1.0, 2.0], 1, [1], None)
    assert given.get() == pytest.approx([1.0, 2.0])


class Counting(Dict):
    def __init__(self):
        super().__init__()
        self.puts = 0

    def put(self, k, v):
        self.puts += 1
        return super().put(k, v)


def test_a_guide_shares_its_observation_again_only_when_it_is_news():
    from agents.centroid import SHARE_COUNT, SHARE_MOVE, SHARE_PERIOD

    st = Counting()
    know = CentroidKnowledge("estimated", [0.0, 0.0], 1, [1], st)
    workers = np.array([[float(i % 10), float(i // 10)] for i in range(100)])
    know.observe(0, (0.0, 0.0, 0.0), workers)
    assert st.puts == 1
    know.observe(SHARE_PERIOD // 2, (5.0, 0.0, 0.0), workers)  # not a share step
    assert st.puts == 1
    # the heard mean moved less than SHARE_MOVE, the count is the same: no news
    know.observe(SHARE_PERIOD, (0.5 * SHARE_MOVE, 0.0, 0.0), workers)
    assert st.puts == 1 and know.get() == pytest.approx([4.5, 4.5])
    know.observe(2 * SHARE_PERIOD, (2 * SHARE_MOVE, 0.0, 0.0), workers)  # moved: news
    assert st.puts == 2 and know.get() == pytest.approx([4.5 + 2 * SHARE_MOVE, 4.5])
    # two opposite workers fewer (the mean stays) is no news while within SHARE_COUNT
    assert SHARE_COUNT * len(workers) >= 2
    know.observe(3 * SHARE_PERIOD, (2 * SHARE_MOVE, 0.0, 0.0), workers[1:99])
    assert st.puts == 2
    know.observe(4 * SHARE_PERIOD, (2 * SHARE_MOVE, 0.0, 0.0), workers[:90])
    assert st.puts == 3 and st.get("c1")[2] == 90
    know.observe(5 * SHARE_PERIOD, (0.0, 0.0, 0.0), workers[:0])  # hears none: news
    know.observe(6 * SHARE_PERIOD, (1.0, 0.0, 0.0), workers[:0])  # still none: not
    assert st.puts == 4 and st.get("c1") == [0.0, 0.0, 0]
