"""The FOV CBF QP (eqs. 3-11): the equations, the solver against an exact reference, a closed loop."""

from __future__ import annotations

import dataclasses
import math
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import linprog, minimize, nnls

from swarm_runtime.control import active_set
from swarm_runtime.control import cbf as cbf_mod
from swarm_runtime.control.barrier import (
    barrier_gradient_norms,
    class_k,
    constraint_matrix,
    constraint_rhs,
    distance_barrier,
    distance_row,
    fov_barrier,
    fov_margin,
    neighbor_rows,
    speed_polygon,
    worst_case_neighbor_term,
)
from swarm_runtime.control.cbf import CbfParams, FovCbf
from swarm_runtime.control.frames import in_fov, integrate_body_velocity, vector_world_to_body, world_to_body
from swarm_runtime.control.relaxation import RELAX_MARGIN
from swarm_runtime.errors import ParameterError

sys.path.insert(0, str(Path(__file__).resolve().parent))
import cbf_reference as ref  # noqa: E402

# ------------------------------------------------------------------------------------------ helpers


def _random_neighbors(
    rng, n: int, inside_deg: float = 55.0, first_id: int = 0
) -> list[tuple[int, float, float]]:
    """``n`` neighbours, mostly within +-inside_deg of the body x axis, 0.45-4 m away; a few anywhere."""
    out = []
    ids = rng.permutation(50)[:n] + first_id
    for j in ids:
        bearing = rng.uniform(-inside_deg, inside_deg) if rng.random() < 0.9 else rng.uniform(-180, 180)
        d = rng.uniform(0.45, 4.0)
        b = math.radians(bearing)
        out.append((int(j), float(d * math.cos(b)), float(d * math.sin(b))))
    return out


def _random_u_des(rng, p: CbfParams) -> np.ndarray:
    """Desired inputs from well inside to far beyond the speed limits."""
    scale = rng.choice([0.3, 1.0, 3.0, 30.0])
    v = rng.normal(size=2) * p.v_max * scale
    w = rng.normal() * p.omega_max * scale
    if rng.random() < 0.1:
        w = 0.0
    return np.array([v[0], v[1], w])


PARAM_SETS = [
    CbfParams(),  # the paper's
    CbfParams(beta_deg=60.0, safe_distance=0.8, v_max=0.3, omega_max=0.5, gamma_f=2.0, gamma_s=1.0),
    CbfParams(beta_deg=140.0, v_max=0.2, max_neighbors=3, H=(2.0, 0.5, 0.2)),
    CbfParams(beta_deg=100.0, max_neighbors=8, H=(1.0, 1.0, 1.0), speed_polygon_sides=12, gamma_f=0.5),
    CbfParams(beta_deg=90.0, v_max=0.05, omega_max=2.0, speed_polygon_sides=6, gamma_s=4.0),
]

# ------------------------------------------------------------------------------------------ the equations


def test_fov_barrier_is_eq3():
    rng = np.random.default_rng(0)
    for beta in (30.0, 100.0, 170.0):
        t = math.tan(math.radians(beta) / 2)
        xs, ys = rng.uniform(-4, 4, 50), rng.uniform(-4, 4, 50)
        h_arrays = np.column_stack(fov_barrier(xs, ys, t, 0.5))  # the same function on arrays
        for k in range(50):
            h = fov_barrier(float(xs[k]), float(ys[k]), t, 0.5)
            assert h == pytest.approx(ref.barrier(xs[k], ys[k], ref.RefParams(beta_deg=beta)), abs=1e-12)
            assert h_arrays[k] == pytest.approx(h, abs=1e-15)
            # h3 is the distance barrier alone (what ranks the proximity drones), exactly.
            assert distance_barrier(float(xs[k]), float(ys[k]), 0.5) == h[2]


def test_gradient_norms_class_k_rhs_margin():
    rng = np.random.default_rng(1)
    p = CbfParams(gamma_f=1.7, gamma_s=2.3, v_max=0.13)
    rp = ref.ref_params(p)
    t = p.half_fov_tan
    xs, ys = rng.uniform(-4, 4, 40), rng.uniform(-4, 4, 40)
    A_all, b_all, h_all = neighbor_rows(xs, ys, p)
    assert A_all.shape == (40, 3, 3) and b_all.shape == (40, 3) and h_all.shape == (40, 3)
    margins_all = fov_margin(fov_barrier(xs, ys, t, p.safe_distance), barrier_gradient_norms(xs, ys, t))
    for k in range(40):
        x, y = float(xs[k]), float(ys[k])
        h = fov_barrier(x, y, t, p.safe_distance)
        norms = barrier_gradient_norms(x, y, t)
        g = ref.barrier_grad(x, y, rp)
        assert norms == pytest.approx(np.linalg.norm(g, axis=1), abs=1e-12)
        assert class_k(h, p.gamma_f, p.gamma_s) == pytest.approx(
            [1.7 * h[0] ** 3, 1.7 * h[1] ** 3, 2.3 * h[2]], abs=1e-12
        )
        G, b = ref.cbf_rows(x, y, rp)
        assert constraint_rhs(h, norms, p) == pytest.approx(b, abs=1e-12)
        assert np.array(constraint_matrix(x, y, t)) == pytest.approx(G, abs=1e-12)
        assert fov_margin(h, norms) == pytest.approx(ref.margin(x, y, rp), abs=1e-12)
        assert worst_case_neighbor_term(norms, 0.13) == pytest.approx([0.13 * v for v in norms])
        # The stacked arrays are the same functions evaluated on arrays.
        assert A_all[k] == pytest.approx(G, abs=1e-12)
        assert b_all[k] == pytest.approx(b, abs=1e-12)
        assert h_all[k] == pytest.approx(h, abs=1e-12)
        assert margins_all[k] == pytest.approx(fov_margin(h, norms), abs=1e-12)


def test_speed_polygon_geometry():
    for sides in (3, 6, 8, 12):
        normals, offset = speed_polygon(0.1, sides)
        assert normals.shape == (sides, 2)
        assert np.allclose(np.linalg.norm(normals, axis=1), 1.0)
        # Vertices: intersections of consecutive edges lie on the circle, one of them on +x.
        verts = []
        for k in range(sides):
            A = np.array([normals[k - 1], normals[k]])
            verts.append(np.linalg.solve(A, [offset, offset]))
        verts = np.array(verts)
        assert np.allclose(np.linalg.norm(verts, axis=1), 0.1)
        assert np.min(np.linalg.norm(verts - [0.1, 0.0], axis=1)) < 1e-12
        # The same polygon as the reference's.
        G, b = ref.limit_rows(ref.RefParams(v_max=0.1, sides=sides))
        for v in verts:
            assert np.all(G[:sides] @ np.array([v[0], v[1], 0.0]) - b[:sides] >= -1e-12)


def _h_of(pose_i, p_j, t, D):
    x, y = world_to_body(pose_i, p_j)
    return np.array([t * x + y, t * x - y, x * x + y * y - D * D])


