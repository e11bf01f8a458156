"""Fake robot kinematics and odometry errors (deploy/fakerobot.py), without zenoh."""
import math

import numpy as np
import pytest

from deploy.drivers import compose
from deploy.fakerobot import FakeLab, _relative, arc
from runtime.platform import keys
from runtime.platform.robotwire import decode_odometry, encode_command


class FakeTx:
    """Records puts; holds the subscriptions' callbacks (the lab's only use of a transport)."""

    def __init__(self):
        self.puts, self.subs = [], {}

    def put(self, key, payload):
        self.puts.append((key, payload))

    def subscribe_callback(self, key, fn):
        self.subs[key] = fn


def test_arc_by_hand():
    p = np.array([0.0, 0.0, 0.0])
    arc(p, 0.1, 0.0, 2.0)                      # straight: 0.2 m along +x
    assert p.tolist() == pytest.approx([0.2, 0.0, 0.0])
    p = np.array([0.0, 0.0, 0.0])
    arc(p, 0.1, 0.1, math.pi / 2 / 0.1)        # a quarter circle of radius 1 m, to the left
    assert p.tolist() == pytest.approx([1.0, 1.0, math.pi / 2])
    p = np.array([1.0, 2.0, math.pi])
    arc(p, 0.0, -1.0, math.pi)                 # on the spot, half a turn
    assert p[:2].tolist() == pytest.approx([1.0, 2.0]) and abs(p[2]) == pytest.approx(0.0, abs=1e-9)


def test_frames_compose_and_relative_are_inverse():
    origin = (1.0, -2.0, 0.7)
    world = (1.5, -1.2, -2.9)
    rel = _relative(origin, list(world))
    assert compose(origin, tuple(rel)) == pytest.approx(world)
    # by hand: origin facing +y; a point 1 m ahead in its frame is +y in the world
    assert compose((0.0, 0.0, math.pi / 2), (1.0, 0.0, 0.0)) == pytest.approx((0.0, 1.0, math.pi / 2))


def _lab(**kw):
    tx = FakeTx()
    lab = FakeLab(tx, {3: (0.0, 0.0, 0.0)}, rate=10.0, **kw)
    return tx, lab


def _drive(tx, lab, steps, vx=0.1, vy=0.0):
    t = 0.0
    for k in range(steps):
        tx.subs[keys.drive_cmd(3)](encode_command(3, k, vx, vy))
        lab.robots[3].cmd_at = t  # the command arrived now (the lab's clock is ours here)
        lab.step(t)
        t += 0.1
    return t


def test_straight_drive_at_the_wheel_speed_limit_and_the_watchdog():
    tx, lab = _lab()
    t = _drive(tx, lab, 20, vx=0.5)            # asked for 0.5 m/s: the wheels give 0.10
    r = lab.robots[3]
    assert r.truth.tolist() == pytest.approx([0.2, 0.0, 0.0])  # 20 steps of 0.1 s
    assert r.odom.tolist() == pytest.approx(r.truth.tolist())   # no noise, no drift
    odo = [decode_odometry(p) for k, p in tx.puts if k == keys.drive_odom(3)]
    truth = [decode_odometry(p, "truth") for k, p in tx.puts if k == keys.drive_truth(3)]
    assert len(odo) == len(truth) == 20 and odo[-1].x == pytest.approx(0.2)
    lab.step(t + 1.0)                          # no command for 1 s: the watchdog stops it
    assert r.truth[0] == pytest.approx(0.2)


def test_drift_bends_the_odometry_not_the_truth():
    tx, lab = _lab(drift=0.05)
    _drive(tx, lab, 50, vx=0.1)
    r = lab.robots[3]
    assert r.truth[1] == pytest.approx(0.0, abs=1e-12)
    # The right wheel reads 5 % fast: the estimate turns left, omega = 0.005 / 0.1054 rad/s.
    assert r.odom[2] == pytest.approx(50 * 0.1 * 0.005 / 0.1054, rel=1e-6)
    assert r.odom[1] > 0.0


def test_dropout_and_latency():
    tx, lab = _lab(dropout=0.5, seed=4)
    _drive(tx, lab, 200)
    n = sum(1 for k, _ in tx.puts if k == keys.drive_odom(3))
    assert n + lab.dropped == 200 and 60 < lab.dropped < 140
    tx, lab = _lab(latency=0.3)
    _drive(tx, lab, 5)
    assert not any(k == keys.drive_odom(3) for k, _ in tx.puts)  # all still in flight
    lab.flush(0.35)                            # due: only the one sent at 0.0 (at 0.3 s)
    assert sum(1 for k, _ in tx.puts if k == keys.drive_odom(3)) == 1
    lab.flush(10.0)
    assert sum(1 for k, _ in tx.puts if k == keys.drive_odom(3)) == 5


def test_malformed_commands_are_counted_and_ignored():
    tx, lab = _lab()
    tx.subs[keys.drive_cmd(3)](b"junk")
    tx.subs[keys.drive_cmd(3)](encode_command(4, 0, 0.1, 0.0))  # another robot's
    assert lab.malformed == 2 and lab.robots[3].commands == 0
