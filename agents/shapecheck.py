"""Has a shape formed? The workers' radial profile per sector around their centroid.

Guides press the cluster in at their target angles, so there the outline is indented, and
the workers bulge out into lobes between them. :func:`lobe_ratio` compares the outline
radius (a high percentile of the workers' distances to their centroid, m) in the sectors
between neighbouring target angles with the radius in the sectors at the target angles;
a round, unshaped cluster gives about 1, a clover clearly more; :data:`FORMED` is where a
shape counts as formed.
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from agents.movement import wrap

#: lobe ratio above which a shape counts as formed (a round cluster gives about 1; guides
#: standing at its edge before pressing indent it a little, to about 1.3)
FORMED = 1.4


def sector_radius(xy: np.ndarray, centre: np.ndarray, angle: float, half_width: float,
                  q: float = 90.0) -> float:
    """The ``q``-th percentile distance (m) of the points within ±half_width of ``angle``."""
    rel = np.asarray(xy, float) - centre
    ang = np.arctan2(rel[:, 1], rel[:, 0])
    sel = np.abs((ang - angle + math.pi) % (2 * math.pi) - math.pi) < half_width
    if not sel.any():
        return 0.0
    return float(np.percentile(np.hypot(rel[sel, 0], rel[sel, 1]), q))


def outline(workers_xy: np.ndarray, sectors: int = 72, half_width: float = math.pi / 24,
            q: float = 90.0) -> np.ndarray:
    """The workers' outline as the check sees it: (sectors, 2) points (m, world frame), the
    ``q``-th percentile radius of each sector around the centroid, CCW from +x."""
    xy = np.asarray(workers_xy, float)
    c = xy.mean(axis=0)
    angles = np.arange(sectors) * (2 * math.pi / sectors)
    r = np.array([sector_radius(xy, c, a, half_width, q) for a in angles])
    return c + r[:, None] * np.column_stack([np.cos(angles), np.sin(angles)])


def lobe_ratio(workers_xy: np.ndarray, target_angles: Sequence[float],
               half_width: float = math.pi / 12) -> float:
    """Mean outline radius between the target angles over the mean radius at them."""
    xy = np.asarray(workers_xy, float)
    c = xy.mean(axis=0)
    angles = sorted({round(wrap(a), 6) for a in target_angles})
    if len(angles) < 2:
        raise ValueError("target_angles: need at least two distinct angles")
    gaps = [(a, (angles[(i + 1) % len(angles)] - a) % (2 * math.pi))
            for i, a in enumerate(angles)]
    mids = [a + g / 2 for a, g in gaps]
    at = np.mean([sector_radius(xy, c, a, half_width) for a in angles])
    between = np.mean([sector_radius(xy, c, m, half_width) for m in mids])
    return float(between / at) if at > 0 else math.inf


def groups(workers_xy: np.ndarray, link: float) -> list[int]:
    """Sizes of the connected groups of workers, largest first: two workers closer than
    ``link`` (m) are in one group. With ``link`` the bond reach (CP fov + the worker's
    fov_margin), a worker outside the largest group has no chain of bonds to the formation:
    with no guide near it stands still (the worker law gives it no command), left behind."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    xy = np.asarray(workers_xy, float).reshape(-1, 2)
    xy = xy[~np.isnan(xy).any(axis=1)]
    if not len(xy):
        return []
    pairs = cKDTree(xy).query_pairs(link, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(xy),) * 2)
    _, labels = connected_components(graph, directed=False)
    return sorted(np.bincount(labels).tolist(), reverse=True)
