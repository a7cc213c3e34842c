"""The exact dual active-set solver: against brute-force KKT enumeration, scipy's LP, and its own guards."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from scipy.optimize import linprog

from swarm_runtime.control import active_set
from swarm_runtime.control.active_set import certify_active_set, guess_active_set, solve_lp, solve_qp


def _enumerate(d, q, G, g, tol=1e-9):
    """Brute force: every set of <= n linearly independent rows held tight; the feasible KKT point with
    non-negative multipliers of least cost (an independent reference, exponential and slow)."""
    d, q, G, g = (np.asarray(v, dtype=float) for v in (d, q, G, g))
    n, m = d.size, g.size
    d_inv = 1.0 / d
    x_free = -q * d_inv
    best, best_cost = None, math.inf
    for k in range(0, n + 1):
        for rows in itertools.combinations(range(m), k):
            if k:
                N = G[list(rows)]
                M = (N * d_inv) @ N.T
                if abs(np.linalg.det(M)) < 1e-12:
                    continue
                nu = np.linalg.solve(M, g[list(rows)] - N @ x_free)
                if np.any(nu < -tol):
                    continue
                x = x_free + d_inv * (N.T @ nu)
            else:
                x = x_free
            if np.all(G @ x - g >= -tol * (1 + np.abs(g))):
                cost = 0.5 * x @ (d * x) + q @ x
                if cost < best_cost:
                    best, best_cost = x, cost
    return best


def _random_qp(rng, n, m, feasible_point=True):
    d = rng.uniform(0.05, 3.0, n)
    q = rng.normal(size=n) * 2.0
    G = rng.normal(size=(m, n))
    if feasible_point:
        x0 = rng.normal(size=n)
        g = G @ x0 - rng.uniform(0.0, 1.0, m)  # x0 is feasible
    else:
        g = rng.normal(size=m) * 2.0
    return d, q, G, g


@pytest.mark.parametrize("n", [1, 2, 3, 4])
def test_solve_qp_matches_enumeration(n):
    rng = np.random.default_rng(100 + n)
    infeasible = feasible = 0
    for trial in range(250):
        m = int(rng.integers(0, 9))
        d, q, G, g = _random_qp(rng, n, m, feasible_point=trial % 2 == 0)
        res = solve_qp(d, q, G.tolist(), g.tolist())
        ref = _enumerate(d, q, G, g)
        if ref is None:
            # No KKT point: the rows are infeasible (the QP is strictly convex). Cross-check with an LP.
            lp = linprog(np.zeros(n), A_ub=-G, b_ub=-g, bounds=[(None, None)] * n, method="highs")
            assert lp.status == 2, (d, q, G, g)
            assert res.status == "infeasible" and res.x is None and not res.found
            infeasible += 1
            continue
        assert res.found, (res, d, q, G, g)
        assert np.max(np.abs(np.array(res.x) - ref)) <= 1e-9 * (1 + np.max(np.abs(ref)))
        # The active set and its multipliers are a KKT certificate.
        assert all(v >= -1e-12 for v in res.multipliers)
        grad = d * np.array(res.x) + q
        combo = sum((mu * G[i] for i, mu in zip(res.active, res.multipliers, strict=True)), np.zeros(n))
        assert np.allclose(grad, combo, atol=1e-8 * (1 + np.max(np.abs(grad))))
        feasible += 1
    assert feasible > 100 and infeasible >= 5


def test_solve_qp_degenerate_and_parallel_rows():
    # Duplicated, opposite and nearly parallel rows, and a vertex where more rows are tight than
    # there are variables.
    d, q = [1.0, 1.0, 0.1], [-2.0, -2.0, 0.5]
    G = [
        [1.0, 0.0, 0.0],
        [-1.0, 0.0, 0.0],
        [1.0, 0.0, 0.0],
        [0.0, -1.0, 0.0],
        [1.0, 1e-7, 0.0],
        [-1.0, -1.0, 0.0],
    ]
    g = [0.0, -1.0, 0.0, -1.0, 0.0, -1.5]
    res = solve_qp(d, q, G, g)
    ref = _enumerate(d, q, G, g)
    assert res.found
    assert np.allclose(res.x, ref, atol=1e-9)
    # Rows x <= 1 and x >= 1 + 1e-3: infeasible, and said so.
    res = solve_qp([1.0], [0.0], [[-1.0], [1.0]], [-1.0, 1.0 + 1e-3])
    assert res.status == "infeasible"
    # An all-zero row asking 0 >= 1.
    assert solve_qp([1.0, 1.0], [0.0, 0.0], [[0.0, 0.0]], [1.0]).status == "infeasible"
    # ... and one asking 0 >= -1 is harmless.
    assert solve_qp([1.0, 1.0], [1.0, 0.0], [[0.0, 0.0]], [-1.0]).x == pytest.approx((-1.0, 0.0))


def test_three_rows_spanning_a_plane_in_three_variables():
    """Regression (seen on a drifting 8-neighbour sequence): a CBF distance row nearly parallel to a
    speed-polygon side (sin^2 of the angle 3e-7), then a second side; all three have no omega
    component, so the third depends on the first two, but round-off in the step direction said it did
    not. The method must stop with 'infeasible' (the rows are), not fail."""
    x, y = 0.16281056932276872, -0.39368026334991885
    sides = 8
    normals = [((2 * k + 1) * math.pi / sides) for k in range(sides)]
    offset = 0.1 * math.cos(math.pi / sides)
    G = [[-2 * x, -2 * y, 0.0]] + [[-math.cos(a), -math.sin(a), 0.0] for a in normals]
    G += [[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]]
    g = [2.0 * 0.0685 + 0.1 * 2 * math.hypot(x, y) + 0.05] + [-offset] * sides + [-1.0, -1.0]
    d = [2.0, 2.0, 0.1]
    q = [-0.168, -0.036, 0.0]
    res = solve_qp(d, q, G, g)
    lp = linprog(np.zeros(3), A_ub=-np.array(G), b_ub=-np.array(g), bounds=[(None, None)] * 3, method="highs")
    if lp.status == 2:
        assert res.status == "infeasible"
    else:
        assert res.found and np.allclose(res.x, _enumerate(d, q, np.array(G), np.array(g)), atol=1e-9)


def test_certify_is_sound_for_any_guess():
    """Whatever rows are guessed, certify returns the exact optimum or None; the true active set
    certifies."""
    rng = np.random.default_rng(7)
    accepted = 0
    for _ in range(200):
        n = int(rng.integers(2, 5))
        d, q, G, g = _random_qp(rng, n, int(rng.integers(1, 8)))
        ref = _enumerate(d, q, G, g)
        exact = solve_qp(d, q, G.tolist(), g.tolist())
        assert certify_active_set(d, q, G.tolist(), g.tolist(), exact.active) == pytest.approx(
            exact.x, abs=1e-9
        )
        for _ in range(5):
            k = int(rng.integers(0, min(n, g.size) + 1))
            guess = sorted(rng.choice(g.size, size=k, replace=False).tolist())
            x = certify_active_set(d, q, G.tolist(), g.tolist(), guess)
            if x is not None:
                accepted += 1
                assert np.max(np.abs(np.array(x) - ref)) <= 1e-9 * (1 + np.max(np.abs(ref)))
    assert accepted > 100


def test_guess_active_set_keeps_the_largest_clear_multipliers():
    assert guess_active_set([0.0, 3.0, 1e-9, 2.0, 0.5, 1.0], 3) == [1, 3, 5]
    assert guess_active_set([0.0, -2.0, 1e-8], 3) == []  # negative or noise-sized: not active
    assert guess_active_set([], 3) == []


@pytest.mark.parametrize("n", [2, 3, 4])
def test_solve_lp_matches_highs(n):
    rng = np.random.default_rng(200 + n)
    checked = 0
    for _ in range(150):
        m = int(rng.integers(n + 1, 12))
        G = rng.normal(size=(m, n))
        x0 = rng.normal(size=n)
        g = G @ x0 - rng.uniform(0.0, 1.0, m)
        # Bounded: c is a positive combination of some rows, so c'x is bounded below on them.
        c = rng.uniform(0.1, 1.0, n) @ G[:n] if m >= n else G[0]
        lp = linprog(c, A_ub=-G, b_ub=-g, bounds=[(None, None)] * n, method="highs")
        if lp.status != 0:
            continue
        res = solve_lp(c.tolist(), G.tolist(), g.tolist())
        assert res.status in ("optimal", "uncertified")
        assert np.all(G @ np.array(res.x) - g >= -1e-8)
        if res.found:
            assert c @ np.array(res.x) == pytest.approx(lp.fun, abs=1e-8 * (1 + abs(lp.fun)))
            checked += 1
        else:  # within the regularisation's bound of the optimum
            assert c @ np.array(res.x) <= lp.fun + 1e-6 * (1 + np.dot(res.x, res.x))
    assert checked > 100


def test_solve_lp_infeasible():
    assert solve_lp([1.0], [[1.0], [-1.0]], [1.0, -0.5]).status == "infeasible"


def test_input_errors():
    with pytest.raises(ValueError, match="1 to 4"):
        solve_qp([1.0] * 5, [0.0] * 5, [], [])
    with pytest.raises(ValueError, match="> 0"):
        solve_qp([1.0, 0.0], [0.0, 0.0], [], [])
    with pytest.raises(ValueError, match="entries"):
        solve_qp([1.0, 1.0], [0.0, 0.0], [[1.0]], [0.0])
    with pytest.raises(ValueError, match="rows"):
        solve_qp([1.0, 1.0], [0.0, 0.0], [[1.0, 0.0]], [0.0, 1.0])


def test_iteration_guard_reports_and_never_returns_a_point():
    d, q, G, g = [1.0, 1.0], [-3.0, -3.0], [[-1.0, 0.0], [0.0, -1.0]], [-1.0, -1.0]  # two rows to add
    assert solve_qp(d, q, G, g).found
    capped = solve_qp(d, q, G, g, max_iterations=1)
    assert capped.status == "iteration_limit" and capped.x is None


def test_pad_rows_and_norms():
    rows = active_set.pad_rows([[1.0, 2.0]], 2)
    assert rows == [(1.0, 2.0, 0.0, 0.0)]
    assert active_set.row_norm(rows[0], (0.5, 2.0, 1.0, 1.0)) == pytest.approx(math.sqrt(0.5 + 8.0))
