"""An independent, exact reference for the FOV CBF QP (DESIGN.md "The QP, precisely").

Written from the design text, not from ``swarm_runtime/control/cbf.py``: it shares no code with it. The QP has
three decision variables ``u = (vx, vy, omega)``, so its exact optimum can be found by brute force: every
row is written as ``g . u >= b``; for every linearly independent set of at most three rows the equality
constrained KKT system is solved; the candidates that are primal feasible and whose multipliers are
nonnegative are KKT points of a strictly convex QP, i.e. *the* optimum. (If the optimum has more than
three active rows, Caratheodory's theorem for cones still gives a linearly independent subset of at most
three of them that carries the KKT conditions, so the enumeration is complete.) No candidate means the
hard QP is infeasible.

Everything here is plain numpy and vectorised over the candidate active sets. The relaxations' least
loosenings are LPs, solved here with scipy's HiGHS (an independent LP solver).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class RefParams:
    """The QP's parameters, mirrored independently of ``CbfParams``."""

    beta_deg: float = 100.0
    safe_distance: float = 0.5
    v_max: float = 0.1
    omega_max: float = 1.0
    gamma_f: float = 1.0
    gamma_s: float = 2.0
    max_neighbors: int = 5
    H: tuple[float, float, float] = (1.0, 1.0, 0.05)
    sides: int = 8
    max_proximity: int = 5
    range_row: bool = False
    gamma_r: float = 2.0
    detection_range: float = 6.0

    @property
    def t(self) -> float:
        return math.tan(math.radians(self.beta_deg) / 2.0)


def ref_params(p: Any, *, with_range: bool = False) -> RefParams:
    """The reference's parameters of a ``CbfParams`` (read field by field: nothing of ``swarm_runtime`` is
    imported here): the paper's fields, and with ``with_range`` the range row's (``range_row``, ``gamma_r``,
    ``detection_range``) too; without it they keep this module's defaults (no range row)."""
    fields = dict(
        beta_deg=p.beta_deg,
        safe_distance=p.safe_distance,
        v_max=p.v_max,
        omega_max=p.omega_max,
        gamma_f=p.gamma_f,
        gamma_s=p.gamma_s,
        max_neighbors=p.max_neighbors,
        H=tuple(p.H),
        sides=p.speed_polygon_sides,
        max_proximity=p.max_proximity,
    )
    if with_range:
        fields.update(range_row=p.range_row, gamma_r=p.gamma_r, detection_range=p.detection_range)
    return RefParams(**fields)


def barrier(x: float, y: float, p: RefParams) -> tuple[float, ...]:
    """Eq. (3), and with the range row ``h4 = R^2 - x^2 - y^2`` (DESIGN.md)."""
    t = p.t
    h = (t * x + y, t * x - y, x * x + y * y - p.safe_distance**2)
    return (*h, p.detection_range**2 - x * x - y * y) if p.range_row else h


def barrier_grad(x: float, y: float, p: RefParams) -> np.ndarray:
    """d h_k / d p (rows), p the neighbour's body-frame position."""
    t = p.t
    rows = [[t, 1.0], [t, -1.0], [2.0 * x, 2.0 * y]]
    return np.array(rows + [[-2.0 * x, -2.0 * y]] if p.range_row else rows)


def margin(x: float, y: float, p: RefParams) -> float:
    """min_k h_k / ||grad h_k|| (k = 1..4 with the range row)."""
    h = barrier(x, y, p)
    side = math.sqrt(p.t**2 + 1.0)
    r = math.hypot(x, y)
    m3 = h[2] / (2.0 * r) if r > 0 else -math.inf
    if p.range_row:
        return min(h[0] / side, h[1] / side, m3, h[3] / (2.0 * r) if r > 0 else math.inf)
    return min(h[0] / side, h[1] / side, m3)


def select(neighbors: Sequence[tuple[int, float, float]], p: RefParams) -> list[tuple[int, float, float]]:
    """The at most ``max_neighbors`` neighbours of lowest margin, lowest first (ties: by id)."""
    ranked = sorted(neighbors, key=lambda n: (margin(n[1], n[2], p), n[0]))
    return ranked[: p.max_neighbors]


