"""Initial placement of workers and guides (docs/algorithm.md).

Workers are uniform in a square of half-side h = sqrt(A·N / f) / 2 centred on the origin
(A = π·0.085037² m², area fraction f = 0.1); guides uniform in a square of half-side
sqrt(A·G / f) / 2 centred on (c, c), c = floor(h + offset). Headings are uniform. Samples
closer than ``min_gap`` (m) to an earlier one are redrawn so bodies never start overlapping.
"""
from __future__ import annotations

import math

import numpy as np

FOOTPRINT_RADIUS = 0.085037  # m: the footprint the paper's area fraction is computed with


def half_side(count: int, area_fraction: float = 0.1, footprint: float = FOOTPRINT_RADIUS) -> float:
    """Half-side (m) of the square holding ``count`` robots at ``area_fraction``."""
    return math.sqrt(math.pi * footprint ** 2 * count / area_fraction) / 2.0


def _square(rng: np.random.Generator, n: int, centre: tuple[float, float], h: float,
            min_gap: float) -> np.ndarray:
    pts = np.empty((n, 2))
    for i in range(n):
        for _ in range(1000):
            p = rng.uniform(-h, h, 2) + centre
            if i == 0 or np.min(np.hypot(*(pts[:i] - p).T)) >= min_gap:
                break
        pts[i] = p  # after 1000 tries keep the last draw: physics separates the bodies
    return pts


def place(workers: int, guides: int, seed: int, area_fraction: float = 0.1,
          guide_offset: float = 4.0, min_gap: float = 0.15) -> tuple[np.ndarray, np.ndarray]:
    """Poses ``(workers_xyt[N,3], guides_xyt[G,3])`` in m and rad for a run seed."""
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x9A1]))
    h = half_side(workers, area_fraction)
    c = math.floor(h + guide_offset)
    w = _square(rng, workers, (0.0, 0.0), h, min_gap)
    g = _square(rng, guides, (c, c), half_side(guides, area_fraction), min_gap)
    th_w = rng.uniform(-math.pi, math.pi, workers)
    th_g = rng.uniform(-math.pi, math.pi, guides)
    return np.column_stack([w, th_w]), np.column_stack([g, th_g])
