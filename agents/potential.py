"""The shaped harmonic potential and the worker control law, on numpy arrays.

phi(x) = a0 + k·x³ / (2|x|) = sign(x)·k·x²/2 (a0 = 0): a speed in m/s for a distance error x
in m, k in (m/s)/m². Negative below the rest distance (repulsion), positive above
(attraction). The worker law (SPEC.md section 3) is evaluated on all of a worker's
neighbours at once: positions are in the worker's own frame (m), so no localization is needed.
"""
from __future__ import annotations

import numpy as np


def phi(x: np.ndarray | float, k: float) -> np.ndarray:
    """Shaped harmonic potential: sign(x)·k·x²/2, 0 at x = 0 (m/s)."""
    x = np.asarray(x, dtype=float)
    return 0.5 * k * x * np.abs(x)


def _units(xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    d = np.hypot(xy[:, 0], xy[:, 1])
    safe = np.where(d > 1e-9, d, 1.0)  # a neighbour at distance 0 has no direction
    return xy / safe[:, None], d


def bond_term(xy: np.ndarray, rest: np.ndarray, k: float) -> np.ndarray:
    """w: mean of phi(d − rest)·unit(x_j) over the bonded neighbours (m/s); 0 if none."""
    if len(xy) == 0:
        return np.zeros(2)
    u, d = _units(xy)
    return (phi(d - rest, k)[:, None] * u).mean(axis=0)


def guide_term(gxy: np.ndarray, rfov: float) -> np.ndarray:
    """g: mean unit vector away from the guides closer than rfov (m/s); 0 if none.

    This is phi⁺ of the paper as the reference implemented it: a unit push (the speed limit
    clamps it) for every guide inside the reaction distance, nothing outside.
    """
    if len(gxy) == 0:
        return np.zeros(2)
    u, d = _units(gxy)
    near = d < rfov
    if not near.any():
        return np.zeros(2)
    return -u[near].mean(axis=0)


def safety_term(xy: np.ndarray, rest: float, safety: float, k: float) -> np.ndarray | None:
    """Repulsion from every neighbour closer than ``safety`` (m), or None when none is."""
    if len(xy) == 0:
        return None
    u, d = _units(xy)
    close = d < safety
    if not close.any():
        return None
    return (phi(d[close] - rest, k)[:, None] * u[close]).sum(axis=0)


def worker_command(bond_xy: np.ndarray, bond_rest: np.ndarray, guide_xy: np.ndarray,
                   all_xy: np.ndarray, *, k: float, alpha: float, beta: float, rfov: float,
                   density: float, safety: float, gain: float = 1.0) -> np.ndarray:
    """The worker's velocity command (m/s, own frame): u = α·w + β·g, or w with no guide near.

    ``bond_xy``/``bond_rest``: the bonded worker neighbours and their rest distances (m);
    ``guide_xy``: guide neighbours; ``all_xy``: every neighbour, for the safety override.
    ``gain`` scales the result (the rigid mode's 5×).
    """
    s = safety_term(all_xy, density, safety, k)
    if s is not None:
        return s
    w = bond_term(bond_xy, bond_rest, k)
    g = guide_term(guide_xy, rfov)
    if g.any():
        return gain * (alpha * w + beta * g)
    return gain * w