def test_eq10_against_finite_differences_of_the_kinematics():
    """h_dot along the true motion = A_c u + grad h . (iR_w v_j), for random poses, inputs and v_j."""
    rng = np.random.default_rng(2)
    eps = 1e-4
    for _ in range(300):
        beta = float(rng.uniform(20, 170))
        t = math.tan(math.radians(beta) / 2)
        pose = (float(rng.uniform(-5, 5)), float(rng.uniform(-5, 5)), float(rng.uniform(-math.pi, math.pi)))
        pj = np.array(pose[:2]) + rng.uniform(-4, 4, 2)
        u = rng.normal(size=3) * np.array([0.5, 0.5, 2.0])
        vj = rng.normal(size=2) * 0.5
        h_plus = _h_of(integrate_body_velocity(pose, u, eps), pj + eps * vj, t, 0.5)
        h_minus = _h_of(integrate_body_velocity(pose, u, -eps), pj - eps * vj, t, 0.5)
        fd = (h_plus - h_minus) / (2 * eps)
        x, y = world_to_body(pose, pj)
        A = np.array(constraint_matrix(x, y, t))
        grad = np.array([[t, 1.0], [t, -1.0], [2 * x, 2 * y]])
        vj_body = np.array(vector_world_to_body(pose[2], vj))
        model = A @ u + grad @ vj_body
        assert fd == pytest.approx(model, rel=1e-6, abs=1e-7)


def test_worst_case_neighbor_motion():
    """min over ||v_j|| <= v_max of h_dot = A_c u - v_max ||grad h||, checked on sampled directions."""
    rng = np.random.default_rng(3)
    eps = 1e-4
    angles = np.linspace(0, 2 * math.pi, 721)[:-1]
    for _ in range(40):
        p = CbfParams(beta_deg=float(rng.uniform(30, 160)), v_max=float(rng.uniform(0.05, 0.5)))
        t = p.half_fov_tan
        pose = (float(rng.uniform(-5, 5)), float(rng.uniform(-5, 5)), float(rng.uniform(-math.pi, math.pi)))
        pj = np.array(pose[:2]) + rng.uniform(-4, 4, 2)
        u = rng.normal(size=3) * np.array([0.3, 0.3, 1.0])
        x, y = world_to_body(pose, pj)
        Au = np.array(constraint_matrix(x, y, t)) @ u
        worst = np.array(worst_case_neighbor_term(barrier_gradient_norms(x, y, t), p.v_max))
        pose_p = integrate_body_velocity(pose, u, eps)
        pose_m = integrate_body_velocity(pose, u, -eps)

        def fd(vj, pose_p=pose_p, pose_m=pose_m, pj=pj, t=t, D=p.safe_distance):
            return (_h_of(pose_p, pj + eps * vj, t, D) - _h_of(pose_m, pj - eps * vj, t, D)) / (2 * eps)

        full = np.array([fd(p.v_max * np.array([math.cos(a), math.sin(a)])) for a in angles])
        slower = np.array([fd(p.v_max * rng.random() * np.array([math.cos(a), math.sin(a)])) for a in angles])
        bound = Au - worst
        scale = 1.0 + np.abs(Au) + worst
        # Never below the bound, at any speed up to v_max ...
        assert np.all(full.min(axis=0) >= bound - 1e-6 * scale)
        assert np.all(slower.min(axis=0) >= bound - 1e-6 * scale)
        # ... and at full speed within the direction sampling's resolution (half a step) of it.
        assert np.all(full.min(axis=0) <= bound + worst * (1 - math.cos(math.pi / 720)) + 1e-6 * scale)
        # The bound is the CBF row: A_c u >= -alpha + worst  <=>  h_dot_worst >= -alpha.
        h = fov_barrier(x, y, t, p.safe_distance)
        rhs = constraint_rhs(h, barrier_gradient_norms(x, y, t), p)
        assert rhs == pytest.approx(-np.array(class_k(h, p.gamma_f, p.gamma_s)) + worst)


# ------------------------------------------------------------------------------------------ the solver


def _lexicographic_relaxation(nb, u_des, rp: ref.RefParams) -> tuple[float, np.ndarray | None]:
    """The documented relaxation, independently: the least uniform loosening ``delta`` of every CBF row
    that makes the speed-limited QP feasible (scipy's LP), then the exact QP with the rows loosened by
    ``delta + RELAX_MARGIN`` (the reference enumeration)."""
    sel = ref.select(nb, rp)
    G, b = ref.all_rows(sel, rp)
    k = 3 * len(sel)
    # Variables (vx, vy, omega, delta): minimise delta s.t. G_cbf u + delta >= b_cbf, G_lim u >= b_lim.
    A_ub = np.zeros((G.shape[0], 4))
    A_ub[:, :3] = -G
    A_ub[:k, 3] = -1.0
    res = linprog([0, 0, 0, 1], A_ub=A_ub, b_ub=-b, bounds=[(None, None)] * 3 + [(0, None)], method="highs")
    assert res.status == 0
    delta = float(res.x[3])
    b_loose = b.copy()
    b_loose[:k] -= delta + RELAX_MARGIN
    u, feasible = ref.solve_qp(G, b_loose, rp.H, u_des)
    return delta, (u if feasible else None)


def test_reference_is_itself_exact():
    """Check the enumeration reference against a general NLP solver (SLSQP) on random CBF problems."""
    rng = np.random.default_rng(8)
    checked = 0
    for k in range(60):
        p = PARAM_SETS[k % len(PARAM_SETS)]
        rp = ref.ref_params(p)
        nb = _random_neighbors(rng, int(rng.integers(1, 7)))
        u_des = _random_u_des(rng, p)
        u_ref, feasible, _ = ref.reference_solve(nb, u_des, rp)
        if not feasible:
            continue
        G, b = ref.all_rows(ref.select(nb, rp), rp)
        H = np.asarray(p.H)
        res = minimize(
            lambda u, u_des=u_des, H=H: float((u - u_des) @ (H * (u - u_des))),
            np.zeros(3),
            jac=lambda u, u_des=u_des, H=H: 2 * H * (u - u_des),
            method="SLSQP",
            constraints=[{"type": "ineq", "fun": lambda u, G=G, b=b: G @ u - b, "jac": lambda u, G=G: G}],
            options={"ftol": 1e-15, "maxiter": 1000},
        )
        if not res.success or ref.max_violation(res.x, nb, rp) > 1e-8:
            continue
        assert np.max(np.abs(res.x - u_ref)) < 1e-5, (nb, u_des.tolist(), res.x, u_ref)
        assert ref.max_violation(u_ref, nb, rp) < 1e-9
        checked += 1
    assert checked >= 20


