"""Neighbour queries and the medium's range-and-bearing data."""
from __future__ import annotations

import math

import numpy as np
import pytest

from runtime import Medium

from rt_helpers import FnScript, make_swarm


def _one_step(xy, theta0=0.0, init=None):
    seen = {}

    def step(r):
        if r.id == 0:
            seen["nb"] = r.neighbors
    sw = make_swarm(xy, lambda: FnScript(init=init, step=step), range_m=4.0)
    sw.theta[0] = theta0
    sw.run(2)
    return seen["nb"], sw


def test_entries_give_distance_azimuth_and_robot_frame_xy():
    xy = [(0, 0), (1, 0), (0, 2), (-3, 0), (10, 10)]
    nb, _ = _one_step(xy, theta0=math.pi / 2)          # robot 0 faces +y
    assert nb.count() == 3 and 4 not in nb
    e1, e2, e3 = nb.get(1), nb.get(2), nb.get(3)
    assert e1.distance == pytest.approx(1.0) and e1.azimuth == pytest.approx(-math.pi / 2)
    assert e2.azimuth == pytest.approx(0.0, abs=1e-6) and e2.x == pytest.approx(2.0)
    assert e3.y == pytest.approx(3.0, abs=1e-5) and e3.x == pytest.approx(0.0, abs=1e-5)
    ids, dist, azi = nb.arrays()
    assert ids.dtype == np.int32 and ids.tolist() == [1, 2, 3]
    assert np.allclose(nb.xy(), [[0, -1], [2, 0], [0, 3]], atol=1e-5)


def test_queries():
    xy = [(0, 0), (1, 0), (0, 2), (-3, 0)]
    nb, _ = _one_step(xy)
    assert sorted(e.id for e in nb) == [1, 2, 3]
    assert nb.map(lambda e: round(e.distance)) == {1: 1, 2: 2, 3: 3}
    assert [e.id for e in nb.filter(lambda e: e.distance > 1.5)] == [2, 3]
    assert nb.within(2.5).count() == 2
    assert nb.reduce(lambda e, acc: acc + e.distance, 0.0) == pytest.approx(6.0)
    got = []
    nb.foreach(lambda e: got.append(e.id))
    assert got == [1, 2, 3]
    assert nb.get(99) is None


def test_kin_and_nonkin_follow_swarm_gossip():
    def init(r):
        r.swarm(1).select(r.id % 2 == 0)
        r.swarm(2).select(r.id % 2 == 1)
    xy = [(0, 0), (1, 0), (2, 0), (3, 0)]
    nb, _ = _one_step(xy, init=init)
    assert sorted(e.id for e in nb.kin()) == [2]
    assert sorted(e.id for e in nb.nonkin()) == [1, 3]
    assert nb.get(1).swarms == frozenset({2})
    assert [e.id for e in nb.in_swarm(2)] == [1, 3]
    assert nb.swarm_mask([2]).tolist() == [True, False, True]
    assert nb.swarm_mask([1, 2]).all() and not nb.swarm_mask([]).any()


def test_broadcast_listen_ignore():
    heard = []

    def init(r):
        if r.id == 1:
            r.neighbors.listen("hi", lambda t, v, s: heard.append((r.step_count, v, s)))

    def step(r):
        if r.id == 0:
            r.neighbors.broadcast("hi", {"n": r.step_count})
        if r.id == 1 and r.step_count == 3:
            r.neighbors.ignore("hi")
    sw = make_swarm([(0, 0), (1, 0)], lambda: FnScript(init=init, step=step))
    sw.run(6)
    assert heard == [(1, {"n": 0}, 0), (2, {"n": 1}, 0), (3, {"n": 2}, 0)]


def test_medium_range_loss_noise_and_determinism():
    rng = np.random.default_rng(0)
    xy = rng.uniform(0, 20, (300, 2))
    ids = np.arange(300, dtype=np.int32)
    th = rng.uniform(-np.pi, np.pi, 300)
    pk = [b"p%d" % i for i in range(300)]
    d = Medium(range_m=4.0).route(ids, xy, th, pk)
    for i in (0, 17, 299):
        true = np.hypot(*(xy - xy[i]).T)
        expect = sorted(j for j in range(300) if j != i and true[j] <= 4.0)
        assert d[i].nbr_ids.tolist() == expect
        assert d[i].inbox == [pk[j] for j in expect]
        assert np.allclose(d[i].nbr_dist, true[expect], atol=1e-5)
    lossy = Medium(range_m=4.0, loss=0.3, seed=5).route(ids, xy, th, pk)
    got = sum(len(x.inbox) for x in lossy) / sum(len(x.nbr_ids) for x in lossy)
    assert 0.65 < got < 0.75
    again = Medium(range_m=4.0, loss=0.3, seed=5).route(ids, xy, th, pk)
    assert [x.inbox for x in again] == [x.inbox for x in lossy]
    noisy = Medium(range_m=4.0, range_noise=0.05, seed=1).route(ids, xy, th, pk)
    err = np.concatenate([noisy[i].nbr_dist - d[i].nbr_dist for i in range(300)])
    assert 0.03 < err.std() < 0.07 and (np.concatenate([x.nbr_dist for x in noisy]) >= 0).all()


def test_medium_validates():
    with pytest.raises(ValueError, match="loss"):
        Medium(loss=1.5)
    with pytest.raises(ValueError, match="range_m"):
        Medium(range_m=0)


def test_medium_with_unsorted_ids_sorts_each_table_by_sender_id():
    rng = np.random.default_rng(2)
    xy = rng.uniform(0, 6, (40, 2))
    ids = rng.permutation(1000)[:40].astype(np.int32)
    d = Medium(range_m=3.0).route(ids, xy, np.zeros(40), [b"%d" % i for i in ids])
    for i in range(40):
        true = np.hypot(*(xy - xy[i]).T)
        expect = sorted(int(ids[j]) for j in range(40) if j != i and true[j] <= 3.0)
        assert d[i].nbr_ids.tolist() == expect
        assert d[i].inbox == [b"%d" % j for j in expect]
        az = np.arctan2(*(xy[[int(np.flatnonzero(ids == j)[0]) for j in expect]] - xy[i]).T[::-1])
        assert np.allclose(d[i].nbr_azi, az, atol=1e-5)


def test_medium_sorted_and_unsorted_id_paths_agree_bit_for_bit():
    """Ids ascending take a sort-by-key path, others an argsort: the same numbers either way
    (only the order of each table, by sender id, differs)."""
    rng = np.random.default_rng(4)
    xy = rng.uniform(0, 8, (60, 2))
    th = rng.uniform(-np.pi, np.pi, 60)
    up = np.arange(60, dtype=np.int32) * 3
    down = up[::-1].copy()
    pk = [b"%d" % i if i % 4 else None for i in range(60)]
    fast = Medium(range_m=3.0).route(up, xy, th, pk)
    slow = Medium(range_m=3.0).route(down, xy, th, pk)
    index_up = {int(v): k for k, v in enumerate(up)}
    index_down = {int(v): k for k, v in enumerate(down)}
    for f, s in zip(fast, slow):
        a = {index_up[int(i)]: (d.tobytes(), z.tobytes()) for i, d, z in zip(f.nbr_ids, f.nbr_dist, f.nbr_azi)}
        b = {index_down[int(i)]: (d.tobytes(), z.tobytes()) for i, d, z in zip(s.nbr_ids, s.nbr_dist, s.nbr_azi)}
        assert a == b and sorted(f.inbox) == sorted(s.inbox)
    assert sum(len(f.nbr_ids) for f in fast) > 100  # the swarm is dense enough to test much