def cbf_rows(x: float, y: float, p: RefParams) -> tuple[np.ndarray, np.ndarray]:
    """The three rows ``G u >= b`` of one neighbour (four with the range row), derived by hand.

    Relative kinematics in the body frame: ``p_dot = -(vx, vy) + omega (y, -x) + v_j``. Then
    ``d/dt (t x + y) = -t vx - vy + omega (t y - x)``, ``d/dt (t x - y) = -t vx + vy + omega (t y + x)``,
    ``d/dt (x^2 + y^2 - D^2) = -2 x vx - 2 y vy``, each plus ``grad h_k . v_j`` whose worst case is
    ``-v_max ||grad h_k||``. The condition ``h_dot >= -alpha(h)`` for the worst neighbour becomes
    ``G u >= -alpha + v_max ||grad h_k||``.

    The range row: ``d/dt (R^2 - x^2 - y^2) = -2 x x_dot - 2 y y_dot = 2 x vx + 2 y vy`` (the omega terms
    cancel: ``-2x omega y + 2y omega x``), plus ``-2 p . v_j`` whose worst case is ``-2 v_max ||p||``;
    class-K ``gamma_R h4``.
    """
    t = p.t
    rows = [
        [-t, -1.0, t * y - x],
        [-t, 1.0, t * y + x],
        [-2.0 * x, -2.0 * y, 0.0],
    ]
    h = barrier(x, y, p)
    alpha = [p.gamma_f * h[0] ** 3, p.gamma_f * h[1] ** 3, p.gamma_s * h[2]]
    gnorm = [math.sqrt(t * t + 1.0), math.sqrt(t * t + 1.0), 2.0 * math.hypot(x, y)]
    if p.range_row:
        rows.append([2.0 * x, 2.0 * y, 0.0])
        alpha.append(p.gamma_r * h[3])
        gnorm.append(2.0 * math.hypot(x, y))
    return np.array(rows), -np.array(alpha) + p.v_max * np.array(gnorm)


def limit_rows(p: RefParams) -> tuple[np.ndarray, np.ndarray]:
    """Speed polygon (``sides`` sides inscribed in the disc ``v_max``, a vertex on +x) and ``|omega|``."""
    rows, rhs = [], []
    n = p.sides
    verts = [
        (p.v_max * math.cos(2 * math.pi * k / n), p.v_max * math.sin(2 * math.pi * k / n)) for k in range(n)
    ]
    for k in range(n):
        (ax, ay), (bx, by) = verts[k], verts[(k + 1) % n]
        # Interior is to the left of the counter-clockwise edge a -> b: cross(b - a, u - a) >= 0.
        ex, ey = bx - ax, by - ay
        rows.append([-ey, ex, 0.0])
        rhs.append(-ey * ax + ex * ay)
    rows.append([0.0, 0.0, 1.0])
    rhs.append(-p.omega_max)
    rows.append([0.0, 0.0, -1.0])
    rhs.append(-p.omega_max)
    return np.array(rows), np.array(rhs)


def all_rows(selected: Sequence[tuple[int, float, float]], p: RefParams) -> tuple[np.ndarray, np.ndarray]:
    """Every row of the hard QP: three per selected neighbour, then the speed limits."""
    Gs, bs = [], []
    for _, x, y in selected:
        G, b = cbf_rows(x, y, p)
        Gs.append(G)
        bs.append(b)
    G, b = limit_rows(p)
    Gs.append(G)
    bs.append(b)
    return np.vstack(Gs), np.concatenate(bs)


