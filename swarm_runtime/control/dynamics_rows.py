"""The CBF rows when the drone does not fly its command at once: second-order (HOCBF) rows of the lag model.

The controller's model of its plant (``cbf.dynamics = "lag"``): the body-frame planar velocity ``v`` and the
yaw rate ``omega`` follow the command ``u = (u_xy, u_omega)`` with one time constant ``tau``
(``cbf.tau_v``): ``v' = (u_xy - v) / tau``, ``omega' = (u_omega - omega) / tau`` (the world-frame velocity
lags; in the body frame that is ``R^T a = (u_xy - v) / tau``). A neighbour moves at most at ``v_max`` and
accelerates at most at ``a_max`` (``cbf.accel_max``). The drone's measured twist ``(v, omega)`` is known.

For each barrier h of a neighbour (eq. 3 and the range row) the row keeps ``psi = h_dot + alpha(h) >= 0``,
with ``h_dot`` evaluated on the *measured* twist (the kinematic CBF condition at what the drone flies), by
the high-order CBF condition ``psi_dot + psi / tau >= 0`` (Xiao & Belta; the second class-K function is the
plant's own rate ``1 / tau``). ``psi_dot`` is linear in u through ``v'`` and ``omega'``; with the rate
``1 / tau`` the terms in the measured twist that multiply ``1 / tau`` cancel, and the row is

    A_c(p) u >= -alpha(h) - grad h . v_j - tau D,

eq. (11)'s row (the same ``A_c``, the same first-order neighbour term), its right-hand side raised by
``-tau D``, where ``D`` is the part of ``psi_dot`` that does not depend on u: the neighbour's acceleration,
the Coriolis and centripetal terms of the rotating body frame, and ``alpha'(h) h_dot``. Every function below
returns a lower bound ``M <= D`` over the neighbour's admissible velocity and acceleration and over the disc
``|p - p^| <= r`` of its position, so the row built with ``-tau M`` implies the HOCBF condition at the true
state. docs/explanation/dynamics-rows.md derives each bound. Notation as
:mod:`~swarm_runtime.control.robust_rows`: ``p^ = (x, y)``, ``t = tan(beta/2)``, ``k = sqrt(t^2 + 1)``; the
neighbour's velocity estimate ``v^ = (vx, vy)`` with bound ``e`` (``e = None``: the worst case).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from swarm_runtime.control.robust_rows import RowConstants, neighbor_term

__all__ = [
    "OwnTwist",
    "distance_drift_bound",
    "fov_drift_bound",
    "range_drift_bound",
    "second_order_rhs",
]


@dataclass(frozen=True)
class OwnTwist:
    """The drone's measured velocity, body frame: ``(vx, vy)`` m/s and the yaw rate ``omega`` rad/s."""

    vx: float
    vy: float
    omega: float


def second_order_rhs(
    rhs_kinematic: float,
    tau: float,
    drift_bound: float,
    kappa: float = 1.0,
    own_rate: float = 0.0,
    own_spread: float = 0.0,
) -> float:
    """The HOCBF row's right-hand side: ``b = b_kin - (kappa - 1) max(L^ - S - b_kin, 0) - tau M``.

    ``psi = h_dot(v, omega, v_j) + alpha(h) = A_c (v, omega) + grad h . v_j + alpha(h)``; the row is
    ``psi_dot + alpha_2(psi) >= 0`` with the extended class-K ``alpha_2(psi) = (kappa / tau) psi`` for
    ``psi >= 0`` and ``psi / tau`` below (kappa >= 1: the rows recover a violated psi at the plant's own
    rate, and use the slack of a satisfied one faster). With ``v' = (u_xy - v) / tau``,
    ``omega' = (u_omega - omega) / tau``, times tau: ``A_c u >= L - tau alpha_2(psi) - tau D`` with
    ``L = A_c (v, omega)``. ``psi >= L - b_kin`` (``b_kin`` bounds ``-alpha(h) - grad h . v_j``: the kinematic
    row's right-hand side, worst-case or estimated, over the disc), and ``L - tau alpha_2(L - b_kin) = b_kin
    - (kappa - 1) max(L - b_kin, 0)`` does not increase with L, so over the disc (``|L - L^| <= S``, ``L^``
    the own term at the disc's centre) its largest value is at ``L^ - S``. ``M <= D``. With ``kappa = 1``
    the measured twist cancels: ``b = b_kin - tau M``.
    """
    slack = own_rate - own_spread - rhs_kinematic
    if kappa == 1.0 or slack <= 0.0:
        return rhs_kinematic - tau * drift_bound
    return rhs_kinematic - (kappa - 1.0) * slack - tau * drift_bound


