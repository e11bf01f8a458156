"""The shaped harmonic potential and the worker control law (docs/algorithm.md, "Worker law").

phi(x) = a0 + k·x³ / (2|x|) = sign(x)·k·x²/2 (a0 = 0): a speed in m/s for a distance error x
in m, k in (m/s)/m². Negative below the rest distance (repulsion), positive above
(attraction). Every position here is in the worker's own frame (m): the law needs no
localization, only range and bearing to neighbours.
"""
from __future__ import annotations

import numpy as np

#: The worker laws: ``"reference"`` (the magnitudes of the paper's own code, the default) and
#: ``"paper"`` (both terms as means, as the paper's text writes them).
LAWS = ("reference", "paper")


def phi(x: np.ndarray | float, k: float) -> np.ndarray:
    """Shaped harmonic potential: sign(x)·k·x²/2, 0 at x = 0 (m/s)."""
    x = np.asarray(x, dtype=float)
    return 0.5 * k * x * np.abs(x)


def _unit(xy: np.ndarray, d: np.ndarray) -> np.ndarray:
    """``xy`` (n, 2) divided by its distances ``d`` (n,); a point at distance 0 has no direction."""
    return xy / np.where(d > 1e-9, d, 1.0)[:, None]


def _mean(v: np.ndarray) -> np.ndarray:
    return v.sum(axis=0) / len(v) if len(v) else np.zeros(2)


def worker_command(xy: np.ndarray, bonded: np.ndarray, rest: np.ndarray | float,
                   guides: np.ndarray, *, mode: str, law: str = "reference", k: float,
                   alpha: float, beta: float, rfov: float, density: float, safety: float,
                   rigid_gain: float, guide_speed: float) -> np.ndarray:
    """The worker's velocity command (m/s, own frame), before the robot's speed limit.

    ``xy`` (n, 2) are the relative positions of every neighbour heard (m); ``bonded`` selects
    (indices or a mask) the bonded worker neighbours among them (which ones depends on the
    mode; the caller chooses), with rest distances ``rest`` (m); ``guides`` selects the
    guides. With w_j = phi(d_j − rest_j)·x̂_j and G = ``rigid_gain`` in ``rigid`` mode, else 1:

    - safety: if any neighbour is closer than ``safety``, u = Σ_{d_j < safety}
      phi(d_j − density)·x̂_j, whatever the law and mode;
    - ``law = "reference"``: with no guide within ``rfov``, u = G·Σ_j w_j; otherwise
      u = G·(α·mean_j w_j − β·Σ_g v_g) over the guides within ``rfov``, v_g pointing at the
      guide with length ``guide_speed`` (m/s) in ``loose`` and ``rigid``, and the guide's
      distance read as a speed (d m → d m/s) in ``shape``;
    - ``law = "paper"``: the means of the paper's text: u = G·mean_j w_j, or
      G·(α·mean_j w_j + β·mean_g(−x̂_g)) with a guide within ``rfov``.
    """
    # the distances once for every neighbour; each term takes its rows
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    d = np.hypot(xy[:, 0], xy[:, 1])
    close = d < safety
    if close.any():
        dc = d[close]
        return (phi(dc - density, k)[:, None] * _unit(xy[close], dc)).sum(axis=0)
    gain = rigid_gain if mode == "rigid" else 1.0
    bd = d[bonded]
    w = phi(bd - rest, k)[:, None] * _unit(xy[bonded], bd)
    gd = d[guides]
    near = gd < rfov
    if not near.any():
        return gain * (w.sum(axis=0) if law == "reference" else _mean(w))
    gd = gd[near]
    gu = _unit(xy[guides][near], gd)
    if law == "reference":
        length = gd if mode == "shape" else np.full(len(gd), guide_speed)
        flee = -(length[:, None] * gu).sum(axis=0)
    else:
        flee = -_mean(gu)
    return gain * (alpha * _mean(w) + beta * flee)
