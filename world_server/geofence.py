"""The room's geofence: how far a point lies outside the scenario's convex room polygon. Pure."""

from __future__ import annotations

import math
from collections.abc import Sequence

__all__ = ["point_outside_distance"]


def point_outside_distance(x: float, y: float, polygon: Sequence[tuple[float, float]]) -> float:
    """How far ``(x, y)`` lies outside a convex polygon, m (0 inside or on its border).

    The polygon's vertices may go either way round.
    """
    n = len(polygon)
    area2 = sum(
        polygon[k][0] * polygon[(k + 1) % n][1] - polygon[(k + 1) % n][0] * polygon[k][1] for k in range(n)
    )
    sign = 1.0 if area2 >= 0 else -1.0
    inside = True
    for k in range(n):
        (ax, ay), (bx, by) = polygon[k], polygon[(k + 1) % n]
        if sign * ((bx - ax) * (y - ay) - (by - ay) * (x - ax)) < 0.0:
            inside = False
            break
    if inside:
        return 0.0
    best = math.inf
    for k in range(n):
        (ax, ay), (bx, by) = polygon[k], polygon[(k + 1) % n]
        ex, ey = bx - ax, by - ay
        length2 = ex * ex + ey * ey
        s = 0.0 if length2 == 0.0 else max(0.0, min(1.0, ((x - ax) * ex + (y - ay) * ey) / length2))
        best = min(best, math.hypot(x - (ax + s * ex), y - (ay + s * ey)))
    return best
