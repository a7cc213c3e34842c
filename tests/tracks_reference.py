"""An independent reference for the rows of tracked / estimated neighbours (docs/explanation/sensing.md, "The rows, robust over the disc").

Written from that page's formulas, not from ``swarm_runtime/control/robust_rows.py``; it shares no code with
it. Rows are ``G u >= b`` in numpy, per neighbour input ``(id, x, y, r, vx, vy, e)`` (body frame; ``e =
v_max, vx = vy = 0`` is the worst case, for which the neighbour term is ``v_max |grad h|``). The QP and the
relaxations are solved by ``cbf_reference`` (the exact enumeration and HiGHS).
"""

from __future__ import annotations

import math

import cbf_reference as ref
import numpy as np


def neighbour_rows(
    inp, p: ref.RefParams, *, range_row: bool = False, R: float = 6.0, gamma_r: float = 2.0
) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """The 3 (or 4) robust rows of one neighbour input and their kinds ('fov' / 'distance')."""
    _, x, y, r, vx, vy, e = (float(v) for v in inp)
    t = p.t
    k = math.hypot(t, 1.0)
    vm = p.v_max
    worst_input = e >= vm and vx == 0.0 and vy == 0.0
    rho = math.hypot(x, y)
    G, b, kinds = [], [], []
    for s in (1.0, -1.0):  # h1 = t x + y, h2 = t x - y
        h = t * x + s * y
        hmin = h - r * k
        n_worst = vm * k
        n_est = e * k - (t * vx + s * vy)
        n = n_worst if worst_input else min(n_worst, n_est)
        # The omega coefficient t y - s x over the disc: [c - r k, c + r k]; both ends as rows.
        for end in (-1.0, 1.0):
            G.append([-t, -s, t * y - s * x + end * r * k])
            b.append(-p.gamma_f * hmin**3 + n)
            kinds.append("fov")
    # h3: max over |p| in [lo, hi] of -gamma_S (|p|^2 - D^2) + 2 v_max |p|, plus 2 r v_max.
    lo, hi = max(rho - r, 0.0), rho + r
    grid = np.clip(np.array([lo, hi, vm / p.gamma_s]), lo, hi)
    f = -p.gamma_s * (grid**2 - p.safe_distance**2) + 2 * vm * grid
    G.append([-2 * x, -2 * y, 0.0])
    b.append(float(f.max()) + 2 * r * vm)
    kinds.append("distance")
    if range_row:
        n_worst = 2 * vm * hi
        n_est = 2 * e * hi + 2 * (x * vx + y * vy) + 2 * r * math.hypot(vx, vy)
        n = n_worst if worst_input else min(n_worst, n_est)
        G.append([2 * x, 2 * y, 0.0])
        b.append(-gamma_r * (R * R - hi * hi) + n + 2 * r * vm)
        kinds.append("fov")
    return np.array(G), np.array(b), kinds


def proximity_row(x: float, y: float, r: float, p: ref.RefParams) -> tuple[np.ndarray, float]:
    G, b, kinds = neighbour_rows((0, x, y, r, 0.0, 0.0, p.v_max), p)
    i = kinds.index("distance")
    return G[i], b[i]


def solve(inputs, proximity, u_des, p: ref.RefParams, relaxation: str, **range_kw):
    """The exact answer from the recorded inputs of the used neighbours and the proximity drones' rows
    ``(x, y, r)``: ``(u, status, slack_fov, slack_distance)``."""
    Gs, bs, kinds = [], [], []
    for inp in inputs:
        G, b, k = neighbour_rows(inp, p, **range_kw)
        Gs.append(G)
        bs.append(b)
        kinds += k
    for x, y, r in proximity:
        G, b = proximity_row(x, y, r, p)
        Gs.append(G[None])
        bs.append(np.array([b]))
        kinds.append("distance")
    G, b = ref.limit_rows(p)
    Gs.append(G)
    bs.append(b)
    kinds += ["limit"] * len(b)
    G, b, kind = np.vstack(Gs), np.concatenate(bs), np.array(kinds)
    u, feasible = ref.solve_qp(G, b, p.H, u_des)
    if feasible:
        return u, "optimal", 0.0, 0.0
    fov, dist, lim = kind == "fov", kind == "distance", kind == "limit"
    if relaxation == "uniform":
        df = dd = ref.least_loosening(G, b, fov | dist, lim)
    else:
        dd = ref.least_loosening(G, b, dist, lim)
        df = ref.least_loosening(G, b - dd * dist, fov, dist | lim)
    loose = b - (df + 1e-6) * fov - (dd + 1e-6) * dist
    u, feasible = ref.solve_qp(G, loose, p.H, u_des)
    return (u if feasible else None), "relaxed", df, dd
