"""The CBF rows of one neighbour made robust over a disc of positions, with an optional velocity estimate.

A neighbour enters the QP as a :class:`NeighborInput`: a body-frame position ``p^ = (x, y)`` with an
uncertainty radius ``r`` (the true position lies somewhere in the disc ``|p - p^| <= r``: a track's age, a
measurement's error bound, see :mod:`swarm_runtime.control.tracking`), and a velocity estimate ``v^``
(body frame) with an error bound ``e`` (the true velocity ``v_j`` satisfies ``|v_j - v^| <= e``, see
:mod:`swarm_runtime.control.estimator`); ``v^ = 0, e = v_max`` is the paper's worst case. Every neighbour
also obeys ``|v_j| <= v_max``.

Each function below builds one row ``a . u >= b`` (u = (vx, vy, omega)) such that, for *every* position
p in the disc and every admissible ``v_j``, the row implies the paper's CBF condition at the true state,
``h_dot(p, u, v_j) >= -alpha(h(p))``, for every u within the own limits (the speed polygon, inscribed in
the disc ``|(vx, vy)| <= v_max``, and ``|omega| <= omega_max``). The derivations (docs/explanation/sensing.md,
"The rows, robust over the disc", has them in full):

- Relative kinematics (eqs. 7-8): ``p_dot = -(vx, vy) + omega (y, -x) + v_j``, so
  ``h_dot = A_c(p) u + grad h(p) . v_j`` with ``A_c`` the rows of eq. (10) (and the range row).
- The neighbour term: over the admissible set, ``min grad h . v_j >= max(-v_max |g|, g . v^ - e |g|)``
  (each of the two discs contains ``v_j``; the minimum over their intersection is at least the larger of
  the two minima). The right-hand side carries ``N = min(v_max |g|, e |g| - g . v^)``.
- Over the disc, every p-dependent quantity is bounded: ``-alpha(h(p))`` by its value at the disc's
  smallest h, the omega coefficient ``c(p)`` (an affine function of p with gradient norm k) by the two
  ends of its interval ``c(p^) -/+ r k`` (two rows, exact), the ``(vx, vy)``
  coefficients of h3 and h4 (``-/+ 2p``) by ``2 (p - p^) . v >= -2 r |v| >= -2 r v_max``, and the norms
  ``2 |p|`` by their value at ``|p^| + r`` (or, jointly with ``-alpha``, exactly, for h3).

With ``r = 0`` and the worst case (``v^ = 0, e = v_max``) each row is the paper's bit for bit: the same
expressions in the same order (:mod:`swarm_runtime.control.barrier`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = [
    "NeighborInput",
    "RowConstants",
    "distance_row",
    "fov_side_rows",
    "margin_over_disc",
    "neighbor_term",
    "range_row",
]


@dataclass(frozen=True)
class NeighborInput:
    """What one FOV neighbour's rows are built from (the cmd's ``qp.inputs`` entry, DESIGN.md).

    Attributes
    ----------
    id : int
        The neighbour's id.
    x, y : float
        Body-frame position that enters the rows (the disc's centre), m.
    r : float
        Uncertainty radius around it, m (0: an exact, fresh detection).
    vx, vy : float
        Velocity estimate in the body frame, m/s (0, 0 for the worst case).
    e : float
        Bound on the estimate's error, m/s (``v_max`` for the worst case).
    """

    id: int
    x: float
    y: float
    r: float = 0.0
    vx: float = 0.0
    vy: float = 0.0
    e: float | None = None  # None: the worst case (reported as v_max)

    def as_list(self, v_max: float) -> list:
        """``[id, x, y, r, vx, vy, e]`` as the cmd carries it (``e = v_max`` for the worst case)."""
        e = v_max if self.e is None else self.e
        return [self.id, self.x, self.y, self.r, self.vx, self.vy, e]


@dataclass(frozen=True)
class RowConstants:
    """The parameters the rows read, computed once per controller (the tangent and norms are not free).

    Build with :meth:`of`. ``k = sqrt(t^2 + 1)`` is ``||grad h1|| = ||grad h2||`` and the gradient norm of
    both omega coefficients ``t y -/+ x``.
    """

    t: float
    k: float
    safe_distance: float
    gamma_f: float
    gamma_s: float
    v_max: float
    omega_max: float
    gamma_r: float = 2.0
    detection_range: float = 6.0
    tau_v: float = 0.3
    accel_max: float = 1.0
    lag_gain: float = 3.0

    @classmethod
    def of(cls, params) -> RowConstants:
        """From a :class:`~swarm_runtime.control.cbf.CbfParams` (range fields default when it lacks them)."""
        t = params.half_fov_tan
        return cls(
            t=t,
            k=math.sqrt(t * t + 1.0),
            safe_distance=params.safe_distance,
            gamma_f=params.gamma_f,
            gamma_s=params.gamma_s,
            v_max=params.v_max,
            omega_max=params.omega_max,
            gamma_r=getattr(params, "gamma_r", 2.0),
            detection_range=getattr(params, "detection_range", 6.0),
            tau_v=getattr(params, "tau_v", 0.3),
            accel_max=getattr(params, "accel_max", 1.0),
            lag_gain=getattr(params, "lag_gain", 3.0),
        )


def neighbor_term(grad_dot_v: float, grad_norm: float, v_max: float, e: float | None) -> float:
    """``N >= -min grad h . v_j``: what a neighbour's motion can take from ``h_dot``, added to the rhs.

    Worst case (``e is None``): ``v_max |g|`` (eqs. 8-9). Estimated (``|v_j - v^| <= e``, ``|v_j| <= v_max``):
    ``min(v_max |g|, e |g| - g . v^)``, both being valid lower bounds of ``-grad h . v_j`` over a set that
    contains ``v_j``.

    Parameters
    ----------
    grad_dot_v : float
        ``grad h . v^`` (0 for the worst case).
    grad_norm : float
        ``|grad h|``.
    v_max : float
        The neighbours' speed bound.
    e : float or None
        The estimate's error bound; None for the worst case.
    """
    worst = v_max * grad_norm
    if e is None:
        return worst
    estimated = e * grad_norm - grad_dot_v
    return estimated if estimated < worst else worst


def fov_side_rows(
    x: float, y: float, r: float, side: int, c: RowConstants, vx: float = 0.0, vy: float = 0.0, e=None
) -> tuple[tuple[float, float, float], tuple[float, float, float], float]:
    """A FOV barrier, h1 (``side = +1``) or h2 (``side = -1``), robust over the disc: two rows, one rhs.

    ``h = t x + s y`` (s = side), ``grad h = (t, s)``, ``|grad h| = k = sqrt(t^2 + 1)``; eq. (10)'s row
    ``(-t, -s, t y - s x)``. Over the disc ``|p - p^| <= r``:

    - ``min h = h(p^) - r k`` (h is affine with gradient norm k), and ``alpha = gamma_F h^3`` increases,
      so ``-alpha(h(p)) <= -gamma_F (h(p^) - r k)^3``;
    - the omega coefficient ``c(p) = t y - s x`` has gradient ``(-s, t)``, norm k: ``c(p)`` ranges over
      ``[c(p^) - r k, c(p^) + r k]``, and ``c omega`` is linear in c, so ``(-t, -s, c) u >= b`` holds for
      every c of the interval iff it holds at both ends: the two rows ``(-t, -s, c(p^) -/+ r k)``. That is
      exact (``min_c c omega = c(p^) omega - r k |omega|``, as two linear rows) and costs nothing while
      omega = 0; bounding ``|omega| <= omega_max`` instead, in one row ``(-t, -s, c(p^)) u >= b + r k
      omega_max``, would ask ``r k omega_max`` (1.55 m/s per metre of radius with the paper's gains) of every
      command, turning or not;
    - the neighbour term does not depend on p (the gradient is constant): ``N = min(v_max k, e k - (t vx^ +
      s vy^))``.

    So ``(-t, -s, c(p^) -/+ r k) u >= -gamma_F (h(p^) - r k)^3 + N`` implies ``h_dot >= -alpha(h)`` at every
    p of the disc for every admissible ``v_j``. With ``r = 0`` both rows are eq. (11)'s, the same expressions.

    Returns
    -------
    (row_minus, row_plus, rhs)
        The rows with the omega coefficient ``c(p^) - r k`` and ``c(p^) + r k``, and their right-hand side.
    """
    t, k = c.t, c.k
    s = float(side)
    h = t * x + s * y
    h_min = h - r * k
    alpha = c.gamma_f * h_min * h_min * h_min
    term = neighbor_term(t * vx + s * vy, k, c.v_max, e)
    # t y - x for h1 and t y + x for h2, exactly eq. (10)'s expressions.
    omega = t * y - x if side > 0 else t * y + x
    b = -1.0 if side > 0 else 1.0
    if not r:
        row = (-t, b, omega)
        return row, row, term - alpha
    spread = r * k
    return (-t, b, omega - spread), (-t, b, omega + spread), term - alpha


def distance_row(x: float, y: float, r: float, c: RowConstants) -> tuple[tuple[float, float, float], float]:
    """The distance row (h3) robust over the disc, with the worst-case neighbour term: ``(row, rhs)``.

    ``h3 = |p|^2 - D^2``, ``grad h3 = 2p``, row ``(-2x, -2y, 0)``. The row keeps the worst case always
    (safety never rests on an estimate). For the true ``p = p^ + d``, ``|d| <= r``, the condition is
    ``-2 p . v >= f(|p|)`` with ``f(rho) = -gamma_S (rho^2 - D^2) + 2 v_max rho`` (v = (vx, vy)):

    - left: ``-2 p . v = -2 p^ . v - 2 d . v >= -2 p^ . v - 2 r v_max`` (``|v| <= v_max`` inside the
      speed polygon);
    - right: ``|p|`` ranges over ``[lo, hi] = [max(|p^| - r, 0), |p^| + r]``, and f is a concave parabola
      with its top at ``v_max / gamma_S``: its maximum over the interval is at that point clamped to it.

    So ``(-2x, -2y, 0) u >= max_{[lo, hi]} f + 2 r v_max``. With ``r = 0`` this is eq. (11)'s third row,
    the same expression.
    """
    D = c.safe_distance
    row = (-2.0 * x, -2.0 * y, 0.0)
    if not r:
        h3 = x * x + y * y - D * D
        return row, c.v_max * (2.0 * (x * x + y * y) ** 0.5) - c.gamma_s * h3
    rho = (x * x + y * y) ** 0.5
    lo, hi = max(rho - r, 0.0), rho + r
    top = min(max(c.v_max / c.gamma_s, lo), hi)
    f = -c.gamma_s * (top * top - D * D) + 2.0 * c.v_max * top
    return row, f + 2.0 * r * c.v_max


def range_row(
    x: float, y: float, r: float, c: RowConstants, vx: float = 0.0, vy: float = 0.0, e=None
) -> tuple[tuple[float, float, float], float]:
    """The range row (h4 = R^2 - |p|^2) robust over the disc, worst-case or estimated: ``(row, rhs)``.

    ``grad h4 = -2p``, ``|grad h4| = 2 |p|``, row ``(2x, 2y, 0)`` (turning does not change the range), class-K
    ``gamma_R h4``. For ``p = p^ + d``, ``|d| <= r``, ``hi = |p^| + r``:

    - left: ``2 p . v >= 2 p^ . v - 2 r v_max``;
    - ``-gamma_R h4(p) = -gamma_R (R^2 - |p|^2) <= -gamma_R (R^2 - hi^2)``;
    - worst case: ``v_max |grad h4| = 2 v_max |p| <= 2 v_max hi``;
    - estimated: ``e |grad h4| - grad h4 . v^ = 2 e |p| + 2 p . v^ <= 2 e hi + 2 p^ . v^ + 2 r |v^|``;
      the smaller of the two bounds is used (:func:`neighbor_term`).

    So ``(2x, 2y, 0) u >= -gamma_R (R^2 - hi^2) + N(hi) + 2 r v_max``. With ``r = 0`` and the worst case
    it is DESIGN.md's range row, the same expression.
    """
    R = c.detection_range
    row = (2.0 * x, 2.0 * y, 0.0)
    if not r:
        h4 = R * R - (x * x + y * y)
        norm = 2.0 * (x * x + y * y) ** 0.5
        if e is None:
            return row, c.v_max * norm - c.gamma_r * h4
        return row, neighbor_term(-2.0 * (x * vx + y * vy), norm, c.v_max, e) - c.gamma_r * h4
    hi = (x * x + y * y) ** 0.5 + r
    h4_min = R * R - hi * hi
    worst = 2.0 * c.v_max * hi
    term = worst
    if e is not None:
        estimated = 2.0 * e * hi + 2.0 * (x * vx + y * vy) + 2.0 * r * math.hypot(vx, vy)
        term = estimated if estimated < worst else worst
    return row, term - c.gamma_r * h4_min + 2.0 * r * c.v_max


def margin_over_disc(margin_at_centre: float, r: float) -> float:
    """A neighbour's selection margin over its disc: the margin at the centre less r.

    For h1, h2 (and h3, h4 to first order) ``h_k / |grad h_k|`` is the signed distance to the border of
    the safe set, so the disc's worst point is r closer. The neighbours of lowest margin enter the QP.
    """
    return margin_at_centre - r if r else margin_at_centre