def solve_qp(
    G: np.ndarray,
    b: np.ndarray,
    H: Sequence[float],
    u_star: Sequence[float],
    feas_tol: float = 1e-9,
    dual_tol: float = 1e-9,
) -> tuple[np.ndarray | None, bool]:
    """Exact ``argmin (u - u*)' diag(H) (u - u*)  s.t.  G u >= b`` by active-set enumeration.

    Returns
    -------
    (u, feasible)
        ``u`` is None when no KKT point exists (the QP is infeasible).
    """
    Hd = np.asarray(H, dtype=float)
    Hinv = 1.0 / Hd
    us = np.asarray(u_star, dtype=float)
    norms = np.linalg.norm(G, axis=1)
    keep = norms > 0
    Gn = G[keep] / norms[keep, None]
    bn = b[keep] / norms[keep]
    m = Gn.shape[0]
    # Unconstrained candidate.
    candidates = [us[None, :]]
    for k in (1, 2, 3):
        if k > m:
            break
        S = np.array(list(itertools.combinations(range(m), k)))
        GS = Gn[S]  # (N, k, 3)
        bS = bn[S]  # (N, k)
        M = np.einsum("nij,j,nlj->nil", GS, Hinv, GS)  # (N, k, k) = G Hinv G'
        det = np.linalg.det(M)
        ok = np.abs(det) > 1e-10
        if not ok.any():
            continue
        GS, bS, M = GS[ok], bS[ok], M[ok]
        r = bS - GS @ us  # (N, k)
        mu = np.linalg.solve(M, r[..., None])[..., 0]  # (N, k)
        dual_ok = np.all(mu >= -dual_tol, axis=1)
        if not dual_ok.any():
            continue
        GS, mu = GS[dual_ok], mu[dual_ok]
        u = us + np.einsum("nkj,nk->nj", GS, mu) * Hinv  # u = u* + Hinv G' mu
        candidates.append(u)
    U = np.vstack(candidates)
    slack = U @ Gn.T - bn  # (N, m)
    feasible = np.all(slack >= -feas_tol * (1.0 + np.abs(bn)), axis=1)
    if not feasible.any():
        return None, False
    U = U[feasible]
    cost = np.einsum("nj,j,nj->n", U - us, Hd, U - us)
    return U[int(np.argmin(cost))], True


def reference_solve(
    neighbors: Sequence[tuple[int, float, float]], u_des: Sequence[float], p: RefParams
) -> tuple[np.ndarray | None, bool, list[int]]:
    """The exact answer of the FOV CBF QP.

    Returns
    -------
    (u, feasible, used_ids)
    """
    sel = select(neighbors, p)
    G, b = all_rows(sel, p)
    u, feasible = solve_qp(G, b, p.H, u_des)
    return u, feasible, [n[0] for n in sel]


def max_violation(u: Sequence[float], neighbors, p: RefParams, speed_only: bool = False) -> float:
    """Largest violation ``max(b - G u, 0)`` of the hard QP's rows at ``u`` (rows scaled to unit norm)."""
    sel = [] if speed_only else select(neighbors, p)
    G, b = all_rows(sel, p)
    norms = np.linalg.norm(G, axis=1)
    keep = norms > 0
    viol = (b[keep] - G[keep] @ np.asarray(u, dtype=float)) / norms[keep]
    return float(max(0.0, viol.max()))


# ----------------------------------------------------------------- proximity rows and the two relaxations


def select_proximity(
    proximity: Sequence[tuple[int, float, float]], used_ids: Sequence[int], p: RefParams
) -> list[tuple[int, float, float]]:
    """DESIGN.md "Distance rows for every sensed drone": the sensed drones not among the FOV neighbours
    in the QP, closest (lowest h3) first, ties by id, at most ``max_proximity``."""
    rest = [n for n in proximity if n[0] not in set(used_ids)]
    ranked = sorted(rest, key=lambda n: (n[1] ** 2 + n[2] ** 2 - p.safe_distance**2, n[0]))
    return ranked[: p.max_proximity]


@dataclass(frozen=True)
class ContractRows:
    """Every row ``G u >= b`` of the hard QP, with its sort: ``fov`` (the visibility rows h1, h2, and h4
    with the range row), ``distance`` (h3 of a FOV neighbour or of a sensed drone), ``limit`` (speed
    polygon, yaw rate)."""

    G: np.ndarray
    b: np.ndarray
    kind: np.ndarray
    used: list[int]
    proximity: list[int]


