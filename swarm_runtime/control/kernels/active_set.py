"""The exact active-set solver's pieces (:mod:`swarm_runtime.control.active_set`) compiled, over arrays.

The same functions as that module (``_solve_gram``, ``_combine``, ``certify_prepared``, ``satisfies``,
``solve_prepared``), each written over a row array ``rows`` (m x 4: the 4-tuples of the Python) and a
right-hand side array ``g``, with the active sets as index arrays: the same IEEE operations in the same
order (each expression as Python evaluates it, left to right), the same tolerances, the same tie rules
(Python's ``min`` / ``max`` keep the first of equals: ``if b < m: m = b``). So every answer is the Python's
bit for bit (``tests/test_kernels_cbf.py``). Only :mod:`swarm_runtime.control.kernels.cbf_step` calls them, for
steps 0 and 0b of the solve; the Python functions stay the reference and the path of the rare steps.
"""

from __future__ import annotations

import math

import numpy as np

from swarm_runtime.control.kernels import njit

#: ``active_set.FEASIBILITY_TOL`` and ``active_set._DEPENDENCE_TOL`` (the same values; a test checks).
FEASIBILITY_TOL = 1e-10
DEPENDENCE_TOL = 1e-10

#: ``solve_prepared``'s statuses: optimal, infeasible, iteration_limit.
OPTIMAL, INFEASIBLE, ITERATION_LIMIT = 0, 1, 2


@njit
def _gram(rows: np.ndarray, i: int, j: int, w0: float, w1: float, w2: float, w3: float) -> float:
    """One entry of ``N W N'``: ``a0 b0 w0 + a1 b1 w1 + a2 b2 w2 + a3 b3 w3`` for a = rows[i], b = rows[j]."""
    return (
        rows[i, 0] * rows[j, 0] * w0
        + rows[i, 1] * rows[j, 1] * w1
        + rows[i, 2] * rows[j, 2] * w2
        + rows[i, 3] * rows[j, 3] * w3
    )


@njit
def solve_gram(
    rows: np.ndarray,
    act: np.ndarray,
    k: int,
    w0: float,
    w1: float,
    w2: float,
    w3: float,
    rhs: np.ndarray,
    out: np.ndarray,
) -> bool:
    """``active_set._solve_gram`` on the rows ``act[:k]`` (1 <= k <= 4): the solution into ``out[:k]``;
    False where the Python returns None (nearly dependent rows)."""
    i0 = act[0]
    m00 = _gram(rows, i0, i0, w0, w1, w2, w3)
    if k == 1:
        if m00 > 0.0:
            out[0] = rhs[0] / m00
            return True
        return False
    i1 = act[1]
    m01 = _gram(rows, i0, i1, w0, w1, w2, w3)
    m11 = _gram(rows, i1, i1, w0, w1, w2, w3)
    if k == 2:
        det = m00 * m11 - m01 * m01
        if det <= 1e-14 * m00 * m11:
            return False
        out[0] = (m11 * rhs[0] - m01 * rhs[1]) / det
        out[1] = (m00 * rhs[1] - m01 * rhs[0]) / det
        return True
    i2 = act[2]
    # _inverse3 on M[0][:3], M[1][:3], M[2][:3]: a b c / . d e / . . f
    a, b, c = m00, m01, _gram(rows, i0, i2, w0, w1, w2, w3)
    d, e = m11, _gram(rows, i1, i2, w0, w1, w2, w3)
    f = _gram(rows, i2, i2, w0, w1, w2, w3)
    A, B, C = d * f - e * e, c * e - b * f, b * e - c * d
    det = a * A + b * B + c * C
    if det <= 1e-14 * a * d * f:
        return False
    D, E, F = a * f - c * c, b * c - a * e, a * d - b * b
    i00, i01, i02 = A / det, B / det, C / det
    i11, i12 = D / det, E / det
    i22 = F / det
    r0, r1, r2 = rhs[0], rhs[1], rhs[2]
    y0 = i00 * r0 + i01 * r1 + i02 * r2
    y1 = i01 * r0 + i11 * r1 + i12 * r2
    y2 = i02 * r0 + i12 * r1 + i22 * r2
    if k == 3:
        out[0], out[1], out[2] = y0, y1, y2
        return True
    # k = 4 by the Schur complement of the leading 3 x 3 block (M[3] is row 3 against rows 0..3).
    i3 = act[3]
    v0 = _gram(rows, i3, i0, w0, w1, w2, w3)
    v1 = _gram(rows, i3, i1, w0, w1, w2, w3)
    v2 = _gram(rows, i3, i2, w0, w1, w2, w3)
    m33 = _gram(rows, i3, i3, w0, w1, w2, w3)
    z0 = i00 * v0 + i01 * v1 + i02 * v2
    z1 = i01 * v0 + i11 * v1 + i12 * v2
    z2 = i02 * v0 + i12 * v1 + i22 * v2
    schur = m33 - (v0 * z0 + v1 * z1 + v2 * z2)
    if schur <= 1e-14 * m33:
        return False
    x3 = (rhs[3] - (v0 * y0 + v1 * y1 + v2 * y2)) / schur
    out[0], out[1], out[2], out[3] = y0 - z0 * x3, y1 - z1 * x3, y2 - z2 * x3, x3
    return True


