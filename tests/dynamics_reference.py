"""An independent reference for the lag rows: the HOCBF condition evaluated by simulating the model.

Nothing here uses ``swarm_runtime.control``'s formulas. Given the true state (the neighbour's body-frame
position, the own measured twist, the neighbour's world velocity and acceleration) and a command u, the
lag model ``v_w' = (R(theta) u_xy - v_w) / tau``, ``theta' = omega``, ``omega' = (u_omega - omega) / tau`` is
integrated with RK4 a few microseconds either way, the neighbour moves with constant acceleration, the barrier
h is computed from the world positions, and ``psi = h_dot + alpha(h)`` and ``psi_dot`` by central finite
differences. The HOCBF condition is ``psi_dot + alpha_2(psi) >= 0``, ``alpha_2(psi) = (kappa / tau) psi`` for
``psi >= 0`` and ``psi / tau`` below.
"""

from __future__ import annotations

import math

#: Finite-difference step, s.
STEP = 2e-4


def barrier(kind: str, bx: float, by: float, tan_half: float, D: float, R: float) -> float:
    """h of the neighbour at body-frame (bx, by): "h1", "h2", "h3" or "h4" (eq. 3, the range row)."""
    if kind == "h1":
        return tan_half * bx + by
    if kind == "h2":
        return tan_half * bx - by
    if kind == "h3":
        return bx * bx + by * by - D * D
    return R * R - (bx * bx + by * by)


def alpha(kind: str, h: float, gamma_f: float, gamma_s: float, gamma_r: float) -> float:
    """The class-K function of each barrier (eq. 5; the range row's linear one)."""
    if kind in ("h1", "h2"):
        return gamma_f * h**3
    return (gamma_s if kind == "h3" else gamma_r) * h


def _own_state(s: float, twist, u, tau: float):
    """Own world position, heading at time s (from 0, theta 0), by RK4 on the lag model (substeps)."""
    vx0, vy0, w0 = twist
    state = [0.0, 0.0, 0.0, vx0, vy0, w0]  # x, y, theta, vwx, vwy, omega (theta(0) = 0: world = body)

    def f(st):
        x, y, th, vx, vy, w = st
        c, sn = math.cos(th), math.sin(th)
        tx, ty = c * u[0] - sn * u[1], sn * u[0] + c * u[1]
        return [vx, vy, w, (tx - vx) / tau, (ty - vy) / tau, (u[2] - w) / tau]

    n = 8
    h = s / n
    for _ in range(n):
        k1 = f(state)
        k2 = f([a + 0.5 * h * b for a, b in zip(state, k1, strict=True)])
        k3 = f([a + 0.5 * h * b for a, b in zip(state, k2, strict=True)])
        k4 = f([a + h * b for a, b in zip(state, k3, strict=True)])
        state = [
            a + h / 6 * (b1 + 2 * b2 + 2 * b3 + b4)
            for a, b1, b2, b3, b4 in zip(state, k1, k2, k3, k4, strict=True)
        ]
    return state[0], state[1], state[2]


def hocbf_value(kind, p, twist, u, vj, aj, tau, params, kappa: float = 1.0) -> float:
    """``psi_dot + (kappa / tau) psi`` at time 0 for the true neighbour position ``p`` (body frame at time 0, which is
    the world frame here), own twist, command u, neighbour world velocity ``vj`` and acceleration ``aj``.

    ``params``: (tan_half, D, R, gamma_f, gamma_s, gamma_r)."""
    t, D, R, gf, gs, gr = params

    def h_at(s):
        x, y, th = _own_state(s, twist, u, tau)
        jx = p[0] + vj[0] * s + 0.5 * aj[0] * s * s
        jy = p[1] + vj[1] * s + 0.5 * aj[1] * s * s
        dx, dy = jx - x, jy - y
        c, sn = math.cos(th), math.sin(th)
        return barrier(kind, c * dx + sn * dy, -sn * dx + c * dy, t, D, R)

    d = STEP
    hs = {k: h_at(k * d) for k in (-2, -1, 0, 1, 2)}

    def psi(k):
        return (hs[k + 1] - hs[k - 1]) / (2 * d) + alpha(kind, hs[k], gf, gs, gr)

    psi_dot = (psi(1) - psi(-1)) / (2 * d)
    value = psi(0)  # alpha_2: (kappa / tau) psi for psi >= 0, psi / tau below
    return psi_dot + (kappa if value >= 0.0 else 1.0) * value / tau
