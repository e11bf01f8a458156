"""The shaped harmonic potential and the worker control law (docs/algorithm.md, "Worker law").

phi(x) = a0 + k·x³ / (2|x|) = sign(x)·k·x²/2 (a0 = 0): a speed in m/s for a distance error x
in m, k in (m/s)/m². Negative below the rest distance (repulsion), positive above
(attraction). Every position here is in the worker's own frame (m): the law needs no
localization, only range and bearing to neighbours.
"""
from __future__ import annotations

from typing import NamedTuple, Sequence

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


class WorkerInput(NamedTuple):
    """One worker's step for :func:`worker_commands`: its neighbours' relative positions ``xy``
    (n, 2; m, own frame), the masks ``bonded`` and ``guides`` over them (n,), the rest
    distances ``rest`` (m: one for every bond, or one per bonded row in row order) and the law's
    parameters (units as in :func:`worker_command`)."""
    xy: np.ndarray
    bonded: np.ndarray
    rest: np.ndarray | float
    guides: np.ndarray
    mode: str
    law: str
    k: float
    alpha: float
    beta: float
    rfov: float
    density: float
    safety: float
    rigid_gain: float
    guide_speed: float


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

    One worker's case of :func:`worker_commands`, which computes many at once.
    """
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    return worker_commands([WorkerInput(
        xy, _as_mask(bonded, len(xy)), rest, _as_mask(guides, len(xy)), mode, law, k, alpha,
        beta, rfov, density, safety, rigid_gain, guide_speed)])[0]


def _as_mask(sel: np.ndarray, n: int) -> np.ndarray:
    sel = np.asarray(sel)
    if sel.dtype == bool:
        return sel
    mask = np.zeros(n, bool)
    mask[sel] = True
    return mask


def worker_commands(steps: Sequence[WorkerInput]) -> np.ndarray:
    """:func:`worker_command` for several workers at once: (len(steps), 2) m/s.

    Every row is the arithmetic :func:`worker_command` does for that worker alone, operation
    for operation on the same rows, and each sum adds its terms in row order (numpy's
    ``sum(axis=0)`` of an (n, 2) array is sequential), so a worker's command does not depend on
    which others share the call. The cost is a few numpy calls for all the rows, not a few per
    worker.
    """
    n = len(steps)
    lens = np.fromiter((len(s.xy) for s in steps), np.int64, n)
    seg = np.repeat(np.arange(n), lens)
    one = n == 1
    xy = steps[0].xy if one else np.concatenate([s.xy for s in steps])
    per = lambda name: np.fromiter((getattr(s, name) for s in steps), float, n)
    k, density = per("k"), per("density")
    mode = [s.mode for s in steps]
    reference = np.array([s.law == "reference" for s in steps])
    # the distances once for every neighbour; each term takes its rows
    d = np.hypot(xy[:, 0], xy[:, 1])

    def rows_of(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The rows' worker, distance and unit vector."""
        sr, dr = seg[rows], d[rows]
        return sr, dr, _unit(xy[rows], dr)

    sr, dr, u = rows_of(np.flatnonzero(d < per("safety")[seg]))
    safe, n_close = _segment_sums(phi(dr - density[sr], k[sr])[:, None] * u, sr, n)
    bonded = np.flatnonzero(steps[0].bonded if one else np.concatenate([s.bonded for s in steps]))
    sr, dr, u = rows_of(bonded)
    w, n_bond = _segment_sums(phi(dr - _rests(steps, sr), k[sr])[:, None] * u, sr, n)
    guides = steps[0].guides if one else np.concatenate([s.guides for s in steps])
    sr, dr, u = rows_of(np.flatnonzero(guides & (d < per("rfov")[seg])))
    shape = np.array([m == "shape" for m in mode])
    length = np.where(shape[sr], dr, per("guide_speed")[sr])
    pull, n_near = _segment_sums(length[:, None] * u, sr, n)   # reference
    away, _ = _segment_sums(u, sr, n)                          # paper
    gain = np.where([m == "rigid" for m in mode], per("rigid_gain"), 1.0)[:, None]
    with np.errstate(invalid="ignore", divide="ignore"):
        mean_w = np.where(n_bond[:, None] > 0, w / n_bond[:, None], 0.0)
        flee = np.where(reference[:, None], -pull, -(away / n_near[:, None]))
    alone = gain * np.where(reference[:, None], w, mean_w)
    guided = gain * (per("alpha")[:, None] * mean_w + per("beta")[:, None] * flee)
    out = np.where(n_near[:, None] > 0, guided, alone)
    return np.where(n_close[:, None] > 0, safe, out)


def _rests(steps: Sequence[WorkerInput], seg_bonded: np.ndarray) -> np.ndarray:
    """The rest distance (m) of every bonded row: the worker's one rest, or its own per row."""
    rests = [s.rest for s in steps]
    if all(isinstance(r, float) for r in rests):
        return np.fromiter(rests, float, len(steps))[seg_bonded]
    return np.concatenate([r if isinstance(r, np.ndarray) else
                           np.full(int(np.count_nonzero(s.bonded)), r, float)
                           for r, s in zip(rests, steps)])


def _segment_sums(values: np.ndarray, seg: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Per segment (``seg`` of each row, ascending; ``n`` segments) the sum of its rows of
    ``values`` (m, 2), added in row order as ``values.sum(axis=0)`` does, and their count."""
    counts = np.bincount(seg, minlength=n)
    if n == 1:
        return values.sum(axis=0)[None, :], counts
    if not len(seg):
        return np.zeros((n, 2)), counts
    start = np.cumsum(counts) - counts
    padded = np.zeros((n, int(counts.max()), 2))
    padded[seg, np.arange(len(seg)) - start[seg]] = values
    acc = padded[:, 0].copy()
    for j in range(1, padded.shape[1]):  # column by column: each row's terms in order
        acc += padded[:, j]
    return acc, counts
