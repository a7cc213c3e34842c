"""The ``fewest-edges`` relaxation's vertex enumeration (``relaxation.least_l1_slacks``) compiled.

The minimum of ``sum_i w_i max(0, soft_g_i - soft_i . u)`` over the polytope of the hard rows is reached at
a vertex where three independent planes of the hard and soft rows meet; every triple is enumerated, in
``itertools.combinations`` order, as the numpy version does. **The operation order is not numpy's**: numpy
solves each 3 x 3 system and takes its determinant with LAPACK (``getrf`` / ``gesv``) and multiplies the
vertices by the rows with BLAS, whose kernels use FMA on this CPU; here each system is solved by Gaussian
elimination with partial pivoting (LAPACK's pivot choice) and every dot product is summed left to right
without FMA. So a vertex may differ from numpy's in its last bits (and a nearly singular triple near the
``1e-12`` determinant test may be kept by one and dropped by the other). ``tests/test_kernels.py`` bounds
the difference: the slacks and the vertex within 1e-12 of numpy's on random and degenerate problems, the
optimal weighted sum within 1e-12 too.
"""

from __future__ import annotations

import math

import numpy as np

from swarm_runtime.control.kernels import njit


@njit
def _solve3(m: np.ndarray, b: np.ndarray, out: np.ndarray) -> float:
    """Solve ``m x = b`` (3 x 3, overwritten) into ``out`` by LU with partial pivoting; returns det(m)."""
    sign = 1.0
    for c in range(3):
        p = c
        big = abs(m[c, c])
        for r in range(c + 1, 3):
            if abs(m[r, c]) > big:
                big, p = abs(m[r, c]), r
        if p != c:
            sign = -sign
            for k in range(3):
                m[c, k], m[p, k] = m[p, k], m[c, k]
            b[c], b[p] = b[p], b[c]
        if m[c, c] == 0.0:
            return 0.0
        for r in range(c + 1, 3):
            f = m[r, c] / m[c, c]
            for k in range(c + 1, 3):
                m[r, k] = m[r, k] - f * m[c, k]
            b[r] = b[r] - f * b[c]
    det = sign * m[0, 0] * m[1, 1] * m[2, 2]
    out[2] = b[2] / m[2, 2]
    out[1] = (b[1] - m[1, 2] * out[2]) / m[1, 1]
    out[0] = (b[0] - m[0, 1] * out[1] - m[0, 2] * out[2]) / m[0, 0]
    return det


@njit
def least_l1_vertex(
    hard: np.ndarray,
    hard_g: np.ndarray,
    soft: np.ndarray,
    soft_g: np.ndarray,
    weights: np.ndarray,
    u_star: np.ndarray,
    H: np.ndarray,
    fixed: bool,
    vx: float,
    vy: float,
    slacks: np.ndarray,
    u: np.ndarray,
) -> bool:
    """The chosen vertex into ``u`` and its slacks into ``slacks``; False when the hard rows hold nowhere
    (or no triple is independent). The arguments are ``least_l1_slacks``'s as float64 arrays; with
    ``fixed`` the vertices are the rows' breakpoints in omega at ``(vx, vy)``."""
    nh, ns = hard.shape[0], soft.shape[0]
    if fixed:
        cand = np.empty((ns + nh, 3))
        count = 0
        for i in range(ns):
            if soft[i, 2] != 0.0:
                cand[count, 0], cand[count, 1] = vx, vy
                cand[count, 2] = (soft_g[i] - soft[i, 0] * vx - soft[i, 1] * vy) / soft[i, 2]
                count += 1
        for i in range(nh):
            if hard[i, 2] != 0.0:
                cand[count, 0], cand[count, 1] = vx, vy
                cand[count, 2] = (hard_g[i] - hard[i, 0] * vx - hard[i, 1] * vy) / hard[i, 2]
                count += 1
    else:
        m = nh + ns
        planes = np.empty((m, 3))
        offsets = np.empty(m)
        norms = np.empty(m)
        for i in range(m):
            for k in range(3):
                planes[i, k] = hard[i, k] if i < nh else soft[i - nh, k]
            offsets[i] = hard_g[i] if i < nh else soft_g[i - nh]
            x, y, z = planes[i, 0], planes[i, 1], planes[i, 2]
            norms[i] = math.sqrt(x * x + y * y + z * z)
        cand = np.empty((max(1, m * (m - 1) * (m - 2) // 6), 3))
        count = 0
        mat = np.empty((3, 3))
        rhs = np.empty(3)
        x3 = np.empty(3)
        independent = False
        for i in range(m):
            for j in range(i + 1, m):
                for k in range(j + 1, m):
                    for c in range(3):
                        mat[0, c], mat[1, c], mat[2, c] = planes[i, c], planes[j, c], planes[k, c]
                    rhs[0], rhs[1], rhs[2] = offsets[i], offsets[j], offsets[k]
                    det = _solve3(mat, rhs, x3)
                    if not abs(det) > 1e-12 * (norms[i] * norms[j] * norms[k]):
                        continue
                    independent = True
                    cand[count, 0], cand[count, 1], cand[count, 2] = x3[0], x3[1], x3[2]
                    count += 1
        if not independent:
            return False
    # The feasible candidates, their objective, and the best.
    f = np.empty(count)
    feasible = np.zeros(count, np.bool_)
    best = math.inf
    any_feasible = False
    for c in range(count):
        u0, u1, u2 = cand[c, 0], cand[c, 1], cand[c, 2]
        ok = True
        for i in range(nh):
            if not (u0 * hard[i, 0] + u1 * hard[i, 1] + u2 * hard[i, 2]) - hard_g[i] >= -1e-9 * (
                1.0 + abs(hard_g[i])
            ):
                ok = False
                break
        if not ok:
            continue
        feasible[c] = True
        any_feasible = True
        total = 0.0
        for i in range(ns):
            short = soft_g[i] - (u0 * soft[i, 0] + u1 * soft[i, 1] + u2 * soft[i, 2])
            total += max(short, 0.0) * weights[i]
        f[c] = total
        if total < best:
            best = total
    if not any_feasible:
        return False
    # Among the optimal ones (within 1e-9), the nearest u_star in diag(H); the first of equals.
    limit = best + 1e-9 * (1.0 + best)
    pick, nearest = -1, math.inf
    for c in range(count):
        if feasible[c] and f[c] <= limit:
            d0, d1, d2 = cand[c, 0] - u_star[0], cand[c, 1] - u_star[1], cand[c, 2] - u_star[2]
            dist = d0 * d0 * H[0] + d1 * d1 * H[1] + d2 * d2 * H[2]
            if dist < nearest:
                pick, nearest = c, dist
    u0, u1, u2 = cand[pick, 0], cand[pick, 1], cand[pick, 2]
    u[0], u[1], u[2] = u0, u1, u2
    for i in range(ns):
        slacks[i] = max(soft_g[i] - (u0 * soft[i, 0] + u1 * soft[i, 1] + u2 * soft[i, 2]), 0.0)
    return True