def test_solve_matches_exact_reference():
    """>= 500 random problems: the exact optimum where feasible, a valid relaxation where not."""
    rng = np.random.default_rng(4)
    n_problems = 0
    n_feasible = n_infeasible = 0
    relaxed_but_feasible = []
    optimal_but_infeasible = []
    worst_err = 0.0
    for p in PARAM_SETS:
        solver = FovCbf(p)  # one persistent instance per parameter set: warm starts as on a drone
        uniform_solver = FovCbf(dataclasses.replace(p, relaxation="uniform"))
        rp = ref.ref_params(p)
        for _ in range(140):
            n = int(rng.integers(0, 9))
            nb = _random_neighbors(rng, n)
            u_des = _random_u_des(rng, p)
            res = solver.solve(nb, u_des)
            uniform = uniform_solver.solve(nb, u_des)
            assert uniform.u == res.u or res.status == "relaxed"  # the relaxations differ only when relaxed
            if res.status == "relaxed":  # safety-first, the default: the contract's answer
                want = ref.reference_contract(nb, [], u_des, rp, "safety-first")
                assert want.status == "relaxed" and want.u is not None
                assert res.slack_distance == pytest.approx(want.slack_distance, abs=1e-6)
                assert res.slack_fov == pytest.approx(want.slack_fov, abs=1e-6)
                assert res.max_slack == max(res.slack_fov, res.slack_distance)
                assert np.max(np.abs(np.array(res.u) - want.u)) <= 1e-5, (p, nb, u_des.tolist(), res, want)
            res = uniform
            u_ref, feasible, used_ref = ref.reference_solve(nb, u_des, rp)
            n_problems += 1
            u = np.array(res.u)
            assert np.all(np.isfinite(u))
            assert res.solve_us > 0
            # The selection and the reported h.
            assert list(res.used) == used_ref
            by_id = {j: (x, y) for j, x, y in nb}
            assert [row[0] for row in res.h] == used_ref
            for j, h1, h2, h3 in res.h:
                assert (h1, h2, h3) == pytest.approx(ref.barrier(*by_id[j], rp), abs=1e-12)
            if feasible:
                n_feasible += 1
                if res.status in ("optimal", "unconstrained"):
                    assert res.status == ("optimal" if used_ref else "unconstrained")
                    err = float(np.max(np.abs(u - u_ref)))
                    worst_err = max(worst_err, err)
                    assert err <= 1e-5, (p, nb, u_des.tolist(), res.u, u_ref.tolist())
                    assert res.max_slack == 0.0
                else:
                    assert res.status == "relaxed", (res.status, p, nb, u_des.tolist())
                    relaxed_but_feasible.append((p, nb, u_des.tolist()))
            else:
                n_infeasible += 1
                assert used_ref, "without neighbours the speed set is never empty"
                if res.status != "relaxed":
                    optimal_but_infeasible.append((res.status, p, nb, u_des.tolist(), res.u))
                    continue
                assert ref.max_violation(u, nb, rp, speed_only=True) <= 1e-7
                assert abs(u[2]) <= p.omega_max + 1e-7
                # It is the optimum of the documented relaxation (least uniform loosening, then the QP).
                delta_ref, u_relaxed = _lexicographic_relaxation(nb, u_des, rp)
                assert res.max_slack == pytest.approx(delta_ref, abs=1e-6)
                assert u_relaxed is not None
                assert np.max(np.abs(u - u_relaxed)) <= 1e-5, (p, nb, u_des.tolist(), res.u, u_relaxed)
    assert n_problems >= 500
    assert n_feasible > 300 and n_infeasible > 50, (n_feasible, n_infeasible)
    # The hard QP reported infeasible although it is not: never (the dual active-set method decides).
    assert not relaxed_but_feasible, relaxed_but_feasible
    assert not optimal_but_infeasible, optimal_but_infeasible
    assert worst_err <= 1e-5


def _kkt_certified(u, u_des, nb, rp: ref.RefParams, tol: float = 1e-7) -> bool:
    """True when ``u`` is feasible and carries nonnegative KKT multipliers on its active rows."""
    G, b = ref.all_rows(ref.select(nb, rp), rp)
    norms = np.linalg.norm(G, axis=1)
    G, b = G / norms[:, None], b / norms
    u = np.asarray(u, dtype=float)
    slack = G @ u - b
    if slack.min() < -tol:
        return False
    grad = 2.0 * np.asarray(rp.H) * (u - np.asarray(u_des, dtype=float))
    active = slack <= tol
    if not active.any():
        return bool(np.max(np.abs(grad)) <= tol)
    lam, resid = nnls(G[active].T, grad)
    return bool(resid <= tol * (1.0 + np.linalg.norm(grad)))


def _realistic_problems(rng, n: int, count: int, p: CbfParams):
    """As on a drone: every neighbour inside the FOV, 0.8-4 m away; u* a saturated heading, no yaw."""
    half = math.radians(p.beta_deg) / 2.0
    out = []
    for _ in range(count):
        nb = []
        for j in range(n):
            bearing, d = rng.uniform(-0.9 * half, 0.9 * half), rng.uniform(0.8, 4.0)
            nb.append((j + 1, float(d * math.cos(bearing)), float(d * math.sin(bearing))))
        heading, speed = rng.uniform(-math.pi, math.pi), rng.uniform(0.0, 3.0 * p.v_max)
        out.append((nb, np.array([speed * math.cos(heading), speed * math.sin(heading), 0.0])))
    return out


def test_solve_long_warm_started_sequences():
    """Thousands of realistic problems through one persistent instance per size (warm starts from the
    previous, unrelated problem): every "optimal" answer is the exact optimum; "relaxed" only when the
    hard QP is infeasible (rare exceptions allowed, as above)."""
    p = CbfParams()
    rp = ref.ref_params(p)
    wrong, relaxed_but_feasible, n_feasible = [], [], 0
    for n in (3, 4, 5, 6, 7, 8):
        rng = np.random.default_rng(7 + n)
        solver = FovCbf(p)
        for nb, u_des in _realistic_problems(rng, n, 1000, p):
            res = solver.solve(nb, u_des)
            assert res.status in ("optimal", "relaxed"), res
            if res.status == "optimal":
                n_feasible += 1
                if not _kkt_certified(res.u, u_des, nb, rp):
                    u_ref, feasible, _ = ref.reference_solve(nb, u_des, rp)
                    err = math.inf if not feasible else float(np.max(np.abs(np.array(res.u) - u_ref)))
                    if err > 1e-5:
                        wrong.append(
                            (n, nb, u_des.tolist(), res.u, None if u_ref is None else u_ref.tolist())
                        )
            else:
                u_ref, feasible, _ = ref.reference_solve(nb, u_des, rp)
                if feasible:
                    n_feasible += 1
                    relaxed_but_feasible.append((n, nb, u_des.tolist()))
    assert not wrong, wrong
    assert not relaxed_but_feasible, relaxed_but_feasible


def test_closed_loop_sequences_are_exact_on_every_path():
    """As on a drone at 50 Hz: the command found is applied, neighbours move at up to v_max, and the
    problems change a little each tick. Most answers then come from the hot start (the last active set,
    certified again); OSQP and the exact dual active-set method take the rest. Every answer is the exact
    optimum, whichever step found it."""
    p = CbfParams()
    rp = ref.ref_params(p)
    rng = np.random.default_rng(21)
    dt, half = 0.02, math.radians(p.beta_deg) / 2.0
    found_by: dict[str, int] = {}
    wrong = []
    for n in (1, 3, 5, 8):
        solver = FovCbf(p)
        for _ in range(3):
            pos = [
                (d * math.cos(b), d * math.sin(b))
                for b, d in zip(
                    rng.uniform(-0.8 * half, 0.8 * half, n), rng.uniform(0.8, 3.5, n), strict=True
                )
            ]
            heads = rng.uniform(-math.pi, math.pi, n)
            goal, speed = rng.uniform(-math.pi, math.pi), rng.uniform(0.5, 3.0) * p.v_max
            for _ in range(150):
                nb = [(j + 1, x, y) for j, (x, y) in enumerate(pos)]
                u_des = np.array([speed * math.cos(goal), speed * math.sin(goal), 0.3 * rng.normal()])
                res = solver.solve(nb, u_des)
                found_by[res.solver] = found_by.get(res.solver, 0) + 1
                if res.status == "optimal" and not _kkt_certified(res.u, u_des, nb, rp):
                    u_ref, feasible, _ = ref.reference_solve(nb, u_des, rp)
                    if not feasible or np.max(np.abs(np.array(res.u) - u_ref)) > 1e-5:
                        wrong.append((n, nb, u_des.tolist(), res))
                if res.status == "relaxed":
                    assert not ref.reference_solve(nb, u_des, rp)[1], (nb, u_des.tolist())
                vx, vy, om = res.u
                c, s = math.cos(-om * dt), math.sin(-om * dt)
                heads = heads + rng.normal(0.0, 0.1, n)
                moved = []
                for (x, y), a in zip(pos, heads, strict=True):
                    x, y = x + (p.v_max * math.cos(a) - vx) * dt, y + (p.v_max * math.sin(a) - vy) * dt
                    moved.append((c * x - s * y, s * x + c * y))
                pos = moved
                goal += rng.normal(0.0, 0.05)
    assert not wrong, wrong[:3]
    total = sum(found_by.values())
    assert found_by.get("hot-start", 0) > 0.5 * total, found_by
    assert found_by.get("osqp", 0) > 0, found_by


