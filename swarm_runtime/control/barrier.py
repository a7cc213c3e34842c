"""The CBF rows of the paper: eqs. (3), (5), (8)-(10) and (11)'s rows, the range row, and the own speed polygon.

Each equation is one function, written with plain arithmetic so that it takes a neighbour's coordinates as
floats (what :meth:`~swarm_runtime.control.cbf.FovCbf.solve` does, per neighbour, in scalar Python: faster
than numpy for a handful of neighbours) or as numpy arrays (what tests and tools do, many neighbours at
once): both paths go through the same expression. :func:`neighbor_rows` stacks them into arrays.
"""

from __future__ import annotations

import math

import numpy as np

from swarm_runtime.control.params import CbfParams

# x, y: a neighbour's position in the body frame (x forward, y left), m; floats or arrays of one shape.


def distance_barrier(x, y, safe_distance: float):
    """Eq. (3)'s distance barrier ``h3 = x^2 + y^2 - D^2``: ``h3 >= 0`` keeps the drone at least D away.

    Alone, it ranks the drones sensed by the proximity sensor (:meth:`~swarm_runtime.control.cbf.FovCbf.select_proximity`).
    """
    return x * x + y * y - safe_distance * safe_distance


def fov_barrier(x, y, tan_half: float, safe_distance: float) -> tuple:
    """Eq. (3): the barrier values ``(h1, h2, h3) = (t x + y, t x - y, x^2 + y^2 - D^2)``.

    ``h1 >= 0`` keeps the neighbour left of the right border of the field of view, ``h2 >= 0`` right of
    the left border, ``h3 >= 0`` at least D away (:func:`distance_barrier`). ``tan_half`` is
    ``t = tan(beta / 2)``.
    """
    return (tan_half * x + y, tan_half * x - y, distance_barrier(x, y, safe_distance))


def barrier_gradient_norms(x, y, tan_half: float) -> tuple:
    """``||grad h_k||`` with respect to the neighbour position: ``(sqrt(t^2+1), sqrt(t^2+1), 2 ||p||)``."""
    side = math.sqrt(tan_half * tan_half + 1.0)
    return (side, side, 2.0 * (x * x + y * y) ** 0.5)


def constraint_matrix(x, y, tan_half: float) -> tuple:
    """Eq. (10): the three rows of ``A_c``, with ``h_dot = A_c u + grad h . v_j`` and u = [vx, vy, omega].

    The relative position in the body frame evolves as ``p_dot = -[vx, vy] - omega J p + v_j`` with
    ``J p = (-y, x)`` (eqs. 7-8), which gives the rows ``(-t, -1, t y - x)``, ``(-t, 1, t y + x)``,
    ``(-2x, -2y, 0)``.
    """
    t = tan_half
    return ((-t, -1.0, t * y - x), (-t, 1.0, t * y + x), (-2.0 * x, -2.0 * y, 0.0))


def class_k(h: tuple, gamma_f: float, gamma_s: float) -> tuple:
    """Eq. (5): the extended class-K functions ``alpha = (gamma_F h1^3, gamma_F h2^3, gamma_S h3)``."""
    h1, h2, h3 = h
    return (gamma_f * h1 * h1 * h1, gamma_f * h2 * h2 * h2, gamma_s * h3)


def worst_case_neighbor_term(grad_norms: tuple, v_max: float) -> tuple:
    """Eqs. (8)-(9): the worst a neighbour moving at speed ``v_max`` can do to each ``h_k``.

    ``min over ||v_j|| <= v_max of grad h_k . v_j = -v_max ||grad h_k||`` (moving towards the nearest
    border), so each row's right-hand side grows by ``v_max ||grad h_k||``.
    """
    g1, g2, g3 = grad_norms
    return (v_max * g1, v_max * g2, v_max * g3)


def constraint_rhs(h: tuple, grad_norms: tuple, params: CbfParams) -> tuple:
    """Eq. (11)'s right-hand side: ``A_c u >= -alpha(h) + v_max ||grad h||``, one value per row."""
    a1, a2, a3 = class_k(h, params.gamma_f, params.gamma_s)
    w1, w2, w3 = worst_case_neighbor_term(grad_norms, params.v_max)
    return (w1 - a1, w2 - a2, w3 - a3)


def distance_row(x: float, y: float, params: CbfParams) -> tuple[tuple[float, float, float], float]:
    """Eqs. (3), (5) and (8)-(11) for the distance barrier h3 alone: ``(row, rhs)`` with ``row . u >= rhs``.

    The row of a drone sensed by the proximity sensor that is not in the QP as a FOV neighbour: the third
    row of eq. (10), ``(-2x, -2y, 0)``, and ``-gamma_S h3 + v_max ||grad h3||`` (the same worst-case term
    and gain as a FOV neighbour's distance row).
    """
    t = params.half_fov_tan
    h = fov_barrier(x, y, t, params.safe_distance)
    return constraint_matrix(x, y, t)[2], constraint_rhs(h, barrier_gradient_norms(x, y, t), params)[2]


