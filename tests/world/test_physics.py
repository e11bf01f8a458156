"""Physics: the two robot models, collisions, batch order."""
import math

import numpy as np
import pytest

from world.physics import Physics, khepera_wheels

R, VMAX, DT = 0.0704, 0.10, 0.1


def one(model, theta=0.0):
    return Physics(np.array([[0.0, 0.0]]), np.array([theta]), model=model, radius=R, vmax=VMAX, dt=DT)


def test_holonomic_clamps_speed_and_keeps_heading():
    p = one("holonomic", theta=math.pi / 2)
    for _ in range(10):
        p.step(np.array([[1.0, 0.0]]))  # 1 m/s forward, robot faces +y
    assert p.xy[0, 0] == pytest.approx(0.0, abs=1e-9)
    assert p.xy[0, 1] == pytest.approx(10 * VMAX * DT, rel=1e-6)
    assert p.theta[0] == pytest.approx(math.pi / 2)


def test_holonomic_moves_sideways_in_robot_frame():
    p = one("holonomic")
    p.step(np.array([[0.0, 0.05]]))  # left = +y for a robot facing +x
    assert p.xy[0] == pytest.approx([0.0, 0.005], abs=1e-9)


def test_khepera_straight_when_heading_error_small():
    p = one("khepera")
    p.step(np.array([[0.08, 0.0]]))
    assert p.xy[0] == pytest.approx([0.008, 0.0], abs=1e-9)
    assert p.theta[0] == pytest.approx(0.0, abs=1e-12)


def test_khepera_turns_on_the_spot_when_target_behind():
    p = one("khepera")
    p.step(np.array([[-0.05, 0.01]]))  # behind and a bit left: hard left turn
    assert np.hypot(*p.xy[0]) == pytest.approx(0.0, abs=1e-9)
    assert p.theta[0] == pytest.approx(2 * VMAX / 0.1054 * DT, rel=1e-6)


def test_khepera_arcs_for_moderate_error_and_respects_wheel_limit():
    cmd = np.array([[0.1, 0.1]])  # 45 deg left at full speed
    left, right = khepera_wheels(cmd, np.zeros(1, np.int8), VMAX)
    assert 0 < left[0] < right[0] <= VMAX + 1e-12
    p = one("khepera")
    p.step(cmd)
    assert p.xy[0, 0] > 0 and p.theta[0] > 0


def test_khepera_hysteresis_keeps_hard_turn_until_soft_threshold():
    state = np.array([2], np.int8)  # HARD_TURN
    khepera_wheels(np.array([[math.cos(1.4), math.sin(1.4)]]), state, VMAX)  # 80 deg
    assert state[0] == 2  # still above the 70 deg soft-turn threshold
    khepera_wheels(np.array([[math.cos(1.0), math.sin(1.0)]]), state, VMAX)  # 57 deg
    assert state[0] == 1


def test_zero_command_stands_still():
    for model in ("holonomic", "khepera"):
        p = one(model, theta=0.3)
        p.step(np.zeros((1, 2)))
        assert p.xy[0] == pytest.approx([0.0, 0.0], abs=1e-12)


def test_collisions_keep_bodies_apart():
    xy = np.array([[-0.3, 0.0], [0.3, 0.0]])
    p = Physics(xy, np.array([0.0, math.pi]), model="khepera", radius=R, vmax=VMAX, dt=DT)
    for _ in range(100):
        p.step(np.array([[0.1, 0.0], [0.1, 0.0]]))  # drive into each other
    gap = np.hypot(*(p.xy[0] - p.xy[1]))
    assert gap > 2 * R * 0.9


def test_batch_order_is_robot_order():
    rng = np.random.default_rng(3)
    xy = rng.uniform(-5, 5, (50, 2))
    p = Physics(xy, rng.uniform(-3, 3, 50), model="holonomic", radius=R, vmax=VMAX, dt=DT)
    assert p.xy == pytest.approx(xy)
    cmd = np.zeros((50, 2))
    cmd[7] = [0.05, 0.0]
    before = p.xy.copy()
    p.step(cmd)
    moved = np.flatnonzero(np.hypot(*(p.xy - before).T) > 1e-9)
    assert moved.tolist() == [7]


def test_unknown_model_is_rejected():
    with pytest.raises(ValueError, match="world.model"):
        one("tank")
