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


def units(xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit vectors (k, 2) toward relative positions ``xy`` (k, 2) m, and their distances
    (k,) m. Element-wise: the rows of a subset equal the subset's own, so a step computes
    them once for all its neighbours."""
    d = np.hypot(xy[:, 0], xy[:, 1])
    safe = np.where(d > 1e-9, d, 1.0)  # a neighbour at distance 0 has no direction
    return xy / safe[:, None], d


def _mean_rows(v: np.ndarray) -> np.ndarray:
    # what ndarray.mean(axis=0) computes (the sum over rows, then one division), without
    # its per-call overhead
    return np.add.reduce(v, axis=0) / len(v)


Rows = "np.ndarray | slice"   # row selection of the units: an index array or a slice


def command(u: np.ndarray, d: np.ndarray, safe_rows: Rows, bond_rows: Rows,
            bond_rest: np.ndarray | float, guide_rows: Rows, *, k: float, alpha: float,
            beta: float, rfov: float, density: float, safety: float,
            gain: float = 1.0) -> np.ndarray:
    """The worker law on precomputed ``units`` (``u``, ``d``): the rows ``safe_rows`` are
    every neighbour (the safety override), ``bond_rows`` the bonded worker neighbours with
    rest distances ``bond_rest`` (m, an array or one value), ``guide_rows`` the guides.
    Returns the command (m/s, own frame); see :func:`worker_command`."""
    ds = d[safe_rows]
    close = ds < safety
    if close.any():
        return (phi(ds[close] - density, k)[:, None] * u[safe_rows][close]).sum(axis=0)
    ub = u[bond_rows]
    if len(ub):
        w = _mean_rows(phi(d[bond_rows] - bond_rest, k)[:, None] * ub)
    else:
        w = np.zeros(2)
    g = np.zeros(2)
    dg = d[guide_rows]
    if len(dg):
        near = dg < rfov
        if near.any():
            g = -_mean_rows(u[guide_rows][near])
    if g.any():
        return gain * (alpha * w + beta * g)
    return gain * w


def worker_command(bond_xy: np.ndarray, bond_rest: np.ndarray, guide_xy: np.ndarray,
                   all_xy: np.ndarray, *, k: float, alpha: float, beta: float, rfov: float,
                   density: float, safety: float, gain: float = 1.0) -> np.ndarray:
    """The worker's velocity command (m/s, own frame): u = α·w + β·g, or w with no guide near;
    replaced by the safety repulsion when any neighbour is closer than ``safety`` m.

    w: mean of phi(d − rest)·unit(x_j) over the bonded worker neighbours ``bond_xy`` with
    rest distances ``bond_rest`` (m); g: mean unit vector away from the guides ``guide_xy``
    closer than ``rfov`` (phi⁺ of the paper as the reference implemented it: a unit push,
    the speed limit clamps it); safety: the sum of phi(d − density)·unit(x_j) over the
    neighbours of ``all_xy`` closer than ``safety``. ``gain`` scales the result (the rigid
    mode's 5×). The worker script calls :func:`command` on its neighbours' units instead.
    """
    na, nb = len(all_xy), len(bond_xy)
    u, d = units(np.concatenate([all_xy, bond_xy, guide_xy]).reshape(-1, 2))
    return command(u, d, slice(0, na), slice(na, na + nb), bond_rest, slice(na + nb, None),
                   k=k, alpha=alpha, beta=beta, rfov=rfov, density=density, safety=safety,
                   gain=gain)
