"""Shaping targets: where guides stand around the worker centroid to press a shape.

A shape is a list of targets ``(angle, distance)`` relative to the worker centroid, angle in
rad (world frame, CCW from +x, the goal direction of the paper's experiments), distance in m.
The paper's shapes (docs/algorithm.md) are built here; user shapes are given as lists of
``(angle, distance)`` pairs and only validated.
"""
from __future__ import annotations

import math
from typing import Sequence

Target = tuple[float, float]

SHAPES = ("clover", "dumbbell", "circle", "custom")

_CLOVER_ANGLES = (0.0, math.pi / 2, math.pi, -math.pi / 2)
_DUMBBELL_ANGLES = (-math.pi + 0.349, math.pi - 0.349, 0.349, -0.349)
_CIRCLE_MAX_SPACING = 0.39  # rad: the reference's cap on the arc spacing


def default_distance(shape: str, workers: int) -> float:
    """Shaping distance dˢ (m) by swarm size, as the paper's experiments used."""
    if shape in ("clover", "dumbbell"):
        if workers <= 100:
            return 1.5
        return 2.0 if workers <= 300 else 3.0
    if shape == "circle":
        if workers <= 50:
            return 1.5
        if workers <= 100:
            return 2.0
        return 4.5 if workers <= 300 else 7.5
    raise ValueError(f"shape: no default distance for {shape!r}; accepted: clover, dumbbell, circle")


def _repeat(angles: Sequence[float], guides: int, distance: float) -> list[Target]:
    # The reference repeats the lobe angles: extra guides line up radially behind the first.
    return [(angles[i % len(angles)], distance) for i in range(guides)]


def circle_angles(guides: int) -> list[float]:
    """Angles on an arc centred on π (behind the cluster): π, π−Δ, −π+Δ, π−2Δ, …"""
    delta = min(math.pi / max(guides, 1), _CIRCLE_MAX_SPACING)
    out = [math.pi]
    step = 1
    while len(out) < guides:
        out.append(math.pi - delta * step)
        if len(out) < guides:
            out.append(-math.pi + delta * step)
        step += 1
    return out


def shape_targets(shape: str, guides: int, workers: int, distance: float | None = None,
                  points: Sequence[Sequence[float]] | None = None) -> list[Target]:
    """Targets (angle rad, distance m) for ``guides`` guides around ``workers`` workers.

    ``distance`` overrides the size-based default; ``points`` are the user shape's pairs.
    """
    if guides < 1:
        raise ValueError(f"guides: must be >= 1, got {guides}")
    if shape == "custom":
        if not points:
            raise ValueError("points: a custom shape needs a non-empty list of [angle, distance]")
        out = []
        for p in points:
            if len(p) != 2 or not all(isinstance(v, (int, float)) for v in p) or p[1] <= 0:
                raise ValueError(f"points: each entry is [angle_rad, distance_m > 0], got {p!r}")
            out.append((float(p[0]), float(p[1])))
        return out
    d = default_distance(shape, workers) if distance is None else float(distance)
    if shape == "clover":
        return _repeat(_CLOVER_ANGLES, guides, d)
    if shape == "dumbbell":
        return _repeat(_DUMBBELL_ANGLES, guides, d)
    if shape == "circle":
        return [(a, d) for a in circle_angles(guides)]
    raise ValueError(f"shape: unknown {shape!r}; accepted: {', '.join(SHAPES)}")
