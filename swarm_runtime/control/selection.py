"""Which neighbours enter the FOV CBF's QP: the ``max_neighbors`` FOV neighbours of lowest margin, and the
``max_proximity`` closest sensed drones that did not enter as FOV neighbours (DESIGN.md "The QP, precisely").

Pure functions of the neighbours' positions (and, for inputs from tracks, their discs): the velocities never
decide who enters. :class:`~swarm_runtime.control.cbf.FovCbf` calls them with its parameters.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from swarm_runtime.control.barrier import (
    barrier_gradient_norms,
    distance_barrier,
    fov_barrier,
    fov_margin,
    range_barrier,
)
from swarm_runtime.control.robust_rows import NeighborInput, margin_over_disc

__all__ = ["rank_fov", "rank_proximity", "rank_robust", "rank_robust_proximity"]


def rank_fov(
    neighbors: Sequence[tuple[int, float, float]],
    tan_half: float,
    safe_distance: float,
    detection_range: float | None,
    max_neighbors: int,
) -> list[tuple]:
    """The at most ``max_neighbors`` neighbours of lowest margin (:func:`~swarm_runtime.control.barrier.fov_margin`).

    Parameters
    ----------
    neighbors : sequence of (id, x, y)
        Body-frame positions, m.
    tan_half : float
        ``t = tan(beta / 2)``.
    safe_distance : float
        D, m.
    detection_range : float or None
        R when the range row is on (h4 joins the margin), else None.
    max_neighbors : int

    Returns
    -------
    list of (margin, id, x, y, h, norms)
        Lowest margin first, ties broken by id; ``h`` the barrier values (eq. 3, and h4), ``norms`` their
        gradient norms.

    Raises
    ------
    ValueError
        If a neighbour has a non-finite position.
    """
    t, D, R = tan_half, safe_distance, detection_range
    scored = []
    for item in neighbors:
        j, x, y = int(item[0]), float(item[1]), float(item[2])
        if not (math.isfinite(x) and math.isfinite(y)):
            raise ValueError(f"neighbour {j} has a non-finite position")
        h = fov_barrier(x, y, t, D)
        norms = barrier_gradient_norms(x, y, t)
        if R is not None:  # the range row's h4 and ||grad h4|| (= ||grad h3||) join the margin
            h, norms = (*h, range_barrier(x, y, R)), (*norms, norms[2])
        scored.append((fov_margin(h, norms), j, x, y, h, norms))
    scored.sort(key=lambda s: (s[0], s[1]))
    return scored[:max_neighbors]


def rank_proximity(
    proximity: Sequence[tuple[int, float, float]],
    used: Sequence[int],
    safe_distance: float,
    max_proximity: int,
) -> list[tuple[float, int, float, float]]:
    """The at most ``max_proximity`` sensed drones not in ``used``, lowest h3 (closest) first, ties by id.

    Returns
    -------
    list of (h3, id, x, y)

    Raises
    ------
    ValueError
        If a sensed drone has a non-finite position.
    """
    taken = set(used)
    scored = []
    for item in proximity:
        j, x, y = int(item[0]), float(item[1]), float(item[2])
        if not (math.isfinite(x) and math.isfinite(y)):
            raise ValueError(f"sensed drone {j} has a non-finite position")
        if j not in taken:
            scored.append((distance_barrier(x, y, safe_distance), j, x, y))
    scored.sort(key=lambda s: (s[0], s[1]))
    return scored[:max_proximity]


def rank_robust(
    inputs: Sequence[NeighborInput],
    tan_half: float,
    safe_distance: float,
    detection_range: float | None,
    max_neighbors: int,
) -> list[tuple[float, NeighborInput]]:
    """The at most ``max_neighbors`` inputs of lowest margin over their discs
    (:func:`~swarm_runtime.control.robust_rows.margin_over_disc`; with the range row, h4 counts too), ties
    broken by id: ``[(margin, input), ...]``.

    Raises
    ------
    ValueError
        If an input has a non-finite position, radius, velocity or bound, or a negative radius or bound.
    """
    t, D, R = tan_half, safe_distance, detection_range
    scored = []
    for n in inputs:
        values = (n.x, n.y, n.r, n.vx, n.vy, 0.0 if n.e is None else n.e)
        if not all(math.isfinite(v) for v in values) or n.r < 0 or (n.e is not None and n.e < 0):
            raise ValueError(f"neighbour {n.id} has a non-finite or negative input")
        h = fov_barrier(n.x, n.y, t, D)
        norms = barrier_gradient_norms(n.x, n.y, t)
        margin = fov_margin(h, norms)
        if R is not None:
            h4 = R * R - (n.x * n.x + n.y * n.y)
            margin = min(margin, h4 / max(norms[2], 1e-12))
        scored.append((margin_over_disc(margin, n.r), n))
    scored.sort(key=lambda s: (s[0], s[1].id))
    return scored[:max_neighbors]


def rank_robust_proximity(
    proximity: Sequence[tuple[int, float, float, float]],
    used: Sequence[int],
    safe_distance: float,
    max_proximity: int,
) -> list[tuple[float, int, float, float, float]]:
    """The at most ``max_proximity`` sensed drones with discs, not in ``used``, lowest h3 over the disc
    first (ties by id): ``[(h3, id, x, y, r), ...]``.

    Raises
    ------
    ValueError
        If a sensed drone has a non-finite position or radius, or a negative radius.
    """
    D = safe_distance
    taken = set(used)
    ranked = []
    for item in proximity:
        j, x, y, r = int(item[0]), float(item[1]), float(item[2]), float(item[3])
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(r) and r >= 0):
            raise ValueError(f"sensed drone {j} has a non-finite position or radius")
        if j not in taken:
            lo = max((x * x + y * y) ** 0.5 - r, 0.0) if r else None
            h3 = distance_barrier(x, y, D) if lo is None else lo * lo - D * D
            ranked.append((h3, j, x, y, r))
    ranked.sort(key=lambda s: (s[0], s[1]))
    return ranked[:max_proximity]
