"""The guides' formation-movement law (docs/algorithm.md, "Movement"), in the world frame.

u = α_g·v·ĝ + β_g·phi(|c| − r)·ĉ + γ_g·v·p·t̂

- ĝ: the unit vector to the guide's current waypoint, v the guides' speed (m/s);
- c: the vector from the guide to the centroid of the workers it hears, r the distance it
  keeps to it (the distance when movement began plus a margin);
- t̂: the unit tangent around the centroid, p = ±1 the sign that turns the guide back toward
  the angle of (centroid → guide) it had when movement began (the paper's p(θ)).

No term is clamped: a guide ahead of a lagging cluster is pulled back to it.
"""
from __future__ import annotations

import math

import numpy as np

from agents.potential import phi


def wrap(a: float) -> float:
    """Angle wrapped to [−π, π)."""
    return (a + math.pi) % (2 * math.pi) - math.pi


def bearing_error(guide_from_centroid: np.ndarray, angle0: float) -> float:
    """Signed change (rad) of the world angle of (centroid → guide) since it was ``angle0``."""
    return wrap(math.atan2(guide_from_centroid[1], guide_from_centroid[0]) - angle0)


def movement_command(to_waypoint: np.ndarray, to_centroid: np.ndarray, keep: float,
                     angle0: float, *, speed: float, k: float, alpha_g: float, beta_g: float,
                     gamma_g: float) -> np.ndarray:
    """Velocity (m/s, world frame) of a guide moving the formation toward its waypoint.

    ``to_waypoint`` and ``to_centroid`` are vectors (m) from the guide, ``keep`` the distance
    (m) it keeps to the centroid, ``angle0`` the world angle (rad) of (centroid → guide) to
    hold; see the module docs for the law.
    """
    u = np.zeros(2)
    gn = float(np.hypot(*to_waypoint))
    if gn > 1e-9:
        u += alpha_g * speed * to_waypoint / gn
    cn = float(np.hypot(*to_centroid))
    if cn > 1e-9:
        c_hat = to_centroid / cn
        u += beta_g * float(phi(cn - keep, k)) * c_hat
        # rot90(−ĉ) is the direction that increases the angle of (centroid → guide)
        tangent = np.array([c_hat[1], -c_hat[0]])
        u -= gamma_g * speed * float(np.sign(bearing_error(-to_centroid, angle0))) * tangent
    return u
