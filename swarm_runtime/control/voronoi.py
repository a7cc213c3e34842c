"""The cell polygon of eq. (12): Q cut by the bisector half-planes of the detected neighbours.

Sutherland-Hodgman clips of the convex environment polygon, in scalar Python (a dozen vertices: numpy's
per-call overhead would be most of the cost). :mod:`swarm_runtime.control.coverage` intersects the polygon
with the sensing disc and integrates over it; the compiled cell
(:mod:`swarm_runtime.control.kernels.cell`) repeats these clips operation for operation.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

Point = tuple[float, float]


def clip_half_plane(polygon: list[Point], normal: Point, offset: float) -> list[Point]:
    """Keep the part of a convex polygon with ``normal . q <= offset`` (Sutherland-Hodgman)."""
    nx, ny = normal
    out: list[Point] = []
    if not polygon:
        return out
    # Each vertex's signed distance once (the edge loop needs it at both ends).
    dist = [nx * x + ny * y - offset for x, y in polygon]
    if all(d <= 0.0 for d in dist):  # wholly inside (a far neighbour): every vertex kept, none crossed
        return [(x, y) for x, y in polygon]
    (ax, ay), da = polygon[0], dist[0]
    for (bx, by), db in zip(polygon[1:] + polygon[:1], dist[1:] + dist[:1], strict=True):  # edge (a, b)
        if da <= 0.0:
            out.append((ax, ay))
        if (da < 0.0 < db) or (db < 0.0 < da):
            s = da / (da - db)
            out.append((ax + s * (bx - ax), ay + s * (by - ay)))
        ax, ay, da = bx, by, db
    return out


def ccw(polygon: Sequence[Sequence[float]]) -> list[Point]:
    """The polygon's vertices as float tuples in counter-clockwise order."""
    pts = [(float(x), float(y)) for x, y in polygon]
    area2 = sum(pts[k][0] * pts[k - 1][1] - pts[k - 1][0] * pts[k][1] for k in range(len(pts)))
    return pts if area2 <= 0.0 else pts[::-1]


def _ccw_of_bounds(bounds: Sequence[Sequence[float]]) -> list[Point]:
    """:func:`ccw` of Q, a fresh list. A scenario's bounds are one tuple of tuples, the same object every
    tick: its answer is kept, by identity (not by ==, which would take -0.0 for 0.0 or 1 for 1.0)."""
    return list(_ccw_entry(bounds)[1])


def _ccw_array_of_bounds(bounds: Sequence[Sequence[float]]) -> np.ndarray:
    """:func:`ccw` of Q as an (m, 2) array, for the compiled cell (kept as above; the kernel only reads it)."""
    return _ccw_entry(bounds)[2]


def _ccw_entry(bounds: Sequence[Sequence[float]]) -> tuple[Any, tuple[Point, ...], np.ndarray]:
    hit = _CCW_BY_ID.get(id(bounds))
    if hit is not None and hit[0] is bounds:
        return hit
    polygon = tuple(ccw(bounds))
    # Writeable (a read-only array is another numba type: a second compiled copy of the kernel).
    entry = (bounds, polygon, np.array(polygon, dtype=float).reshape(-1, 2))
    if type(bounds) is tuple and all(type(v) is tuple for v in bounds):  # immutable all through: keep it
        if len(_CCW_BY_ID) >= 64:
            _CCW_BY_ID.clear()
        _CCW_BY_ID[id(bounds)] = entry  # holding bounds keeps its id from being reused
    return entry


_CCW_BY_ID: dict[int, tuple[Any, tuple[Point, ...], np.ndarray]] = {}


def voronoi_polygon(
    p: Sequence[float], neighbors: Sequence[Sequence[float]], bounds: Sequence[Sequence[float]]
) -> list[Point]:
    """Q cut by the bisector half-planes ``||q - p|| <= ||q - p_j||`` of each neighbour (eq. 12 without the disc).

    Returns the convex cell polygon, counter-clockwise, in world coordinates (empty if nothing is left).
    """
    px, py = float(p[0]), float(p[1])
    polygon = _ccw_of_bounds(bounds)
    for nb in neighbors:
        jx, jy = float(nb[0]), float(nb[1])
        nx, ny = jx - px, jy - py
        if nx == 0.0 and ny == 0.0:
            continue  # a neighbour on top of us defines no bisector
        offset = nx * (px + jx) / 2.0 + ny * (py + jy) / 2.0
        polygon = clip_half_plane(polygon, (nx, ny), offset)
        if len(polygon) < 3:
            return []
    return polygon
