"""Shaping targets (docs/algorithm.md, "Shapes") and the shape-formed check."""
import math

import numpy as np
import pytest

from agents.shapecheck import lobe_ratio, outline
from agents.shapes import circle_angles, default_distance, shape_targets

CLOVER = (0.0, math.pi / 2, math.pi, -math.pi / 2)


def test_clover_repeats_the_four_lobes():
    t = shape_targets("clover", 8, 100)
    assert [a for a, _ in t] == list(CLOVER) * 2
    assert {d for _, d in t} == {1.5}


@pytest.mark.parametrize("shape,n,d", [("clover", 50, 1.5), ("clover", 300, 2.0),
                                       ("clover", 1000, 3.0), ("dumbbell", 100, 1.5),
                                       ("circle", 50, 1.5), ("circle", 100, 2.0),
                                       ("circle", 300, 4.5), ("circle", 1000, 7.5)])
def test_default_distances_follow_the_swarm_size(shape, n, d):
    assert default_distance(shape, n) == d


def test_circle_arc_is_centred_behind_the_cluster():
    a = circle_angles(9)
    delta = math.pi / 9
    assert a[0] == pytest.approx(math.pi)
    assert a[1] == pytest.approx(math.pi - delta) and a[2] == pytest.approx(-math.pi + delta)
    assert len(set(np.round(a, 9))) == 9
    # spacing capped at 0.39 rad for few guides
    assert circle_angles(4)[1] == pytest.approx(math.pi - 0.39)


def test_dumbbell_angles():
    a = sorted(x for x, _ in shape_targets("dumbbell", 4, 50))
    assert a == pytest.approx(sorted([-math.pi + 0.349, math.pi - 0.349, 0.349, -0.349]))


def test_custom_shape_is_validated():
    assert shape_targets("custom", 2, 50, points=[[0.0, 1.0], [3.0, 2.0]]) == [(0.0, 1.0), (3.0, 2.0)]
    with pytest.raises(ValueError, match="points"):
        shape_targets("custom", 2, 50, points=[[0.0, -1.0]])
    with pytest.raises(ValueError, match="shape"):
        shape_targets("star", 2, 50)


def _disc(n, r, rng):
    rad = r * np.sqrt(rng.uniform(0, 1, n))
    ang = rng.uniform(-math.pi, math.pi, n)
    return np.column_stack([rad * np.cos(ang), rad * np.sin(ang)])


def test_lobe_ratio_separates_a_clover_from_a_round_cluster():
    rng = np.random.default_rng(3)
    disc = _disc(400, 2.0, rng)
    assert lobe_ratio(disc, CLOVER) < 1.1
    # a clover outline: r(θ) = 1 + 0.8·|sin 2θ| is indented at the four guide angles
    ang = rng.uniform(-math.pi, math.pi, 400)
    r = (1.0 + 0.8 * np.abs(np.sin(2 * ang))) * np.sqrt(rng.uniform(0, 1, 400))
    clover = np.column_stack([r * np.cos(ang), r * np.sin(ang)])
    assert lobe_ratio(clover, CLOVER) > 1.3


def test_outline_follows_the_clusters_edge():
    rng = np.random.default_rng(4)
    disc = _disc(2000, 2.0, rng) + [3.0, -1.0]
    pts = outline(disc, sectors=36)
    r = np.hypot(*(pts - disc.mean(axis=0)).T)
    assert pts.shape == (36, 2)
    assert np.all(np.abs(r - 2.0 * math.sqrt(0.9)) < 0.15)  # 90th percentile of a uniform disc
    ang = rng.uniform(-math.pi, math.pi, 4000)
    rr = (1.0 + 0.8 * np.abs(np.sin(2 * ang))) * np.sqrt(rng.uniform(0, 1, 4000))
    r = np.hypot(*(outline(np.column_stack([rr * np.cos(ang), rr * np.sin(ang)]), sectors=8)).T)
    assert r[1::2].min() > 1.3 * r[0::2].max()  # lobes at the diagonals, dents on the axes