def contract_rows(neighbors, proximity, p: RefParams) -> ContractRows:
    """The whole hard QP: the selected FOV neighbours' three rows, the proximity rows, the limits."""
    sel = select(neighbors, p)
    used = [n[0] for n in sel]
    extra = select_proximity(proximity, used, p)
    Gs, bs, kinds = [], [], []
    for _, x, y in sel:
        G, b = cbf_rows(x, y, p)
        Gs.append(G)
        bs.append(b)
        kinds += ["fov", "fov", "distance"] + (["fov"] if p.range_row else [])
    for _, x, y in extra:
        G, b = cbf_rows(x, y, p)
        Gs.append(G[2:3])
        bs.append(b[2:3])
        kinds.append("distance")
    G, b = limit_rows(p)
    Gs.append(G)
    bs.append(b)
    kinds += ["limit"] * len(b)
    return ContractRows(np.vstack(Gs), np.concatenate(bs), np.array(kinds), used, [n[0] for n in extra])


def least_loosening(G: np.ndarray, b: np.ndarray, soft: np.ndarray, hard: np.ndarray) -> float:
    """``min delta >= 0`` such that ``G[soft] u + delta >= b[soft]`` and ``G[hard] u >= b[hard]``
    (rows in neither are left out), by HiGHS; inf when no delta will do."""
    from scipy.optimize import linprog

    keep = soft | hard
    A = np.hstack([G[keep], soft[keep, None].astype(float)])
    res = linprog(
        [0.0, 0.0, 0.0, 1.0],
        A_ub=-A,
        b_ub=-b[keep],
        bounds=[(None, None)] * 3 + [(0.0, None)],
        method="highs",
    )
    return float(res.x[3]) if res.status == 0 else math.inf


@dataclass(frozen=True)
class ContractAnswer:
    """The reference answer: ``u`` (None if even the relaxation fails), status, both slacks, the ids."""

    u: np.ndarray | None
    status: str
    slack_fov: float
    slack_distance: float
    used: list[int]
    proximity: list[int]


def reference_contract(
    neighbors, proximity, u_des, p: RefParams, relaxation: str = "safety-first", margin: float = 1e-6
) -> ContractAnswer:
    """The exact answer of the whole contract (DESIGN.md "The QP, precisely" and the relaxation paragraph).

    Hard QP feasible: its optimum. Else ``uniform``: the least loosening delta of every CBF row that the
    speed limits allow; ``safety-first``: the least loosening delta_d of the distance rows alone with the
    limits, then with those held at delta_d the least delta_f of the FOV rows. Then the exact QP with each
    row loosened by its delta + ``margin``.
    """
    rows = contract_rows(neighbors, proximity, p)
    G, b, kind = rows.G, rows.b, rows.kind
    u, feasible = solve_qp(G, b, p.H, u_des)
    if feasible:
        status = "optimal" if len(rows.used) + len(rows.proximity) else "unconstrained"
        return ContractAnswer(u, status, 0.0, 0.0, rows.used, rows.proximity)
    fov, dist, lim = kind == "fov", kind == "distance", kind == "limit"
    if relaxation == "fewest-edges":
        return _fewest_edges(rows, u_des, p, margin)
    if relaxation == "uniform":
        delta_f = delta_d = least_loosening(G, b, fov | dist, lim)
    else:
        delta_d = least_loosening(G, b, dist, lim)
        delta_f = least_loosening(G, b - delta_d * dist, fov, dist | lim)
    loose = b - (delta_f + margin) * fov - (delta_d + margin) * dist
    u, feasible = solve_qp(G, loose, p.H, u_des)
    return ContractAnswer(u if feasible else None, "relaxed", delta_f, delta_d, rows.used, rows.proximity)


# ----------------------------------------------------------------- the fewest-edges relaxation


def least_weighted_l1(G, b, soft, hard, w):
    """``min sum_i w_i s_i`` over (u, s >= 0) with ``G[soft] u + s >= b[soft]``, ``G[hard] u >= b[hard]``,
    by HiGHS (an LP in 3 + #soft variables); inf when the hard rows hold nowhere."""
    from scipy.optimize import linprog

    ns = int(soft.sum())
    Gs, Gh = G[soft], G[hard]
    A = np.vstack([np.hstack([Gs, np.eye(ns)]), np.hstack([Gh, np.zeros((int(hard.sum()), ns))])])
    rhs = np.concatenate([b[soft], b[hard]])
    res = linprog(
        np.concatenate([np.zeros(3), w]),
        A_ub=-A,
        b_ub=-rhs,
        bounds=[(None, None)] * 3 + [(0.0, None)] * ns,
        method="highs",
    )
    return float(res.fun) if res.status == 0 else math.inf