def _hard_qp_data(p: CbfParams, nb, u_des):
    """FovCbf's hard QP ``min 1/2 u'Pu + q'u, l <= A u <= u`` built from the public functions (all
    selected neighbours' rows, then the speed polygon, then the yaw-rate row)."""
    chosen = FovCbf(p).select(nb)
    xs = np.array([c[2] for c in chosen])
    ys = np.array([c[3] for c in chosen])
    A_all, b_all, _ = neighbor_rows(xs, ys, p)
    A_c = A_all.reshape(-1, 3)
    lo_c = b_all.reshape(-1)
    normals, offset = speed_polygon(p.v_max, p.speed_polygon_sides)
    sides = normals.shape[0]
    A = np.vstack((A_c, np.column_stack((normals, np.zeros(sides))), [[0.0, 0.0, 1.0]]))
    lower = np.concatenate((lo_c, np.full(sides, -np.inf), [-p.omega_max]))
    upper = np.concatenate((np.full(lo_c.size, np.inf), np.full(sides, offset), [p.omega_max]))
    H = np.asarray(p.H)
    return 2.0 * H, -2.0 * H * np.asarray(u_des, dtype=float), A, lower, upper


def _polish(P_diag, q, A, lower, upper, y):
    """FovCbf's step 2 on a problem ``lower <= A x <= upper``: the rows OSQP's multipliers ``y`` mark as
    active (y < 0: lower bound, y > 0: upper bound), held tight by the certified polish."""
    G, g, mult = [], [], []
    for i in range(A.shape[0]):
        if np.isfinite(lower[i]):
            G.append(A[i].tolist())
            g.append(float(lower[i]))
            mult.append(float(-y[i]))
        if np.isfinite(upper[i]):
            G.append((-A[i]).tolist())
            g.append(float(-upper[i]))
            mult.append(float(y[i]))
    x = active_set.certify_active_set(P_diag.tolist(), q.tolist(), G, g, active_set.guess_active_set(mult, 3))
    return None if x is None else np.array(x)


def test_polish_never_certifies_a_non_optimum_rank_deficient_guess():
    """The polish must return None or the exact optimum, whatever active set the multipliers suggest.

    Found in a warm-started sequence (benchmarks' problem set, 5 neighbours, problem 301): ADMM's
    iterate marks 4 rows active (2 CBF rows, 2 speed-polygon sides) in a 3-variable problem. Their KKT
    matrix is singular (rank 3, cond ~5e16), the solve returns multipliers ~1e12 whose signs happen to be
    right, and x* is feasible; but the "active" rows are not tight (residual up to 0.06), so x* is not the
    optimum: it is 0.065 m/s away from it. Complementary slackness (A_k x* = b_k) must be checked.
    """
    p = CbfParams()
    nb = [
        (1, 1.7651209195038453, -0.29715431900979417),
        (2, 1.6341613072972043, 1.545659049555767),
        (3, 2.18349985337672, 0.1976318457883255),
        (4, 2.4218750358448387, 1.8235876454115154),
        (5, 1.9624981538300998, -1.897864239710988),
    ]
    u_des = np.array([0.18430653367265085, -0.19126536293770757, 0.0])
    P_diag, q, A, lower, upper = _hard_qp_data(p, nb, u_des)
    y = np.zeros(A.shape[0])
    y[[1, 3]] = -1.0  # lower bounds of two CBF rows
    y[[18, 19]] = 1.0  # upper bounds of two speed-polygon sides
    u_ref, feasible, _ = ref.reference_solve(nb, u_des, ref.ref_params(p))
    assert feasible
    x = _polish(P_diag, q, A, lower, upper, y)
    assert x is None or np.max(np.abs(x - u_ref)) <= 1e-8, (x, u_ref)


def test_polish_is_sound_on_random_active_set_guesses():
    """Certified => optimal, for many guessed active sets (1-5 rows near the optimum, right signs)."""
    p = CbfParams()
    rp = ref.ref_params(p)
    rng = np.random.default_rng(9)
    accepted = 0
    for _ in range(150):
        nb, u_des = _realistic_problems(rng, int(rng.integers(1, 6)), 1, p)[0]
        u_ref, feasible, _ = ref.reference_solve(nb, u_des, rp)
        if not feasible:
            continue
        P_diag, q, A, lower, upper = _hard_qp_data(p, nb, u_des)
        Ax = A @ u_ref
        near = np.nonzero((np.abs(Ax - lower) < 0.05) | (np.abs(Ax - upper) < 0.05))[0]
        if near.size == 0:
            continue
        for _ in range(20):
            rows = rng.choice(near, size=int(rng.integers(1, min(5, near.size) + 1)), replace=False)
            y = np.zeros(A.shape[0])
            for r in rows:
                y[r] = rng.uniform(0.1, 3.0) * (
                    -1.0 if abs(Ax[r] - lower[r]) < abs(Ax[r] - upper[r]) else 1.0
                )
            x = _polish(P_diag, q, A, lower, upper, y)
            if x is not None:
                accepted += 1
                assert np.max(np.abs(x - u_ref)) <= 1e-8, (nb, u_des.tolist(), rows, x, u_ref)
    assert accepted > 100


def test_used_are_the_lowest_margin_neighbors():
    p = CbfParams(max_neighbors=3)
    rp = ref.ref_params(p)
    # Margins by construction: near the right border, near the left, too close, comfortable ones.
    nb = [
        (1, 2.0, 0.0),  # centre, far: big margin
        (2, 1.0, 1.15),  # close to the left border
        (3, 1.5, -1.7),  # close to the right border
        (4, 0.55, 0.0),  # almost at D
        (5, 3.0, 0.5),
        (6, 1.0, 0.2),
    ]
    res = FovCbf(p).solve(nb, (0.0, 0.0, 0.0))
    margins = {j: ref.margin(x, y, rp) for j, x, y in nb}
    want = sorted(margins, key=margins.get)[:3]
    assert list(res.used) == want
    assert set(res.used) == {2, 3, 4}
    assert [h[0] for h in res.h] == want
    # All of them when there is room.
    res = FovCbf(CbfParams(max_neighbors=8)).solve(nb, (0.0, 0.0, 0.0))
    assert sorted(res.used) == [1, 2, 3, 4, 5, 6]
    # None when max_neighbors is 0.
    res = FovCbf(CbfParams(max_neighbors=0)).solve(nb, (0.05, 0.0, 0.0))
    assert res.used == () and res.status == "unconstrained"


def test_solve_never_writes_to_stdout(capfd):
    rng = np.random.default_rng(5)
    solvers = [FovCbf(p) for p in PARAM_SETS]
    statuses = set()
    for k in range(600):
        s = solvers[k % len(solvers)]
        nb = _random_neighbors(rng, int(rng.integers(0, 9)))
        statuses.add(s.solve(nb, _random_u_des(rng, s.params)).status)
    for bad in ([(1, float("nan"), 0.0)], [(1, 1.0, 0.0)]):
        statuses.add(solvers[0].solve(bad, (float("inf"), 0.0, 0.0)).status)
    FovCbf(CbfParams())  # setup prints nothing either
    out, err = capfd.readouterr()
    assert out == ""
    assert err == ""
    assert {"optimal", "unconstrained", "relaxed", "hold"} <= statuses