@njit
def satisfies(rows: np.ndarray, g: np.ndarray, m: int, x0: float, x1: float, x2: float, x3: float) -> bool:
    """``active_set.satisfies`` on the first m rows."""
    for i in range(m):
        gi = g[i]
        slack = rows[i, 0] * x0 + rows[i, 1] * x1 + rows[i, 2] * x2 + rows[i, 3] * x3 - gi
        if slack < 0.0 and slack < -FEASIBILITY_TOL * (1.0 + abs(gi)):
            return False
    return True


@njit
def certify(
    rows: np.ndarray,
    g: np.ndarray,
    m: int,
    d: np.ndarray,
    q: np.ndarray,
    guess: np.ndarray,
    k: int,
    x: np.ndarray,
    nu: np.ndarray,
) -> bool:
    """``active_set.certify_prepared`` with the guess ``guess[:k]`` (k <= 4): True with the optimum in
    ``x[:4]`` and the guess rows' multipliers in ``nu[:k]``, False where the Python returns None."""
    d0, d1, d2, d3 = d[0], d[1], d[2], d[3]
    x0, x1, x2, x3 = -q[0] * d0, -q[1] * d1, -q[2] * d2, -q[3] * d3
    if k:
        rhs = np.empty(4)
        for a in range(k):
            i = guess[a]
            rhs[a] = g[i] - (rows[i, 0] * x0 + rows[i, 1] * x1 + rows[i, 2] * x2 + rows[i, 3] * x3)
        if not solve_gram(rows, guess, k, d0, d1, d2, d3, rhs, nu):
            return False
        # min(solved) < -1e-12 * max(1.0, max(solved)), Python's min and max (the first of equals).
        lo = hi = nu[0]
        for a in range(1, k):
            if nu[a] < lo:
                lo = nu[a]
            if nu[a] > hi:
                hi = nu[a]
        big = 1.0
        if hi > big:
            big = hi
        if lo < -1e-12 * big:
            return False
        s0 = s1 = s2 = s3 = 0.0  # _combine(nu, act)
        for a in range(k):
            i, w = guess[a], nu[a]
            s0 += w * rows[i, 0]
            s1 += w * rows[i, 1]
            s2 += w * rows[i, 2]
            s3 += w * rows[i, 3]
        x0, x1, x2, x3 = x0 + d0 * s0, x1 + d1 * s1, x2 + d2 * s2, x3 + d3 * s3
    if not satisfies(rows, g, m, x0, x1, x2, x3):
        return False
    if not (math.isfinite(x0) and math.isfinite(x1) and math.isfinite(x2) and math.isfinite(x3)):
        return False
    x[0], x[1], x[2], x[3] = x0, x1, x2, x3
    return True