def _arrangement_vertices(P: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Every point where three linearly independent planes ``P_i u = c_i`` meet (a loop, plainly)."""
    out = []
    for i, j, k in itertools.combinations(range(len(c)), 3):
        M = P[[i, j, k]]
        if abs(np.linalg.det(M)) <= 1e-12 * np.prod(np.linalg.norm(M, axis=1)):
            continue
        out.append(np.linalg.solve(M, c[[i, j, k]]))
    return np.array(out).reshape(-1, 3)


def _fewest_edges(rows: ContractRows, u_des, p: RefParams, margin: float) -> ContractAnswer:
    """DESIGN-level rule of ``relaxation = "fewest-edges"``, written from its documentation: delta_d as in
    safety-first; then per visibility row a slack ``s_i >= 0``, least in ``sum s_i / ||grad h_i||`` with the
    distance rows held at delta_d (plus half the margin when delta_d = 0, so the final QP has room) and
    the limits hard; the minimising vertex nearest u* (metric H) when several are optimal; with
    delta_d > 0 (vx, vy) held at safety-first's first LP optimum, which is unique there, and omega
    searched; then the exact QP with the visibility rows loosened by s_i + margin, the distance rows by
    delta_d + margin."""
    from scipy.optimize import linprog

    G, b, kind = rows.G, rows.b, rows.kind
    fov, dist, lim = kind == "fov", kind == "distance", kind == "limit"
    delta_d = least_loosening(G, b, dist, lim)
    w = 1.0 / np.linalg.norm(G[fov][:, :2], axis=1)
    us = np.asarray(u_des, dtype=float)
    if delta_d > 1e-9:
        # (vx, vy) where the distance rows at delta_d and the polygon meet: the LP's unique optimum in v.
        keep = dist | lim
        A = np.hstack([G[keep], dist[keep, None].astype(float)])
        lp = linprog(
            [0, 0, 0, 1], A_ub=-A, b_ub=-b[keep], bounds=[(None, None)] * 3 + [(0, None)], method="highs"
        )
        vx, vy = lp.x[0], lp.x[1]
        cand = []
        for Gi, bi in zip(np.vstack([G[fov], G[lim]]), np.concatenate([b[fov], b[lim]]), strict=True):
            if Gi[2] != 0.0:
                cand.append((bi - Gi[0] * vx - Gi[1] * vy) / Gi[2])
        U = np.array([[vx, vy, om] for om in cand]).reshape(-1, 3)
        U = U[np.abs(U[:, 2]) <= p.omega_max * (1 + 1e-9)]
    else:
        hard_b = b - (0.5 * margin) * dist
        hard = dist | lim
        U = _arrangement_vertices(np.vstack([G[hard], G[fov]]), np.concatenate([hard_b[hard], b[fov]]))
        ok = np.all(U @ G[hard].T - hard_b[hard] >= -1e-9 * (1 + np.abs(hard_b[hard])), axis=1)
        U = U[ok]
    s = np.maximum(b[fov][None, :] - U @ G[fov].T, 0.0)
    f = s @ w
    best = f.min()
    if delta_d <= 1e-9:  # the enumeration's optimum is the LP's (HiGHS, an independent solver)
        want = least_weighted_l1(G, b - (0.5 * margin) * dist, fov, dist | lim, w)
        assert abs(best - want) <= 1e-7 * (1 + want), (best, want)
    near = f <= best + 1e-9 * (1 + best)
    d = U[near] - us
    pick = int(np.argmin((d * d) @ np.asarray(p.H)))
    slacks = s[near][pick]
    loose = b.copy()
    loose[fov] -= slacks + margin
    loose[dist] -= delta_d + margin
    u, feasible = solve_qp(G, loose, p.H, u_des)
    top = float(slacks.max()) if slacks.size else 0.0
    return ContractAnswer(u if feasible else None, "relaxed", top, delta_d, rows.used, rows.proximity)