@pytest.mark.parametrize(
    "u_des",
    [(float("nan"), 0.0, 0.0), (0.0, float("inf"), 0.0), (0.0, 0.0, -float("inf")), (float("nan"),) * 3],
)
def test_non_finite_u_des_holds(u_des):
    solver = FovCbf(CbfParams())
    for nb in ([], [(3, 1.5, 0.2)]):
        res = solver.solve(nb, u_des)
        assert res.status == "hold"
        assert res.u == (0.0, 0.0, 0.0)
        assert not res.found
    # And the instance is still healthy afterwards.
    res = solver.solve([(3, 1.5, 0.2)], (0.05, 0.0, 0.0))
    assert res.status == "optimal"


def test_non_finite_neighbor_holds():
    res = FovCbf(CbfParams()).solve([(3, float("nan"), 0.2)], (0.05, 0.0, 0.0))
    assert res.status == "hold" and res.u == (0.0, 0.0, 0.0)


def test_no_neighbors_is_the_weighted_projection_onto_the_speed_set():
    rng = np.random.default_rng(6)
    for p in PARAM_SETS:
        solver = FovCbf(p)
        rp = ref.ref_params(p)
        for _ in range(60):
            u_des = _random_u_des(rng, p)
            res = solver.solve([], u_des)
            assert res.status == "unconstrained"
            assert res.used == () and res.h == ()
            u_ref, feasible, _ = ref.reference_solve([], u_des, rp)
            assert feasible
            assert np.max(np.abs(np.array(res.u) - u_ref)) <= 1e-7
            # omega decouples: it is simply clipped.
            assert res.u[2] == pytest.approx(np.clip(u_des[2], -p.omega_max, p.omega_max), abs=1e-9)
    # Inside the set: unchanged. On the x axis beyond v_max: the vertex.
    solver = FovCbf(CbfParams())
    assert solver.solve([], (0.03, -0.02, 0.4)).u == pytest.approx((0.03, -0.02, 0.4), abs=1e-9)
    assert solver.solve([], (5.0, 0.0, 0.0)).u == pytest.approx((0.1, 0.0, 0.0), abs=1e-9)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"beta_deg": 0.0},
        {"beta_deg": 180.0},
        {"beta_deg": -10.0},
        {"beta_deg": float("nan")},
        {"safe_distance": -0.5},
        {"safe_distance": 0.0},
        {"v_max": 0.0},
        {"v_max": float("inf")},
        {"omega_max": -1.0},
        {"gamma_f": 0.0},
        {"gamma_s": -2.0},
        {"max_neighbors": -1},
        {"max_neighbors": 2.5},
        {"max_neighbors": True},
        {"H": (1.0, 1.0)},
        {"H": (1.0, 1.0, 1.0, 1.0)},
        {"H": (1.0, 0.0, 1.0)},
        {"H": (1.0, -1.0, 1.0)},
        {"H": (1.0, float("nan"), 1.0)},
        {"speed_polygon_sides": 2},
        {"beta_deg": "100"},
    ],
)
def test_params_validation(kwargs):
    with pytest.raises(ParameterError):
        CbfParams(**kwargs)


def test_params_accept_valid_and_normalise_h():
    p = CbfParams(H=[1, 2, 3], beta_deg=120)
    assert p.H == (1.0, 2.0, 3.0)
    assert p.half_fov_tan == pytest.approx(math.tan(math.radians(60)))
    assert isinstance(ParameterError("x"), ValueError)


def test_instances_share_no_state():
    p = CbfParams()
    nb = [(1, 1.2, 0.3), (2, 2.0, -0.8), (3, 0.9, 0.6)]
    u_des = (0.1, 0.05, 0.3)
    a, b = FovCbf(p), FovCbf(p)
    first = b.solve(nb, u_des)
    # Hammer a with very different problems (incl. infeasible ones and other sizes).
    rng = np.random.default_rng(7)
    for _ in range(200):
        a.solve(_random_neighbors(rng, int(rng.integers(0, 9))), _random_u_des(rng, p))
    second = b.solve(nb, u_des)
    assert second.u == pytest.approx(first.u, abs=1e-9)
    assert second.status == first.status == "optimal"
    assert second.used == first.used and second.h == first.h
    # A fresh instance with other parameters does not disturb either.
    FovCbf(CbfParams(beta_deg=60.0, max_neighbors=2)).solve(nb, u_des)
    assert b.solve(nb, u_des).u == pytest.approx(first.u, abs=1e-9)
    assert cbf_mod.OSQP_SETTINGS["verbose"] is False


# ------------------------------------------------------------------------------------------ closed loop


def _simulate(scenario, use_cbf: bool):
    """Pure-Python lockstep loop of `paper-validation` (no Zenoh): detections, task, CBF, eq. (2)."""
    params = scenario.cbf
    beta = math.radians(params.beta_deg)
    rng_det = scenario.world.detection_range
    drones = list(scenario.drones)
    poses = {d.id: tuple(float(v) for v in d.pose) for d in drones}
    solvers = {d.id: FovCbf(params) for d in drones}
    projector = FovCbf(params)  # no neighbours: the projection onto the speed set
    t_half = params.half_fov_tan
    D = params.safe_distance
    h_hist = []  # per tick: h1, h2 of drone 0 for neighbours 1 and 2 (from true poses)
    edges_hist = []
    for _ in range(scenario.ticks):
        detections = {}
        for d in drones:
            seen = []
            for e in drones:
                if e.id == d.id:
                    continue
                pb = world_to_body(poses[d.id], poses[e.id][:2])
                if in_fov(pb, beta, rng_det):
                    seen.append((e.id, pb[0], pb[1]))
            detections[d.id] = seen
        edges_hist.append({(i, j) for i, s in detections.items() for j, _, _ in s})
        row = []
        for j in (1, 2):
            x, y = world_to_body(poses[0], poses[j][:2])
            row.extend((t_half * x + y, t_half * x - y, x * x + y * y - D * D))
        h_hist.append(row)
        commands = {}
        for d in drones:
            task = d.task
            if task.kind == "waypoint":
                gx, gy = task.goal
                x, y, th = poses[d.id]
                vb = vector_world_to_body(th, (task.k_prop * (gx - x), task.k_prop * (gy - y)))
                u_des = (vb[0], vb[1], 0.0)
            else:
                u_des = (0.0, 0.0, 0.0)
            if use_cbf:
                res = solvers[d.id].solve(detections[d.id], u_des)
                assert res.status in ("optimal", "unconstrained"), res
                commands[d.id] = res.u
            else:
                commands[d.id] = projector.solve([], u_des).u
        for d in drones:
            poses[d.id] = integrate_body_velocity(poses[d.id], commands[d.id], scenario.dt)
    return poses, np.array(h_hist), edges_hist


def test_closed_loop_paper_validation():
    from swarm_runtime.scenario import load_scenario

    scenario = load_scenario("paper-validation")
    assert scenario.ticks == round(40.0 / scenario.dt)
    ids = [d.id for d in scenario.drones]
    assert ids[:3] == [0, 1, 2]

    poses, h, edges = _simulate(scenario, use_cbf=True)
    gap_x = min(poses[1][0], poses[2][0])
    assert poses[0][0] < gap_x - 0.3, poses[0]
    assert poses[0][0] > scenario.drone(0).pose[0] + 0.5  # it did make progress towards the goal
    fov_rows = h[:, [0, 1, 3, 4]]
    assert fov_rows.min() >= -1e-3
    assert h[:, [2, 5]].min() > 0.0  # and never closer than D
    assert all({(0, 1), (0, 2)} <= e for e in edges)
    # Holding drones stayed put.
    for j in (1, 2):
        assert poses[j][:2] == pytest.approx(scenario.drone(j).pose[:2], abs=1e-9)

    poses_free, h_free, edges_free = _simulate(scenario, use_cbf=False)
    assert poses_free[0][0] > gap_x  # it flies through the gap
    assert h_free[:, [0, 1, 3, 4]].min() < -0.1
    assert (0, 1) not in edges_free[-1] and (0, 2) not in edges_free[-1]


