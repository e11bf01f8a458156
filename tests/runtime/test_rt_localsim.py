"""LocalSwarm: holonomic kinematics, speed limit, kill, determinism, bad options."""
from __future__ import annotations

import math

import numpy as np
import pytest

from runtime import VM, LocalSwarm, Medium

from rt_helpers import FnScript


def _swarm(step, n=2, theta=0.0, seed=0, kinematics="holonomic", vmax=0.1):
    vms = [VM(i, FnScript(step=step), role="worker", seed=seed, params={}, localization=True)
           for i in range(n)]
    xy = np.column_stack((np.arange(n) * 1.0, np.zeros(n)))
    return LocalSwarm(vms, xy, np.full(n, theta), Medium(range_m=4.0, seed=seed),
                      kinematics=kinematics, vmax=vmax)


def test_holonomic_moves_in_the_robot_frame_and_clamps_speed():
    sw = _swarm(lambda r: r.goto(0.05, 0.0), theta=math.pi / 2)
    sw.run(10)                                   # 1 s at 0.05 m/s along the heading (+y)
    assert np.allclose(sw.xy[:, 1], 0.05) and np.allclose(sw.xy[:, 0], [0.0, 1.0])
    fast = _swarm(lambda r: r.goto(3.0, 4.0), vmax=0.1)
    fast.run(10)
    assert np.allclose(np.hypot(*(fast.xy[0])), 0.1)
    assert np.allclose(fast.xy[0], [0.06, 0.08])


def test_static_robots_do_not_move_and_pose_follows():
    seen = []
    sw = _swarm(lambda r: (r.goto(0.1, 0.0), seen.append(r.pose)), kinematics="static")
    sw.run(3)
    assert np.allclose(sw.xy, [[0, 0], [1, 0]]) and seen[-1] == (1.0, 0.0, 0.0)


def test_killed_robot_stops_and_is_reported_dead():
    dead_seen = []

    def step(r):
        r.goto(0.1, 0.0)
        dead_seen.append((r.id, r.neighbors.count()))
    sw = _swarm(step)
    sw.run(1)
    sw.kill(1)
    x1 = sw.xy[1].copy()
    dead_seen.clear()
    sw.run(2)
    assert dead_seen == [(0, 0), (0, 0)] and np.allclose(sw.xy[1], x1)
    assert sw.vms[0].robot.lost == {1}


def test_same_seed_same_run():
    def step(r):
        r.goto(float(r.rng.normal(0, 0.05)), float(r.rng.normal(0, 0.05)))
    a, b, c = _swarm(step, n=5, seed=3), _swarm(step, n=5, seed=3), _swarm(step, n=5, seed=4)
    for s in (a, b, c):
        s.run(20)
    assert np.array_equal(a.xy, b.xy) and not np.array_equal(a.xy, c.xy)


def test_options_are_validated():
    with pytest.raises(ValueError, match="kinematics"):
        _swarm(lambda r: None, kinematics="khepera")
    with pytest.raises(ValueError, match="vmax"):
        _swarm(lambda r: None, vmax=0)