def fov_drift_bound(
    x: float,
    y: float,
    r: float,
    side: int,
    c: RowConstants,
    own: OwnTwist,
    vx: float = 0.0,
    vy: float = 0.0,
    e: float | None = None,
) -> float:
    """``M_s <= D_s`` for the FOV barrier ``h_s = t x + s y`` (s = side: h1 +1, h2 -1).

    With ``g = (t, s)`` (= grad h_s), ``c_s(p) = t y - s x`` (the omega coefficient of eq. 10),
    ``grad c_s = (-s, t)``, the relative velocity ``w = v_j - v`` (body frame) and
    ``h_dot = g . w + omega c_s``, the second derivative is
    ``h_ddot = g . (a_j - a) + omega' c_s + 2 omega grad c_s . w - omega^2 h_s`` (the body frame turns), so

        D_s = g . a_j + 2 omega grad c_s . w - omega^2 h_s + alpha'(h_s) h_dot,  alpha' = 3 gamma_F h^2 >= 0.

    Bounds: ``g . a_j >= -k a_max``; ``2 omega grad c_s . v_j >= -N(2 omega grad c_s)`` (the neighbour term
    of :func:`~swarm_runtime.control.robust_rows.neighbor_term`); over the disc ``h_s <= h^ + r k`` and
    ``omega c_s >= omega c^ - |omega| r k``; ``h_dot >= hd = -g . v - N(g) + omega c^ - |omega| r k``, and
    ``alpha'(h) h_dot >= 3 gamma_F q hd`` with q the least (hd >= 0) or largest (hd < 0) h^2 on
    ``[h^ - r k, h^ + r k]``.
    """
    t, k, a = c.t, c.k, c.accel_max
    s = float(side)
    w = own.omega
    h = t * x + s * y
    cs = t * y - s * x
    # g . a_j
    term_accel = -k * a
    # 2 omega grad c_s . (v_j - v), grad c_s = (-s, t)
    gc_v = -s * own.vx + t * own.vy
    gc_vhat = -s * vx + t * vy
    term_coriolis = -2.0 * w * gc_v - neighbor_term(2.0 * w * gc_vhat, 2.0 * abs(w) * k, c.v_max, e)
    # -omega^2 h over the disc
    term_centripetal = -w * w * (h + r * k)
    # alpha'(h) h_dot
    spread = r * k
    hd = -(t * own.vx + s * own.vy) - neighbor_term(t * vx + s * vy, k, c.v_max, e) + w * cs - abs(w) * spread
    lo, hi = h - spread, h + spread
    q = _least_square(lo, hi) if hd >= 0.0 else max(lo * lo, hi * hi)
    term_alpha = 3.0 * c.gamma_f * q * hd
    return term_accel + term_coriolis + term_centripetal + term_alpha


def distance_drift_bound(x: float, y: float, r: float, c: RowConstants, own: OwnTwist) -> float:
    """``M_3 <= D_3`` for the distance barrier ``h3 = |p|^2 - D^2``, the worst case always.

    ``h3_dot = 2 p . w`` (turning does not change the distance) and ``h3_ddot = 2 |w|^2 + 2 p . (a_j - a)``,
    so ``D_3 = 2 |w|^2 + 2 p . a_j + gamma_S h3_dot``. Bounds: ``2 |w|^2 >= 0``; ``2 p . a_j >= -2 a_max
    |p|``; ``gamma_S 2 p . (v_j - v) >= gamma_S (-2 p^ . v - 2 r |v| - 2 v_max |p|)``, with
    ``|p| <= |p^| + r`` over the disc.
    """
    hi = math.hypot(x, y) + r
    speed = math.hypot(own.vx, own.vy)
    toward = 2.0 * (x * own.vx + y * own.vy) + 2.0 * r * speed
    return -2.0 * c.accel_max * hi + c.gamma_s * (-toward - 2.0 * c.v_max * hi)


def range_drift_bound(
    x: float,
    y: float,
    r: float,
    c: RowConstants,
    own: OwnTwist,
    vx: float = 0.0,
    vy: float = 0.0,
    e: float | None = None,
) -> float:
    """``M_4 <= D_4`` for the range barrier ``h4 = R^2 - |p|^2``.

    ``h4_dot = -2 p . w`` and ``h4_ddot = -2 |w|^2 - 2 p . (a_j - a)``, so
    ``D_4 = -2 |w|^2 - 2 p . a_j + gamma_R h4_dot``. Bounds: ``|w| <= |v| + min(v_max, |v^| + e)``;
    ``-2 p . a_j >= -2 a_max |p|``; ``gamma_R (2 p . v - 2 p . v_j)`` with ``2 p . v >= 2 p^ . v - 2 r |v|``
    and ``2 p . v_j <= min(2 v_max hi, 2 e hi + 2 p^ . v^ + 2 r |v^|)`` (hi = ``|p^| + r``; the range row's
    neighbour term, :func:`~swarm_runtime.control.robust_rows.range_row`).
    """
    hi = math.hypot(x, y) + r
    speed = math.hypot(own.vx, own.vy)
    neighbor_speed = c.v_max if e is None else min(c.v_max, math.hypot(vx, vy) + e)
    rel = speed + neighbor_speed
    away = 2.0 * c.v_max * hi
    if e is not None:
        estimated = 2.0 * e * hi + 2.0 * (x * vx + y * vy) + 2.0 * r * math.hypot(vx, vy)
        away = estimated if estimated < away else away
    own_term = 2.0 * (x * own.vx + y * own.vy) - 2.0 * r * speed
    return -2.0 * rel * rel - 2.0 * c.accel_max * hi + c.gamma_r * (own_term - away)


def _least_square(lo: float, hi: float) -> float:
    """The least ``h^2`` over ``[lo, hi]``."""
    return 0.0 if lo <= 0.0 <= hi else min(lo * lo, hi * hi)
