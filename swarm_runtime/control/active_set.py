"""An exact dual active-set solver (Goldfarb-Idnani) for the small QPs of the FOV CBF.

``min 1/2 x' diag(d) x + q' x  subject to  G_i . x >= g_i``, with 3 or 4 variables and a few dozen rows,
in scalar Python: at this size every numpy call costs more than the arithmetic it does.

The dual method starts at the unconstrained minimum and adds the most violated row at each step, keeping
the multipliers of the rows it holds non-negative (dual feasible) all the way. So it ends in a finite number
of steps either at the exact optimum or with a proof that no point satisfies the rows: a row that is
violated, that no step along the current active set can reduce, and that no active row can make way
for. That is what :class:`~swarm_runtime.control.cbf.FovCbf` needs when ADMM's answer does not certify: an
exact optimum, or a trustworthy "infeasible".

Reference: D. Goldfarb and A. Idnani, "A numerically stable dual method for solving strictly convex
quadratic programs", Mathematical Programming 27 (1983) 1-33. Here the k x k system of the active rows
(k <= n <= 4) is solved afresh at every step instead of updating a factorisation: simpler, and as fast
for such k.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

#: Relative tolerance of "violated" and of "tight" (of the row's own scale ``1 + |g_i|``).
FEASIBILITY_TOL = 1e-10
#: A step direction shorter than this (relative to the row) means the row depends on the active ones.
_DEPENDENCE_TOL = 1e-10


@dataclass(frozen=True)
class ActiveSetResult:
    """The answer of :func:`solve_qp`.

    Attributes
    ----------
    x : tuple of float or None
        The exact optimum; None when the rows are infeasible.
    status : str
        ``optimal`` or ``infeasible``; ``iteration_limit`` only if the step bound was hit (a bug guard:
        the method terminates finitely, in at most a few dozen steps here).
    active : tuple of int
        Indices of the rows held tight at the optimum (or at the point of the infeasibility proof).
    multipliers : tuple of float
        Their Lagrange multipliers, all >= 0, same order as ``active``.
    iterations : int
        Rows added plus rows dropped.
    blocking : int or None
        When ``infeasible``: the violated row that no step could satisfy; with ``active`` it is a
        subsystem of rows that no point satisfies.
    """

    x: tuple[float, ...] | None
    status: str
    active: tuple[int, ...]
    multipliers: tuple[float, ...]
    iterations: int
    blocking: int | None = None

    @property
    def found(self) -> bool:
        """True when the optimum was found."""
        return self.status == "optimal"


def _solve_gram(
    act: Sequence[tuple[float, float, float, float]], w: tuple[float, float, float, float], rhs: list[float]
) -> list[float] | None:
    """Solve ``(N W N') v = rhs`` for the k <= 4 rows N of ``act``, W = diag(w) > 0; None if (nearly)
    singular, that is if the rows are (nearly) linearly dependent. Closed forms, unrolled: at k <= 4 the
    loops of a general factorisation cost more than the arithmetic."""
    w0, w1, w2, w3 = w
    k = len(act)
    M = [
        [a0 * b0 * w0 + a1 * b1 * w1 + a2 * b2 * w2 + a3 * b3 * w3 for b0, b1, b2, b3 in act]
        for a0, a1, a2, a3 in act
    ]
    if k == 1:
        m = M[0][0]
        return [rhs[0] / m] if m > 0.0 else None
    if k == 2:
        m00, m01, m11 = M[0][0], M[0][1], M[1][1]
        det = m00 * m11 - m01 * m01
        if det <= 1e-14 * m00 * m11:
            return None
        return [(m11 * rhs[0] - m01 * rhs[1]) / det, (m00 * rhs[1] - m01 * rhs[0]) / det]
    inv3 = _inverse3(M)
    if inv3 is None:
        return None
    r0, r1, r2 = rhs[0], rhs[1], rhs[2]
    (i00, i01, i02), (_, i11, i12), (_, _, i22) = inv3
    y0 = i00 * r0 + i01 * r1 + i02 * r2
    y1 = i01 * r0 + i11 * r1 + i12 * r2
    y2 = i02 * r0 + i12 * r1 + i22 * r2
    if k == 3:
        return [y0, y1, y2]
    # k = 4 by the Schur complement of the leading 3 x 3 block.
    v0, v1, v2, m33 = M[3]
    z0 = i00 * v0 + i01 * v1 + i02 * v2
    z1 = i01 * v0 + i11 * v1 + i12 * v2
    z2 = i02 * v0 + i12 * v1 + i22 * v2
    schur = m33 - (v0 * z0 + v1 * z1 + v2 * z2)
    if schur <= 1e-14 * m33:
        return None
    x3 = (rhs[3] - (v0 * y0 + v1 * y1 + v2 * y2)) / schur
    return [y0 - z0 * x3, y1 - z1 * x3, y2 - z2 * x3, x3]


def _combine(
    weights: Sequence[float], rows: Sequence[tuple[float, float, float, float]]
) -> tuple[float, float, float, float]:
    """``sum_i weights[i] rows[i]``, a 4-vector."""
    s0 = s1 = s2 = s3 = 0.0
    for w, (a0, a1, a2, a3) in zip(weights, rows, strict=True):
        s0 += w * a0
        s1 += w * a1
        s2 += w * a2
        s3 += w * a3
    return s0, s1, s2, s3


def _inverse3(M: list[list[float]]) -> tuple | None:
    """The inverse of a symmetric positive definite 3 x 3 matrix (adjugate over determinant), or None if
    it is nearly singular (determinant below 1e-14 of the product of the diagonal)."""
    (a, b, c), (_, d, e), (_, _, f) = M[0][:3], M[1][:3], M[2][:3]
    A, B, C = d * f - e * e, c * e - b * f, b * e - c * d
    det = a * A + b * B + c * C
    if det <= 1e-14 * a * d * f:
        return None
    D, E, F = a * f - c * c, b * c - a * e, a * d - b * b
    return ((A / det, B / det, C / det), (B / det, D / det, E / det), (C / det, E / det, F / det))


def pad_rows(G: Sequence[Sequence[float]], n: int) -> list[tuple[float, float, float, float]]:
    """Rows of ``n <= 4`` entries as the 4-tuples the prepared solvers take (zeros appended)."""
    if not 1 <= n <= 4:
        raise ValueError(f"the active-set solver handles 1 to 4 variables, got {n}")
    pad = (0.0,) * (4 - n)
    out = []
    for row in G:
        if len(row) != n:
            raise ValueError(f"every row needs {n} entries, got {len(row)}")
        out.append((*(float(v) for v in row), *pad))
    return out


def row_norm(row: tuple[float, float, float, float], d_inv: tuple[float, float, float, float]) -> float:
    """``||row||`` in the metric of ``diag(d)^-1``: the unit in which violations are compared."""
    a, b, c, e = row
    return math.sqrt(a * a * d_inv[0] + b * b * d_inv[1] + c * c * d_inv[2] + e * e * d_inv[3])


def _padded(d: Sequence[float], q: Sequence[float]) -> tuple[tuple[float, ...], tuple[float, ...]]:
    n = len(d)
    if not 1 <= n <= 4 or len(q) != n:
        raise ValueError(f"d and q need the same length, 1 to 4, got {len(d)} and {len(q)}")
    if not all(v > 0.0 for v in d):
        raise ValueError("every entry of d must be > 0 (strictly convex)")
    d_inv = tuple(1.0 / float(v) for v in d) + (1.0,) * (4 - n)
    return d_inv, tuple(float(v) for v in q) + (0.0,) * (4 - n)


def solve_qp(
    d: Sequence[float],
    q: Sequence[float],
    G: Sequence[Sequence[float]],
    g: Sequence[float],
    max_iterations: int | None = None,
) -> ActiveSetResult:
    """Exactly solve ``min 1/2 x' diag(d) x + q' x  s.t.  G x >= g`` by the dual active-set method.

    Parameters
    ----------
    d : sequence of n floats, 1 <= n <= 4
        The diagonal of the Hessian; every entry > 0 (strictly convex).
    q : sequence of n floats
        The linear term.
    G : sequence of m rows of n floats
        Constraint rows ``G_i . x >= g_i``. A two-sided row ``l <= a x <= u`` is two rows, ``a`` and
        ``-a``. All-zero rows are allowed (a row ``0 >= g_i`` with ``g_i > 0`` is infeasible).
    g : sequence of m floats
        Right-hand sides.
    max_iterations : int, optional
        Bound on the steps; default ``10 (m + n) + 10``.

    Returns
    -------
    ActiveSetResult
        ``optimal`` with the exact ``x``, or ``infeasible``.

    Raises
    ------
    ValueError
        If the sizes do not agree, there are more than 4 variables, or some ``d`` is not > 0.
    """
    n = len(d)
    d_inv, q4 = _padded(d, q)
    rows = pad_rows(G, n)
    if len(g) != len(rows):
        raise ValueError(f"G has {len(rows)} rows but g has {len(g)} entries")
    g = [float(v) for v in g]
    norms = [row_norm(r, d_inv) for r in rows]
    res = solve_prepared(d_inv, q4, rows, g, norms, n, max_iterations)
    if res.x is None:
        return res
    return ActiveSetResult(res.x[:n], res.status, res.active, res.multipliers, res.iterations, res.blocking)


def certify_active_set(
    d: Sequence[float],
    q: Sequence[float],
    G: Sequence[Sequence[float]],
    g: Sequence[float],
    guess: Sequence[int],
) -> tuple[float, ...] | None:
    """The optimum of ``min 1/2 x' diag(d) x + q' x  s.t.  G x >= g`` if ``guess`` is its active set.

    The guessed rows are held tight (the equality-constrained KKT system, solved exactly); the answer is
    returned only if its multipliers are all >= 0 and it satisfies every row. Those are the KKT
    conditions of a strictly convex problem, so whatever the guess, the answer is the exact optimum or
    None. (Sufficient, not necessary: a degenerate optimum may need a different guess.)

    Parameters
    ----------
    d, q, G, g
        As :func:`solve_qp`.
    guess : sequence of int
        Row indices, at most ``n`` of them, linearly independent.

    Returns
    -------
    tuple of float or None
    """
    n = len(d)
    d_inv, q4 = _padded(d, q)
    rows = pad_rows(G, n)
    g = [float(v) for v in g]
    out = certify_prepared(d_inv, q4, rows, g, list(guess))
    return None if out is None else out[0][:n]


def certify_prepared(
    d_inv: tuple[float, float, float, float],
    q: tuple[float, float, float, float],
    rows: Sequence[tuple[float, float, float, float]],
    g: Sequence[float],
    guess: Sequence[int],
) -> tuple[tuple[float, float, float, float], list[float]] | None:
    """:func:`certify_active_set` on prepared data (as :func:`solve_prepared`).

    Returns
    -------
    (x, nu) or None
        The optimum (4 entries) and the multipliers of the ``guess`` rows.
    """
    d0, d1, d2, d3 = d_inv
    x0, x1, x2, x3 = -q[0] * d0, -q[1] * d1, -q[2] * d2, -q[3] * d3
    nu: list[float] = []
    if guess:
        act = [rows[i] for i in guess]
        # The multipliers nu of the tight rows: G_W diag(d)^-1 G_W' nu = g_W - G_W x_unconstrained.
        rhs = [
            g[i] - (a0 * x0 + a1 * x1 + a2 * x2 + a3 * x3)
            for i, (a0, a1, a2, a3) in zip(guess, act, strict=True)
        ]
        solved = _solve_gram(act, d_inv, rhs)
        # A multiplier may be a round-off below 0 (a row that is tight but not needed), no more.
        if solved is None or min(solved) < -1e-12 * max(1.0, max(solved)):
            return None
        nu = solved
        s0, s1, s2, s3 = _combine(nu, act)
        x0, x1, x2, x3 = x0 + d0 * s0, x1 + d1 * s1, x2 + d2 * s2, x3 + d3 * s3
    x = (x0, x1, x2, x3)
    if not satisfies(rows, g, x) or not all(math.isfinite(v) for v in x):
        return None
    return x, nu


def satisfies(
    rows: Sequence[tuple[float, float, float, float]], g: Sequence[float], x: Sequence[float]
) -> bool:
    """True when ``x`` (4 entries) satisfies every row ``G_i . x >= g_i`` within :data:`FEASIBILITY_TOL`."""
    x0, x1, x2, x3 = x
    for (a, b, c, e), gi in zip(rows, g, strict=True):
        slack = a * x0 + b * x1 + c * x2 + e * x3 - gi
        if slack < 0.0 and slack < -FEASIBILITY_TOL * (1.0 + abs(gi)):
            return False
    return True


def solve_prepared(
    d_inv: tuple[float, float, float, float],
    q: tuple[float, float, float, float],
    rows: Sequence[tuple[float, float, float, float]],
    g: Sequence[float],
    norms: Sequence[float],
    n: int = 4,
    max_iterations: int | None = None,
) -> ActiveSetResult:
    """:func:`solve_qp` on prepared data: 4-tuple rows (:func:`pad_rows`), ``diag(d)^-1`` padded with
    ones and the rows' :func:`row_norm`; ``n`` is the number of real variables.
    The answer's ``x`` has 4 entries (the padded ones are 0)."""
    d0, d1, d2, d3 = d_inv
    x0, x1, x2, x3 = -q[0] * d0, -q[1] * d1, -q[2] * d2, -q[3] * d3
    m = len(g)
    if max_iterations is None:
        max_iterations = 10 * (m + n) + 10
    active: list[int] = []
    lam: list[float] = []
    iterations = 0

    def result(status: str, with_x: bool, blocking: int | None = None) -> ActiveSetResult:
        x = (x0, x1, x2, x3) if with_x else None
        return ActiveSetResult(x, status, tuple(active), tuple(lam), iterations, blocking)

    while True:
        # The most violated row, in units of its own norm.
        worst, p = 0.0, -1
        for i, (a, b, c, e) in enumerate(rows):
            slack = a * x0 + b * x1 + c * x2 + e * x3 - g[i]
            if slack < 0.0 and slack < -FEASIBILITY_TOL * (1.0 + abs(g[i])):
                if norms[i] == 0.0:
                    return result("infeasible", False, i)
                score = slack / norms[i]
                if score < worst:
                    worst, p = score, i
        if p < 0:
            return result("optimal", True)
        c0, c1, c2, c3 = rows[p]
        dc0, dc1, dc2, dc3 = d0 * c0, d1 * c1, d2 * c2, d3 * c3
        norm_p2 = norms[p] * norms[p]
        lam_p = 0.0
        while True:
            iterations += 1
            if iterations > max_iterations:
                return result("iteration_limit", False)
            # Step directions: z in the primal (the part of diag(d)^-1 c_p that keeps the active rows
            # tight), r in the dual (how the active multipliers change per unit of lam_p).
            k = len(active)
            if k:
                act = [rows[i] for i in active]
                r = _solve_gram(
                    act, d_inv, [a0 * dc0 + a1 * dc1 + a2 * dc2 + a3 * dc3 for a0, a1, a2, a3 in act]
                )
                if r is None:  # the active rows are kept independent: only round-off gets here
                    return result("iteration_limit", False)
                if k >= n:
                    # n independent active rows leave no direction to move in: z is exactly 0 (computed,
                    # it would be round-off, which must not pass for a step).
                    z0 = z1 = z2 = z3 = 0.0
                else:
                    s0, s1, s2, s3 = _combine(r, act)
                    z0, z1, z2, z3 = dc0 - d0 * s0, dc1 - d1 * s1, dc2 - d2 * s2, dc3 - d3 * s3
            else:
                r = []
                z0, z1, z2, z3 = dc0, dc1, dc2, dc3
            zc = z0 * c0 + z1 * c1 + z2 * c2 + z3 * c3
            # Longest dual step keeping every active multiplier >= 0; the row that would reach 0 first.
            t_dual, drop = math.inf, -1
            for a in range(k):
                if r[a] > 1e-14:
                    t = lam[a] / r[a]
                    if t < t_dual:
                        t_dual, drop = t, a
            if k == 2 and n == 3:
                # The last free direction: c_p depends on the two active rows when their triple product
                # vanishes, a test that round-off in z (large when the rows are nearly parallel) cannot fool.
                (a0, a1, a2, _), (b0, b1, b2, _) = act
                n0, n1, n2 = a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0
                triple = abs(n0 * c0 + n1 * c1 + n2 * c2)
                scale = math.sqrt((n0 * n0 + n1 * n1 + n2 * n2) * (c0 * c0 + c1 * c1 + c2 * c2))
                independent = triple > 1e-10 * scale and zc > 0.0
            else:
                independent = zc > _DEPENDENCE_TOL * norm_p2
            if independent:
                slack_p = c0 * x0 + c1 * x1 + c2 * x2 + c3 * x3 - g[p]
                t_primal = -slack_p / zc
            else:
                t_primal = math.inf  # c_p lies in the span of the active rows
            if t_primal == math.inf and t_dual == math.inf:
                # Violated, not reducible along the active set, and no active row can give way: no
                # point satisfies the active rows and row p together.
                return result("infeasible", False, p)
            step = min(t_primal, t_dual)
            if t_primal < math.inf:
                x0, x1, x2, x3 = x0 + step * z0, x1 + step * z1, x2 + step * z2, x3 + step * z3
            lam = [lam[a] - step * r[a] for a in range(k)]
            lam_p += step
            if t_primal <= t_dual:
                active.append(p)
                lam.append(lam_p)
                break
            # A partial step: the blocking row leaves the active set, and row p is tried again.
            del active[drop]
            del lam[drop]


def guess_active_set(multipliers: Sequence[float], n: int) -> list[int]:
    """The rows an approximate solver's multipliers mark as active, for :func:`certify_active_set`.

    ``multipliers[i]`` is row i's multiplier in the ``G x >= g`` convention (>= 0 when active). A row is
    taken when its multiplier has clearly left zero (an ADMM iterate carries multiplier noise of about its
    tolerance on the inactive rows); at most ``n`` rows, the largest multipliers first (a vertex is
    fixed by n rows; more would be noise, and dependent).
    """
    scale = max(1.0, max(multipliers, default=0.0))
    threshold = 1e-6 * scale
    picked = [(v, i) for i, v in enumerate(multipliers) if v > threshold]
    if len(picked) > n:
        picked.sort(reverse=True)
        picked = picked[:n]
    return sorted(i for _, i in picked)


@dataclass(frozen=True)
class LpResult:
    """The answer of :func:`solve_lp`.

    Attributes
    ----------
    x : tuple of float or None
        An optimal point (the one nearest the origin in the metric ``diag(d)``), or None.
    status : str
        ``optimal`` (certified by LP duality), ``uncertified`` (``x`` is feasible and its objective is
        within ``regularisation * ||x_lp||^2_d / 2`` of the optimum, but no dual certificate was found),
        ``infeasible``.
    active : tuple of int or None
        The rows tight at ``x`` that certify it (those held by the active-set method).
    """

    x: tuple[float, ...] | None
    status: str
    active: tuple[int, ...] | None = None

    @property
    def found(self) -> bool:
        """True when ``x`` is a certified optimum."""
        return self.status == "optimal"


#: Regularisations tried by :func:`solve_lp`, largest (best conditioned) first.
LP_REGULARISATIONS = (1e-3, 1e-6)


def solve_lp(
    c: Sequence[float],
    G: Sequence[Sequence[float]],
    g: Sequence[float],
    d: Sequence[float] | None = None,
) -> LpResult:
    """``min c' x  s.t.  G x >= g`` for up to 4 variables, by the dual active-set method, exactly.

    The LP is solved as the strictly convex QP ``min c' x + eps/2 x' diag(d) x``: for every eps below a
    threshold that depends on the LP (Mangasarian and Meyer, 1979), its solution is the LP optimum
    nearest the origin. Whether eps was small enough is not guessed but checked: the point is optimal
    when ``c`` is a non-negative combination of the rows tight there (LP duality). eps runs through
    :data:`LP_REGULARISATIONS`.

    Parameters
    ----------
    c : sequence of n floats
    G, g
        Rows ``G_i . x >= g_i``, as :func:`solve_qp`. The LP must be bounded below on them.
    d : sequence of n floats > 0, optional
        The metric of the regularisation (default ones).

    Returns
    -------
    LpResult
    """
    n = len(c)
    d = tuple(1.0 for _ in range(n)) if d is None else tuple(d)
    d_inv, _ = _padded(d, c)
    rows = pad_rows(G, n)
    g = [float(v) for v in g]
    norms = [row_norm(r, d_inv) for r in rows]
    c4 = tuple(float(v) for v in c) + (0.0,) * (4 - n)
    res = solve_lp_prepared(c4, d_inv, rows, g, norms, n)
    return res if res.x is None else LpResult(res.x[:n], res.status, res.active)


def solve_lp_prepared(
    c: tuple[float, float, float, float],
    d_inv: tuple[float, float, float, float],
    rows: Sequence[tuple[float, float, float, float]],
    g: Sequence[float],
    norms: Sequence[float],
    n: int = 4,
) -> LpResult:
    """:func:`solve_lp` on prepared data (as :func:`solve_prepared`); ``x`` has 4 entries."""
    best = None
    for eps in LP_REGULARISATIONS:
        res = solve_prepared(d_inv, tuple(v / eps for v in c), rows, g, norms, n)
        if res.status == "infeasible":
            return LpResult(None, "infeasible")
        if res.x is None:
            continue
        best = res
        if certifies_lp_optimum(c, [rows[i] for i in res.active]):
            return LpResult(res.x, "optimal", res.active)
    if best is None:
        return LpResult(None, "infeasible")
    return LpResult(best.x, "uncertified", best.active)


def certifies_lp_optimum(
    c: Sequence[float], active_rows: Sequence[tuple[float, float, float, float]]
) -> bool:
    """LP duality: a feasible point of ``min c' x  s.t.  G x >= g`` at which ``active_rows`` are tight is
    optimal when ``c = sum mu_i row_i`` with every ``mu_i >= 0``. True when that holds (4-tuples; the rows
    linearly independent, as the active-set method keeps them)."""
    c0, c1, c2, c3 = c
    if not active_rows:
        return c0 == c1 == c2 == c3 == 0.0
    rhs = [a0 * c0 + a1 * c1 + a2 * c2 + a3 * c3 for a0, a1, a2, a3 in active_rows]
    mu = _solve_gram(active_rows, (1.0, 1.0, 1.0, 1.0), rhs)
    if mu is None or min(mu) < -1e-12 * max(1.0, max(abs(v) for v in mu)):
        return False
    s0, s1, s2, s3 = _combine(mu, active_rows)
    tol = 1e-9 * max(1.0, abs(c0), abs(c1), abs(c2), abs(c3))
    return abs(s0 - c0) <= tol and abs(s1 - c1) <= tol and abs(s2 - c2) <= tol and abs(s3 - c3) <= tol