def fov_margin(h: tuple, grad_norms: tuple):
    """A neighbour's margin: ``min_k h_k / ||grad h_k||``, its distance to the nearest border of the safe set.

    ``h`` and ``grad_norms`` hold three entries (eq. 3) or four (with the range row's h4,
    :func:`range_barrier` and :func:`range_gradient_norm`).
    """
    (h1, h2, h3), (g1, g2, g3) = h[:3], grad_norms[:3]
    if isinstance(h3, np.ndarray):
        margin = np.minimum(np.minimum(h1 / g1, h2 / g2), h3 / np.maximum(g3, 1e-12))
        return margin if len(h) == 3 else np.minimum(margin, h[3] / np.maximum(grad_norms[3], 1e-12))
    if len(h) == 3:
        return min(h1 / g1, h2 / g2, h3 / max(g3, 1e-12))
    return min(h1 / g1, h2 / g2, h3 / max(g3, 1e-12), h[3] / max(grad_norms[3], 1e-12))


# The range row (DESIGN.md "The QP, precisely"; not in the paper, whose rows guard only the sector and D):
# the camera sees a neighbour only within R = detection_range, so h4 = R^2 - ||p||^2 >= 0 keeps it in range.


def range_barrier(x, y, detection_range: float):
    """The range barrier ``h4 = R^2 - x^2 - y^2``: ``h4 >= 0`` keeps the neighbour within the camera's range R."""
    return detection_range * detection_range - (x * x + y * y)


def range_gradient_norm(x, y):
    """``||grad h4|| = 2 ||p||`` with respect to the neighbour position (``grad h4 = -2 p``)."""
    return 2.0 * (x * x + y * y) ** 0.5


def range_constraint_row(x, y) -> tuple:
    """The range row's ``A_c`` row: ``h4_dot = (2x, 2y, 0) . u + grad h4 . v_j``.

    With ``p_dot = -[vx, vy] - omega J p + v_j`` (eqs. 7-8), ``h4_dot = -2 p . p_dot = 2x vx + 2y vy - 2 p . v_j``:
    turning does not change the range (``p . J p = 0``), so the omega entry is 0.
    """
    return (2.0 * x, 2.0 * y, 0.0)


def range_rhs(h4, grad_norm, params: CbfParams):
    """The range row's right-hand side: ``(2x, 2y, 0) u >= -gamma_R h4 + v_max ||grad h4||``.

    Linear class-K ``alpha = gamma_R h4``, and the worst-case neighbour term of eqs. (8)-(9): a neighbour
    moving straight away at ``v_max`` takes ``v_max ||grad h4|| = 2 v_max ||p||`` from ``h4_dot``.
    """
    return params.v_max * grad_norm - params.gamma_r * h4


def range_row(x: float, y: float, params: CbfParams) -> tuple[tuple[float, float, float], float]:
    """The range row of one FOV neighbour: ``(row, rhs)`` with ``row . u >= rhs`` (R = ``params.detection_range``)."""
    h4 = range_barrier(x, y, params.detection_range)
    return range_constraint_row(x, y), range_rhs(h4, range_gradient_norm(x, y), params)


def speed_polygon(v_max: float, sides: int) -> tuple[np.ndarray, float]:
    """The planar speed limit as half-planes ``normals @ [vx, vy] <= offset``.

    A regular polygon with ``sides`` vertices on the circle of radius ``v_max``, one vertex on the body
    x axis; the edge between vertices k and k+1 has outward normal at angle ``(2k+1) pi / sides`` and lies
    ``v_max cos(pi / sides)`` from the origin.
    """
    angles = (2.0 * np.arange(sides) + 1.0) * math.pi / sides
    return np.column_stack((np.cos(angles), np.sin(angles))), v_max * math.cos(math.pi / sides)


def neighbor_rows(xs, ys, params: CbfParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The equations above for many neighbours at once, stacked.

    Parameters
    ----------
    xs, ys : (n,) array_like
        Body-frame neighbour positions, m.
    params : CbfParams

    Returns
    -------
    A : (n, r, 3) array
        Eq. (10) rows per neighbour; r = 4 with ``params.range_row`` (the range row last), else 3.
    b : (n, r) array
        Eq. (11) right-hand sides (and :func:`range_rhs`).
    h : (n, r) array
        Eq. (3) values (and :func:`range_barrier`).
    """
    xs, ys = np.asarray(xs, dtype=float), np.asarray(ys, dtype=float)
    t = params.half_fov_tan

    def stack(values: tuple) -> np.ndarray:
        return np.stack(np.broadcast_arrays(*values, xs), axis=-1)[..., :-1]

    h = fov_barrier(xs, ys, t, params.safe_distance)
    b = constraint_rhs(h, barrier_gradient_norms(xs, ys, t), params)
    rows = constraint_matrix(xs, ys, t)
    if params.range_row:
        h4 = range_barrier(xs, ys, params.detection_range)
        h, b = (*h, h4), (*b, range_rhs(h4, range_gradient_norm(xs, ys), params))
        rows = (*rows, range_constraint_row(xs, ys))
    A = np.stack([stack(row) for row in rows], axis=-2)
    return A, stack(b), stack(h)