def test_safe_command_passes_through_the_speed_limits_step():
    """A fresh instance has no active set to start from; when u* held to the speed limits is already
    safe, that is the answer (step 0b), and it is the exact optimum. When it is not safe, a later step
    answers, and the answer differs from the pass-through."""
    p = CbfParams()
    rp = ref.ref_params(p)
    far_ahead = [(1, 3.0, 0.0)]
    res = FovCbf(p).solve(far_ahead, (0.3, 0.0, 0.0))  # too fast: the polygon's vertex on +x
    assert res.solver == "speed-limits" and res.status == "optimal"
    assert res.u == pytest.approx((0.1, 0.0, 0.0), abs=1e-12)
    close_ahead = [(1, 0.55, 0.0)]  # 5 cm outside D: moving forward at 0.1 m/s breaks the distance row
    res = FovCbf(p).solve(close_ahead, (0.3, 0.0, 0.0))
    u_ref, feasible, _ = ref.reference_solve(close_ahead, (0.3, 0.0, 0.0), rp)
    assert feasible and res.solver in ("osqp", "active-set")
    assert np.max(np.abs(np.array(res.u) - u_ref)) <= 1e-9
    assert res.u[0] < 0.1 - 1e-3


@pytest.mark.parametrize("relaxation", ["uniform", "safety-first"])
def test_relaxed_hot_start_matches_the_full_relaxation(relaxation):
    """Two neighbours near opposite FOV borders, 1 m away: the worst case asks for more than the speed
    limits allow, tick after tick. From the second tick on, the last LPs' optima and loosened active set,
    certified again, answer (solver "hot-start", status "relaxed"); every answer equals a fresh instance's
    full relaxation, and is the documented relaxation by an independent LP."""
    p = CbfParams(relaxation=relaxation)
    rp = ref.ref_params(p)
    solver = FovCbf(p)
    bearing = math.radians(49.0)
    found_by = Counter()
    for tick in range(60):
        d = 1.0 + 0.002 * tick
        nb = [
            (1, d * math.cos(bearing), d * math.sin(bearing)),
            (2, d * math.cos(bearing), -d * math.sin(bearing)),
        ]
        u_des = (0.1, 0.02 * math.sin(tick / 5.0), 0.0)
        res = solver.solve(nb, u_des)
        fresh = FovCbf(p).solve(nb, u_des)
        assert res.status == fresh.status == "relaxed"
        found_by[res.solver] += 1
        assert res.u == pytest.approx(fresh.u, abs=1e-9)
        assert res.max_slack == pytest.approx(fresh.max_slack, abs=1e-9)
        assert (res.slack_fov, res.slack_distance) == pytest.approx((fresh.slack_fov, fresh.slack_distance))
        if tick % 10 == 0:
            want = ref.reference_contract(nb, [], np.array(u_des), rp, relaxation)
            assert res.slack_fov == pytest.approx(want.slack_fov, abs=1e-6)
            assert res.slack_distance == pytest.approx(want.slack_distance, abs=1e-6)
            assert np.max(np.abs(np.array(res.u) - want.u)) <= 1e-5
            if relaxation == "uniform":
                delta_ref, u_relaxed = _lexicographic_relaxation(nb, np.array(u_des), rp)
                assert res.max_slack == pytest.approx(delta_ref, abs=1e-6)
                assert np.max(np.abs(np.array(res.u) - u_relaxed)) <= 1e-5
            else:  # the distance rows alone are feasible with the speed limits: only the FOV rows give
                assert res.slack_distance == 0.0 and res.slack_fov > 0.0
    assert found_by["hot-start"] >= 50, found_by


def test_hot_start_survives_neighbours_coming_going_and_reordering():
    """The last active set is kept by neighbour id: shuffle the detections' order, drop a neighbour, bring
    it back, bring in a new one. Every answer stays the exact optimum, and reordering alone keeps the hot
    start answering."""
    p = CbfParams()
    rp = ref.ref_params(p)
    rng = np.random.default_rng(33)
    solver = FovCbf(p)
    # Neighbour 3 starts 6 cm outside D straight ahead, so its distance row binds, and drifts away.
    base = [(1, 0.9, 0.25), (2, 1.4, -0.6), (3, 0.56, 0.05), (4, 2.5, 1.2)]
    u_des = np.array([0.25, -0.05, 0.4])  # too fast: the speed limits bind too
    speed_limited = np.array(FovCbf(p).solve([], u_des).u)
    found_by = Counter()
    cbf_binds = 0
    for tick in range(120):
        nb = [(j, x + 0.002 * tick, y) for j, x, y in base]
        if 40 <= tick < 60:
            nb = [n for n in nb if n[0] != 3]  # neighbour 3 out of sight
        if tick >= 80:
            nb = [*nb, (9, 1.1, 0.4)]  # a new one
        order = rng.permutation(len(nb))
        nb = [nb[i] for i in order]
        res = solver.solve(nb, u_des)
        found_by[res.solver] += 1
        u_ref, feasible, _ = ref.reference_solve(nb, u_des, rp)
        if feasible:
            assert res.status == "optimal"
            assert np.max(np.abs(np.array(res.u) - u_ref)) <= 1e-9, (tick, res)
        else:
            assert res.status == "relaxed"
        cbf_binds += bool(np.max(np.abs(np.array(res.u) - speed_limited)) > 1e-3)
    assert found_by["hot-start"] > 90, found_by
    assert cbf_binds >= 20  # the CBF rows, not just the speed limits, were in the carried active sets


# ------------------------------------------------------------------------------ proximity rows, relaxations


def _random_proximity(rng, nb, n_extra: int, reach: float = 1.5) -> list[tuple[int, float, float]]:
    """What an all-round sensor of range ``reach`` would report: the FOV neighbours within reach, plus
    ``n_extra`` drones in any direction (behind too), 0.35 m to reach away; sorted by id."""
    out = [n for n in nb if math.hypot(n[1], n[2]) <= reach]
    for k in range(n_extra):
        b, d = rng.uniform(-math.pi, math.pi), rng.uniform(0.35, reach)
        out.append((100 + k, float(d * math.cos(b)), float(d * math.sin(b))))
    return sorted(out)