@njit
def solve_prepared(
    rows: np.ndarray,
    g: np.ndarray,
    norms: np.ndarray,
    m: int,
    n: int,
    d: np.ndarray,
    q: np.ndarray,
    x: np.ndarray,
    active: np.ndarray,
    lam: np.ndarray,
) -> tuple[int, int, int]:
    """``active_set.solve_prepared`` (default iteration bound) on the first m rows.

    Returns
    -------
    (status, k, blocking)
        :data:`OPTIMAL` (x in ``x[:4]``), :data:`INFEASIBLE` or :data:`ITERATION_LIMIT`; the active rows
        ``active[:k]`` with multipliers ``lam[:k]``; the blocking row (-1 if none).
    """
    d0, d1, d2, d3 = d[0], d[1], d[2], d[3]
    x0, x1, x2, x3 = -q[0] * d0, -q[1] * d1, -q[2] * d2, -q[3] * d3
    max_iterations = 10 * (m + n) + 10
    k = 0
    iterations = 0
    rhs = np.empty(4)
    r = np.zeros(4)
    while True:
        # The most violated row, in units of its own norm.
        worst, p = 0.0, -1
        for i in range(m):
            gi = g[i]
            slack = rows[i, 0] * x0 + rows[i, 1] * x1 + rows[i, 2] * x2 + rows[i, 3] * x3 - gi
            if slack < 0.0 and slack < -FEASIBILITY_TOL * (1.0 + abs(gi)):
                if norms[i] == 0.0:
                    return INFEASIBLE, k, i
                score = slack / norms[i]
                if score < worst:
                    worst, p = score, i
        if p < 0:
            x[0], x[1], x[2], x[3] = x0, x1, x2, x3
            return OPTIMAL, k, -1
        c0, c1, c2, c3 = rows[p, 0], rows[p, 1], rows[p, 2], rows[p, 3]
        dc0, dc1, dc2, dc3 = d0 * c0, d1 * c1, d2 * c2, d3 * c3
        norm_p2 = norms[p] * norms[p]
        lam_p = 0.0
        while True:
            iterations += 1
            if iterations > max_iterations:
                return ITERATION_LIMIT, k, -1
            if k:
                for a in range(k):
                    i = active[a]
                    rhs[a] = rows[i, 0] * dc0 + rows[i, 1] * dc1 + rows[i, 2] * dc2 + rows[i, 3] * dc3
                if not solve_gram(rows, active, k, d0, d1, d2, d3, rhs, r):
                    return ITERATION_LIMIT, k, -1
                if k >= n:
                    z0 = z1 = z2 = z3 = 0.0
                else:
                    s0 = s1 = s2 = s3 = 0.0
                    for a in range(k):
                        i, w = active[a], r[a]
                        s0 += w * rows[i, 0]
                        s1 += w * rows[i, 1]
                        s2 += w * rows[i, 2]
                        s3 += w * rows[i, 3]
                    z0, z1, z2, z3 = dc0 - d0 * s0, dc1 - d1 * s1, dc2 - d2 * s2, dc3 - d3 * s3
            else:
                z0, z1, z2, z3 = dc0, dc1, dc2, dc3
            zc = z0 * c0 + z1 * c1 + z2 * c2 + z3 * c3
            t_dual, drop = math.inf, -1
            for a in range(k):
                if r[a] > 1e-14:
                    t = lam[a] / r[a]
                    if t < t_dual:
                        t_dual, drop = t, a
            if k == 2 and n == 3:
                ia, ib = active[0], active[1]
                a0, a1, a2 = rows[ia, 0], rows[ia, 1], rows[ia, 2]
                b0, b1, b2 = rows[ib, 0], rows[ib, 1], rows[ib, 2]
                n0, n1, n2 = a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0
                triple = abs(n0 * c0 + n1 * c1 + n2 * c2)
                scale = math.sqrt((n0 * n0 + n1 * n1 + n2 * n2) * (c0 * c0 + c1 * c1 + c2 * c2))
                independent = triple > 1e-10 * scale and zc > 0.0
            else:
                independent = zc > DEPENDENCE_TOL * norm_p2
            if independent:
                slack_p = c0 * x0 + c1 * x1 + c2 * x2 + c3 * x3 - g[p]
                t_primal = -slack_p / zc
            else:
                t_primal = math.inf
            if t_primal == math.inf and t_dual == math.inf:
                return INFEASIBLE, k, p
            step = t_primal  # min(t_primal, t_dual): the first of equals
            if t_dual < step:
                step = t_dual
            if t_primal < math.inf:
                x0, x1, x2, x3 = x0 + step * z0, x1 + step * z1, x2 + step * z2, x3 + step * z3
            for a in range(k):
                lam[a] = lam[a] - step * r[a]
            lam_p += step
            if t_primal <= t_dual:
                active[k] = p
                lam[k] = lam_p
                k += 1
                break
            # A partial step: the blocking row leaves the active set, and row p is tried again.
            for a in range(drop, k - 1):
                active[a] = active[a + 1]
                lam[a] = lam[a + 1]
            k -= 1
