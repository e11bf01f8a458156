"""The guides' formation-movement law (SPEC.md section 4.4), in the world frame.

u = α_g·v·ĝ + β_g·phi(|c| − |c0|)·ĉ + γ_g·phi(|c0|·e)·a, where ĝ is the unit vector to
the guide's current waypoint, c the vector from the guide to the centroid of the workers it
hears (|c0| its length when movement began), e the change (rad) of the angle between
(centroid → guide) and the goal direction since the start, and a the unit tangent around
the centroid that reduces e (the paper's p(θ) picks its sign). ``v`` is the guides' speed
(m/s; missions use 0.02, which moves a 50-worker clover at about 0.007 m/s); the harmonic
terms are already speeds. The orientation term is harmonic in the arc-length error |c0|·e
rather than the reference's constant 0.01·γ_g (far too weak to stop side guides from
drifting ahead of a slow cluster). The two formation terms together
are clamped to :data:`HOLD` · α_g·v, so they can slow a guide down nearly to a stop (waiting
for the cluster) but never send it back: unclamped, a front guide pulled toward a lagging
centroid pushes the front workers back, which moves the centroid back further, and the
formation drifts away from the goal. Clamped to a full stop (HOLD = 1), a waiting front guide
holds back the workers a waiting rear guide should push, and a 50-worker clover deadlocked
8 m along the way; much lower (0.75), rear guides plough into a cluster that does not follow
and split it. 0.9 leaves every guide creeping forward at 0.1·v at least.

What sets the formation's speed. Workers are overdamped (velocity = command) and their bond
terms roughly cancel over the swarm, so the centroid moves at about (Σ speeds of the workers
that are fleeing a guide) / N, each at most vmax = 0.1 m/s: only workers within rfov of a
guide that is behind them push the swarm forward. Measured on Khepera, 50 workers, seed 1,
``v`` = 0.02: the clover (one guide behind) moves at 0.0019 m/s, the dumbbell (two guides
behind) at 0.0054 m/s; raising ``v`` to 0.04 gave the clover only 0.0025 m/s, with its rear
guide 0.6 m deep in the cluster. So a 10 m clover run on Khepera lasts about 5,500 s
(the shipped clover missions allow 8,000 s), against the paper's 1,500-2,200 s.
"""
from __future__ import annotations

import math

import numpy as np

from agents.potential import phi

HOLD = 0.9  # the formation terms may take away at most this fraction of the goal speed


def wrap(a: float) -> float:
    """Angle wrapped to [−π, π)."""
    return (a + math.pi) % (2 * math.pi) - math.pi


def bearing_error(guide_from_centroid: np.ndarray, goal_dir: float, angle0: float) -> float:
    """Signed change (rad) of the angle between (centroid → guide) and the goal direction."""
    ang = math.atan2(guide_from_centroid[1], guide_from_centroid[0]) - goal_dir
    return wrap(ang - angle0)


def movement_command(to_waypoint: np.ndarray, to_centroid: np.ndarray, dist0: float,
                     goal_dir: float, angle0: float, *, speed: float, k: float,
                     alpha_g: float, beta_g: float, gamma_g: float) -> np.ndarray:
    """Velocity (m/s, world frame) of a guide moving the formation toward its waypoint."""
    u = np.zeros(2)
    gn = float(np.hypot(*to_waypoint))
    if gn > 1e-9:
        u += speed * alpha_g * to_waypoint / gn
    cn = float(np.hypot(*to_centroid))
    if cn > 1e-9:
        c_hat = to_centroid / cn
        f = beta_g * float(phi(cn - dist0, k)) * c_hat
        err = bearing_error(-to_centroid, goal_dir, angle0)
        # rot90(−ĉ) increases the angle of (centroid → guide): move against the error
        tang = np.array([c_hat[1], -c_hat[0]])
        f = f - gamma_g * float(phi(dist0 * err, k)) * tang
        fn = float(np.hypot(*f))
        cap = HOLD * speed * alpha_g
        u += f * (cap / fn) if fn > cap else f
    return u