def test_distance_row_against_finite_differences_all_round():
    """A sensed drone's row is h3's: h3_dot along the true motion = row . u + grad h3 . v_j, for drones in
    every direction (behind and beside, where the FOV rows do not exist); and its right-hand side is the
    worst case of eqs. (8)-(9) with gamma_S, as for a FOV neighbour."""
    rng = np.random.default_rng(12)
    eps = 1e-4
    for _ in range(300):
        p = CbfParams(gamma_s=float(rng.uniform(0.5, 4.0)), v_max=float(rng.uniform(0.05, 0.4)))
        pose = (float(rng.uniform(-5, 5)), float(rng.uniform(-5, 5)), float(rng.uniform(-math.pi, math.pi)))
        b, d = rng.uniform(-math.pi, math.pi), rng.uniform(0.2, 2.0)
        x, y = d * math.cos(b), d * math.sin(b)  # body frame
        c, s = math.cos(pose[2]), math.sin(pose[2])
        pj = np.array([pose[0] + c * x - s * y, pose[1] + s * x + c * y])
        u = rng.normal(size=3) * np.array([0.5, 0.5, 2.0])
        vj = rng.normal(size=2) * 0.5
        D = p.safe_distance
        h3p = _h_of(integrate_body_velocity(pose, u, eps), pj + eps * vj, 1.0, D)[2]
        h3m = _h_of(integrate_body_velocity(pose, u, -eps), pj - eps * vj, 1.0, D)[2]
        fd = (h3p - h3m) / (2 * eps)
        xb, yb = world_to_body(pose, pj)
        row, rhs = distance_row(xb, yb, p)
        model = float(np.dot(row, u) + np.dot([2 * xb, 2 * yb], vector_world_to_body(pose[2], vj)))
        assert fd == pytest.approx(model, rel=1e-6, abs=1e-7)
        h3 = xb * xb + yb * yb - D * D
        assert rhs == pytest.approx(
            -p.gamma_s * h3 + p.v_max * 2.0 * math.hypot(xb, yb), rel=1e-12, abs=1e-12
        )
        # Exactly the third row of a FOV neighbour at that point.
        assert row == constraint_matrix(xb, yb, p.half_fov_tan)[2]


def test_select_proximity_lowest_h3_not_in_the_fov_set():
    p = CbfParams(max_neighbors=2, max_proximity=2)
    solver = FovCbf(p)
    nb = [(1, 2.0, 0.1), (2, 0.9, 0.2), (3, 3.0, -0.5)]  # 3 has the largest margin: not used
    prox = [(2, 0.9, 0.2), (3, 1.0, -0.2), (5, -0.7, 0.0), (6, 0.0, 0.6), (7, -1.4, 0.0), (8, 0.0, -0.6)]
    res = solver.solve(nb, (0.0, 0.0, 0.0), prox)
    assert res.used == (2, 1)
    # 2 is already a FOV neighbour; of the rest, 6 and 8 tie (h3 = 0.36 - 0.25) and the id decides.
    assert res.proximity == (6, 8)
    assert [j for _, j, _, _ in solver.select_proximity(prox, res.used)] == [6, 8]
    assert [h3 for h3, _, _, _ in solver.select_proximity(prox, res.used)] == [
        distance_barrier(0.0, 0.6, p.safe_distance),
        distance_barrier(0.0, -0.6, p.safe_distance),
    ]
    assert [j for _, j, _, _ in FovCbf(CbfParams(max_proximity=9)).select_proximity(prox, (2,))] == [
        6,
        8,
        5,
        3,
        7,
    ]
    assert FovCbf(CbfParams(max_proximity=0)).solve(nb, (0.0, 0.0, 0.0), prox).proximity == ()
    held = FovCbf(p).solve(nb, (0.0, 0.0, 0.0), [(4, float("nan"), 0.0)])
    assert held.status == "hold" and held.u == (0.0, 0.0, 0.0)


def test_osqp_instance_is_sized_for_the_proximity_rows():
    for p in (CbfParams(), CbfParams(max_neighbors=3, max_proximity=7, speed_polygon_sides=6)):
        qp = FovCbf(p)._qp
        # OSQP's form: every CBF row, the polygon sides, one two-sided yaw-rate row (= 2 one-sided rows).
        assert qp.m_cbf == 3 * p.max_neighbors + p.max_proximity
        assert qp.m + 1 == 3 * p.max_neighbors + p.max_proximity + p.speed_polygon_sides + 2


@pytest.mark.parametrize("relaxation", ["safety-first", "uniform"])
def test_solve_with_proximity_matches_the_contract(relaxation):
    """Random problems with FOV neighbours and sensed drones all round, through one persistent instance per
    parameter set: the ids that entered, the exact optimum where the hard QP is feasible (never called
    relaxed), the contract's relaxation where not (both slacks against HiGHS, u against enumeration)."""
    rng = np.random.default_rng(40 if relaxation == "uniform" else 41)
    counts = Counter()
    worst = 0.0
    for base in PARAM_SETS:
        p = dataclasses.replace(base, relaxation=relaxation, max_proximity=int(rng.integers(1, 6)))
        rp = ref.ref_params(p)
        solver = FovCbf(p)
        for _ in range(60):
            nb = _random_neighbors(rng, int(rng.integers(0, 7)))
            prox = _random_proximity(rng, nb, int(rng.integers(0, 7)))
            u_des = _random_u_des(rng, p)
            res = solver.solve(nb, u_des, prox)
            want = ref.reference_contract(nb, prox, u_des, rp, relaxation)
            assert list(res.used) == want.used and list(res.proximity) == want.proximity
            assert res.status == want.status, (p, nb, prox, u_des.tolist(), res, want)
            counts[res.status] += 1
            counts["proximity rows"] += len(res.proximity)
            assert want.u is not None
            err = float(np.max(np.abs(np.array(res.u) - want.u)))
            worst = max(worst, err)
            assert err <= 1e-5, (p, nb, prox, u_des.tolist(), res, want)
            assert res.slack_fov == pytest.approx(want.slack_fov, abs=1e-6)
            assert res.slack_distance == pytest.approx(want.slack_distance, abs=1e-6)
            assert res.max_slack == max(res.slack_fov, res.slack_distance)
            if relaxation == "uniform":
                assert res.slack_fov == res.slack_distance
    assert counts["relaxed"] >= 30 and counts["optimal"] >= 100 and counts["proximity rows"] >= 300, counts
    assert worst <= 1e-5


def _two_at_the_fov_borders(d: float = 1.0) -> list[tuple[int, float, float]]:
    b = math.radians(49.0)
    return [(1, d * math.cos(b), d * math.sin(b)), (2, d * math.cos(b), -d * math.sin(b))]


def test_safety_first_when_nothing_must_give():
    """A feasible problem with sensed drones: the exact optimum, both slacks 0, in either mode."""
    nb = [(1, 1.5, 0.2)]
    prox = [(1, 1.5, 0.2), (4, -0.8, 0.3), (5, 0.1, -0.9)]
    u_des = (0.1, 0.05, 0.2)
    for relaxation in ("safety-first", "uniform"):
        p = CbfParams(relaxation=relaxation)
        res = FovCbf(p).solve(nb, u_des, prox)
        want = ref.reference_contract(nb, prox, u_des, ref.ref_params(p), relaxation)
        assert res.status == want.status == "optimal" and res.proximity == (4, 5)
        assert res.slack_fov == res.slack_distance == res.max_slack == 0.0
        assert np.max(np.abs(np.array(res.u) - want.u)) <= 1e-9


def test_safety_first_when_only_the_fov_rows_must_give():
    """Two neighbours near opposite FOV borders, 1 m away, and a drone sensed behind: the speed limits can
    keep every distance, not every FOV row. Safety-first loosens only the FOV rows and keeps every distance
    row hard; uniform loosens them all alike."""
    nb = _two_at_the_fov_borders()
    prox = [(7, -0.7, 0.1)]
    u_des = (0.1, 0.0, 0.0)
    safe = FovCbf(CbfParams()).solve(nb, u_des, prox)
    uniform = FovCbf(CbfParams(relaxation="uniform")).solve(nb, u_des, prox)
    assert safe.status == uniform.status == "relaxed"
    assert safe.slack_distance == 0.0 and safe.slack_fov > 0.0
    assert uniform.slack_distance == uniform.slack_fov > 0.0
    rp = ref.ref_params(CbfParams())
    want = ref.reference_contract(nb, prox, u_des, rp, "safety-first")
    assert safe.slack_fov == pytest.approx(want.slack_fov, abs=1e-9)
    assert np.max(np.abs(np.array(safe.u) - want.u)) <= 1e-6
    # Every distance row holds at the answer (to RELAX_MARGIN), with the worst case of every drone.
    rows = ref.contract_rows(nb, prox, rp)
    dist = rows.kind == "distance"
    assert np.all(rows.G[dist] @ np.array(safe.u) - rows.b[dist] >= -RELAX_MARGIN - 1e-12)
    # Uniform allowed the distance rows to give as much as the FOV rows.
    assert uniform.slack_distance > safe.slack_distance


def test_safety_first_when_both_must_give():
    """Sensed drones inside D on every side: no speed keeps every distance (delta_d > 0); with the distance
    rows held there, the FOV rows must give too (delta_f > 0). The distance rows give least."""
    nb = _two_at_the_fov_borders(0.9)
    prox = sorted(
        [(1, *nb[0][1:]), (2, *nb[1][1:])]
        + [(10 + k, 0.45 * math.cos(a), 0.45 * math.sin(a)) for k, a in enumerate((1.2, 2.6, 3.6, 5.0))]
    )
    u_des = (0.0, 0.1, 0.0)
    p = CbfParams()
    res = FovCbf(p).solve(nb, u_des, prox)
    uniform = FovCbf(CbfParams(relaxation="uniform")).solve(nb, u_des, prox)
    want = ref.reference_contract(nb, prox, u_des, ref.ref_params(p), "safety-first")
    assert res.status == "relaxed" and res.slack_distance > 0.0 and res.slack_fov > 0.0, res
    assert res.slack_distance == pytest.approx(want.slack_distance, abs=1e-9)
    assert res.slack_fov == pytest.approx(want.slack_fov, abs=1e-6)
    assert np.max(np.abs(np.array(res.u) - want.u)) <= 1e-6
    # The distance rows give no more than under uniform (its LP has every row of safety-first's first
    # LP, and more); here they decide uniform's delta, and the FOV rows need less than that.
    assert res.slack_distance <= uniform.slack_distance + 1e-12
    assert res.slack_fov < uniform.slack_fov


@pytest.mark.parametrize("relaxation", ["safety-first", "uniform"])
def test_closed_loop_with_proximity_is_exact_and_hot_started(relaxation):
    """At 50 Hz, with sensed drones drifting all round (in and out of range, into and out of the FOV set),
    every answer equals the contract's (hard or relaxed), and the hot starts (plain and relaxed) answer
    most ticks."""
    p = CbfParams(relaxation=relaxation)
    rp = ref.ref_params(p)
    rng = np.random.default_rng(57)
    dt, reach = 0.02, 1.2
    solver = FovCbf(p)
    found_by = Counter()
    statuses = Counter()
    for _ in range(3):
        n = 6
        pos = [
            (d * math.cos(b), d * math.sin(b))
            for b, d in zip(rng.uniform(-2.5, 2.5, n), rng.uniform(0.6, 1.6, n), strict=True)
        ]
        heads = rng.uniform(-math.pi, math.pi, n)
        half = math.radians(p.beta_deg) / 2.0
        goal, speed = rng.uniform(-math.pi, math.pi), 2.0 * p.v_max
        for tick in range(120):
            pts = [(j + 1, x, y) for j, (x, y) in enumerate(pos)]
            nb = [q for q in pts if abs(math.atan2(q[2], q[1])) <= half]
            prox = [q for q in pts if math.hypot(q[1], q[2]) <= reach]
            u_des = np.array([speed * math.cos(goal), speed * math.sin(goal), 0.2])
            res = solver.solve(nb, u_des, prox)
            found_by[res.solver] += 1
            statuses[res.status] += 1
            if tick % 3 == 0:
                want = ref.reference_contract(nb, prox, u_des, rp, relaxation)
                assert res.status == want.status, (res, want)
                assert np.max(np.abs(np.array(res.u) - want.u)) <= 1e-5, (nb, prox, u_des.tolist(), res, want)
                assert res.slack_distance == pytest.approx(want.slack_distance, abs=1e-6)
                assert res.slack_fov == pytest.approx(want.slack_fov, abs=1e-6)
            vx, vy, om = res.u
            c, s = math.cos(-om * dt), math.sin(-om * dt)
            heads = heads + rng.normal(0.0, 0.2, n)
            moved = []
            for (x, y), a in zip(pos, heads, strict=True):
                x, y = x + (p.v_max * math.cos(a) - vx) * dt, y + (p.v_max * math.sin(a) - vy) * dt
                moved.append((c * x - s * y, s * x + c * y))
            pos = moved
            goal += rng.normal(0.0, 0.1)
    total = sum(found_by.values())
    assert found_by["hot-start"] > 0.4 * total, found_by
    assert statuses["relaxed"] > 0 and statuses["optimal"] > 0, statuses


def test_safety_first_second_lp_on_a_degenerate_vertex():
    """A soak problem: delta_d > 0 pins (vx, vy) at a vertex where distance rows and a polygon side meet,
    nearly dependent. Posed with those rows held at delta_d plus a hair, the second LP's delta_f came out
    4e-6 below HiGHS's; posed on (omega, delta_f) at the pinned (vx, vy), it matches."""
    p = CbfParams(
        beta_deg=60.0, safe_distance=0.8, v_max=0.3, omega_max=0.5, gamma_f=2.0, gamma_s=1.0, max_proximity=6
    )
    nb = [
        (34, 0.5336700664753484, -0.6628792656552368),
        (11, -0.7671290520068418, -1.6918646307572058),
        (26, 1.498448784608884, -0.7511324516363115),
        (3, 0.6479008742877028, -0.1474121397404158),
    ]
    prox = [
        (3, 0.6403640497983085, -0.14658457649829343),
        (34, 0.5289136813090273, -0.6523143366758619),
        (100, 0.0984088885634573, -0.7101224080667411),
        (101, 1.0700949597148144, -0.11839354221619582),
        (102, -0.17457482198174243, -0.507547566081941),
        (103, -0.3749718114037313, 1.1475177980354676),
        (104, 0.21584697504812986, 0.6275692408165324),
        (105, 0.4449728953310999, -0.32649841041976047),
        (106, 0.3779008863769599, -0.5728440341714163),
    ]
    u_des = np.array([0.05981684110710933, 0.05378332311232531, -0.13448539360113423])
    res = FovCbf(p).solve(nb, u_des, prox)
    want = ref.reference_contract(nb, prox, u_des, ref.ref_params(p), "safety-first")
    assert res.status == want.status == "relaxed"
    assert res.slack_distance == pytest.approx(want.slack_distance, abs=1e-9)
    assert res.slack_fov == pytest.approx(want.slack_fov, abs=1e-8)
    assert np.max(np.abs(np.array(res.u) - want.u)) <= 1e-6


def test_cbf_module_still_exports_what_callers_import():
    """The rows moved to barrier.py, step 4 to relaxation.py: ``swarm_runtime.control.cbf`` re-exports them."""
    from swarm_runtime.control import barrier, relaxation

    assert cbf_mod.constraint_matrix is barrier.constraint_matrix
    assert cbf_mod.neighbor_rows is barrier.neighbor_rows
    assert cbf_mod.RELAX_MARGIN == relaxation.RELAX_MARGIN
    assert set(cbf_mod.__all__) <= set(dir(cbf_mod))
