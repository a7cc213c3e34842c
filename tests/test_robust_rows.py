"""The rows made robust over a disc (control/robust_rows.py): the paper's rows at r = 0, and disc sampling.

The sampling check is written from the CBF condition itself, not from the rows: for a neighbour anywhere
in the disc and any admissible velocity, ``h_dot = grad h(p) . p_dot`` with the relative kinematics
``p_dot = -(vx, vy) + omega (y, -x) + v_j`` must be ``>= -alpha(h(p))`` for every u in the own limits that
satisfies the robust row.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarm_runtime.control.barrier import (
    barrier_gradient_norms,
    constraint_matrix,
    constraint_rhs,
    fov_barrier,
    speed_polygon,
)
from swarm_runtime.control.cbf import CbfParams
from swarm_runtime.control.frames import integrate_body_velocity, world_to_body
from swarm_runtime.control.robust_rows import (
    NeighborInput,
    RowConstants,
    distance_row,
    fov_side_rows,
    margin_over_disc,
    neighbor_term,
    range_row,
)

PARAMS = [
    CbfParams(),
    CbfParams(beta_deg=60.0, safe_distance=0.8, v_max=0.3, omega_max=0.5, gamma_f=2.0, gamma_s=1.0),
    CbfParams(beta_deg=140.0, v_max=0.2, omega_max=2.0, gamma_s=4.0),
]


def _consts(p: CbfParams, gamma_r: float = 2.0, R: float = 6.0) -> RowConstants:
    c = RowConstants.of(p)
    return RowConstants(c.t, c.k, c.safe_distance, c.gamma_f, c.gamma_s, c.v_max, c.omega_max, gamma_r, R)


@pytest.mark.parametrize("p", PARAMS)
def test_zero_radius_worst_case_is_the_paper_bit_for_bit(p):
    rng = np.random.default_rng(0)
    c = _consts(p, 1.7, 5.0)
    t = p.half_fov_tan
    for _ in range(300):
        x, y = float(rng.uniform(-5, 5)), float(rng.uniform(-5, 5))
        h = fov_barrier(x, y, t, p.safe_distance)
        rows = constraint_matrix(x, y, t)
        rhs = constraint_rhs(h, barrier_gradient_norms(x, y, t), p)
        assert fov_side_rows(x, y, 0.0, 1, c) == (rows[0], rows[0], rhs[0])
        assert fov_side_rows(x, y, 0.0, -1, c) == (rows[1], rows[1], rhs[1])
        assert distance_row(x, y, 0.0, c) == (rows[2], rhs[2])
        # The range row as DESIGN.md writes it: (2x, 2y, 0) u >= -gamma_R h4 + v_max 2 sqrt(x^2 + y^2).
        h4 = 5.0 * 5.0 - (x * x + y * y)
        assert range_row(x, y, 0.0, c) == (
            (2 * x, 2 * y, 0.0),
            p.v_max * (2.0 * (x * x + y * y) ** 0.5) - 1.7 * h4,
        )
        # The estimated model at the worst case's inputs (v^ = 0, e = v_max) is the worst case exactly.
        assert fov_side_rows(x, y, 0.0, 1, c, 0.0, 0.0, p.v_max) == (rows[0], rows[0], rhs[0])
        assert range_row(x, y, 0.0, c, 0.0, 0.0, p.v_max) == range_row(x, y, 0.0, c)


def _h_all(P: np.ndarray, c: RowConstants) -> np.ndarray:
    """(M, 4): h1..h4 at body positions P (M, 2), from their definitions."""
    x, y = P[:, 0], P[:, 1]
    d2 = x * x + y * y
    return np.column_stack((c.t * x + y, c.t * x - y, d2 - c.safe_distance**2, c.detection_range**2 - d2))


def _grad_all(P: np.ndarray, c: RowConstants) -> np.ndarray:
    """(M, 4, 2): d h_k / d p."""
    M = P.shape[0]
    g = np.empty((M, 4, 2))
    g[:, 0] = (c.t, 1.0)
    g[:, 1] = (c.t, -1.0)
    g[:, 2] = 2.0 * P
    g[:, 3] = -2.0 * P
    return g


def _alpha(h: np.ndarray, c: RowConstants) -> np.ndarray:
    return np.column_stack(
        (c.gamma_f * h[:, 0] ** 3, c.gamma_f * h[:, 1] ** 3, c.gamma_s * h[:, 2], c.gamma_r * h[:, 3])
    )


def _feasible_box(rng, c: RowConstants, sides: int, n: int) -> np.ndarray:
    """n inputs u in the own limits: the speed polygon (inscribed in |v| <= v_max) and |omega| <= omega_max;
    many on the polygon's border and at omega = +-omega_max, where the rows are tightest."""
    normals, offset = speed_polygon(c.v_max, sides)
    out = []
    while len(out) < n:
        v = rng.uniform(-c.v_max, c.v_max, 2)
        if np.all(normals @ v <= offset):
            if rng.random() < 0.4:  # push to the border along the ray
                v = v * offset / max(float(np.max(normals @ v)), 1e-12)
            w = (
                rng.uniform(-c.omega_max, c.omega_max)
                if rng.random() < 0.6
                else c.omega_max * rng.choice([-1, 1])
            )
            out.append((v[0], v[1], w))
    return np.array(out)


def _admissible_velocities(rng, v_max: float, v_hat, e) -> np.ndarray:
    """Samples of {|v_j| <= v_max} (and |v_j - v^| <= e when e is given), the boundary densely."""
    a = np.linspace(0, 2 * math.pi, 181)[:-1]
    ring = np.column_stack((np.cos(a), np.sin(a)))
    cands = [v_max * ring, v_max * rng.random((200, 1)) ** 0.5 * ring[rng.integers(0, 180, 200)]]
    if e is not None:
        cands.append(np.asarray(v_hat) + e * ring)
        cands.append(np.asarray(v_hat) + e * rng.random((200, 1)) ** 0.5 * ring[rng.integers(0, 180, 200)])
    V = np.vstack(cands)
    keep = np.linalg.norm(V, axis=1) <= v_max * (1 + 1e-12)
    if e is not None:
        keep &= np.linalg.norm(V - np.asarray(v_hat), axis=1) <= e * (1 + 1e-12)
    return V[keep]


def _disc_points(rng, centre, r: float, m: int) -> np.ndarray:
    a = rng.uniform(0, 2 * math.pi, m)
    rad = r * np.where(rng.random(m) < 0.5, 1.0, rng.random(m) ** 0.5)
    return np.asarray(centre) + np.column_stack((rad * np.cos(a), rad * np.sin(a)))


@pytest.mark.parametrize("estimated", [False, True])
@pytest.mark.parametrize("p", PARAMS)
def test_robust_rows_hold_everywhere_in_the_disc(p, estimated):
    """For many discs: every u of the own limits that satisfies a robust row satisfies the CBF condition
    at every sampled position of the disc, for every sampled admissible neighbour velocity."""
    rng = np.random.default_rng(1 + int(estimated))
    c = _consts(p, 2.0, 4.0)
    checked = 0
    for _ in range(25):
        rho = rng.uniform(c.safe_distance * 0.8, 4.2)
        b = rng.uniform(-math.radians(p.beta_deg) / 2 - 0.3, math.radians(p.beta_deg) / 2 + 0.3)
        x, y = float(rho * math.cos(b)), float(rho * math.sin(b))
        r = float(rng.choice([0.0, rng.uniform(0, 0.05), rng.uniform(0, 0.4)]))
        if estimated:
            vh = rng.normal(size=2)
            if rng.random() < 0.5:  # along the line of sight: where the disc and the estimate add up
                vh = np.array([x, y]) * rng.choice([-1.0, 1.0])
            vh = vh / np.linalg.norm(vh) * c.v_max * rng.random()
            e = float(rng.uniform(0.1, 1.0) * c.v_max)
            vx, vy = float(vh[0]), float(vh[1])
        else:
            vx = vy = 0.0
            e = None
        U = _feasible_box(rng, c, p.speed_polygon_sides, 250)
        P = _disc_points(rng, (x, y), r, 200)
        V = _admissible_velocities(rng, c.v_max, (vx, vy), e)
        H, G = _h_all(P, c), _grad_all(P, c)
        A = _alpha(H, c)
        side1, side2 = fov_side_rows(x, y, r, 1, c, vx, vy, e), fov_side_rows(x, y, r, -1, c, vx, vy, e)
        rows = [
            ((side1[0], side1[1]), side1[2]),  # h1: both rows (the omega interval's ends) must hold
            ((side2[0], side2[1]), side2[2]),
            ((distance_row(x, y, r, c)[0],), distance_row(x, y, r, c)[1]),  # always the worst case
            ((range_row(x, y, r, c, vx, vy, e)[0],), range_row(x, y, r, c, vx, vy, e)[1]),
        ]
        normals, offset = speed_polygon(c.v_max, p.speed_polygon_sides)
        for k, (pair, rhs) in enumerate(rows):
            # Inputs on each row's border too, where it is tight (projected along its normal, kept if in the limits).
            Ua = U
            for row in pair:
                a = np.array(row)
                on = U + np.outer((rhs - U @ a) / (a @ a), a)
                inside = np.all(on[:, :2] @ normals.T <= offset + 1e-12, axis=1) & (
                    np.abs(on[:, 2]) <= c.omega_max
                )
                Ua = np.vstack((Ua, on[inside]))
            ok = np.all([Ua @ np.array(row) >= rhs for row in pair], axis=0)
            if not ok.any():
                continue
            Uk = Ua[ok]
            Vk = V if k != 2 else _admissible_velocities(rng, c.v_max, (0, 0), None)
            # p_dot = -(vx, vy) + omega (y, -x) + v_j, for each (u, p); then the worst sampled v_j.
            own = -Uk[:, None, :2] + Uk[:, None, 2:3] * np.stack((P[:, 1], -P[:, 0]), axis=-1)[None]
            gk = G[:, k]  # (M, 2)
            hdot_own = np.einsum("upi,pi->up", own, gk)  # (U, M)
            worst_vj = (gk @ Vk.T).min(axis=1)  # (M,)
            margin = hdot_own + worst_vj[None, :] + A[None, :, k]
            scale = 1.0 + np.abs(A[:, k])[None, :]
            assert margin.min() >= -1e-9 * scale.max(), (k, x, y, r, e)
            checked += Uk.shape[0] * P.shape[0]
    assert checked > 50_000


def test_range_row_kinematics_against_finite_differences():
    """h4 = R^2 - |p|^2 along the true motion: h4_dot = (2x, 2y, 0) . u - 2 p . v_j (body frame)."""
    rng = np.random.default_rng(5)
    eps, R = 1e-4, 6.0
    c = _consts(CbfParams(), 2.0, R)
    for _ in range(200):
        pose = (float(rng.uniform(-5, 5)), float(rng.uniform(-5, 5)), float(rng.uniform(-math.pi, math.pi)))
        pj = np.array(pose[:2]) + rng.uniform(-4, 4, 2)
        u = rng.normal(size=3) * np.array([0.5, 0.5, 2.0])
        vj = rng.normal(size=2) * 0.5

        def h4(pose_i, p_j):
            bx, by = world_to_body(pose_i, p_j)
            return R * R - bx * bx - by * by

        fd = (
            h4(integrate_body_velocity(pose, u, eps), pj + eps * vj)
            - h4(integrate_body_velocity(pose, u, -eps), pj - eps * vj)
        ) / (2 * eps)
        x, y = world_to_body(pose, pj)
        row, _ = range_row(x, y, 0.0, c)
        c_, s_ = math.cos(pose[2]), math.sin(pose[2])
        vj_body = np.array([c_ * vj[0] + s_ * vj[1], -s_ * vj[0] + c_ * vj[1]])
        assert fd == pytest.approx(np.dot(row, u) - 2.0 * np.dot((x, y), vj_body), rel=1e-6, abs=1e-7)


def test_tightened_rows_grow_with_the_radius_and_shrink_with_a_good_estimate():
    c = _consts(CbfParams(), 2.0, 6.0)
    x, y = 2.0, 0.5
    for row in (
        lambda r, e=None: fov_side_rows(x, y, r, 1, c, 0.0, 0.0, e)[2],
        lambda r, e=None: fov_side_rows(x, y, r, -1, c, 0.0, 0.0, e)[2],
        lambda r, e=None: distance_row(x, y, r, c)[1],
        lambda r, e=None: range_row(x, y, r, c, 0.0, 0.0, e)[1],
    ):
        values = [row(r) for r in (0.0, 0.01, 0.1, 0.3)]
        assert values == sorted(values) and values[0] < values[-1]
    # A static neighbour known within 0.02 m/s asks less than the worst case of 0.1 m/s.
    assert fov_side_rows(x, y, 0.0, 1, c, 0.0, 0.0, 0.02)[2] < fov_side_rows(x, y, 0.0, 1, c)[2]
    # The omega interval's ends spread by r k around the centre's coefficient.
    lo, hi, _ = fov_side_rows(x, y, 0.2, 1, c)
    assert (hi[2] - lo[2]) / 2 == pytest.approx(0.2 * c.k) and (lo[2] + hi[2]) / 2 == pytest.approx(
        c.t * y - x
    )
    assert range_row(x, y, 0.1, c, 0.0, 0.0, 0.02)[1] < range_row(x, y, 0.1, c)[1]


def test_neighbor_term_is_the_smaller_bound():
    # moving towards the border at 0.08 +- 0.05: worse than nothing known? the worst case caps it.
    assert neighbor_term(-0.08, 1.0, 0.1, 0.05) == pytest.approx(0.1)
    assert neighbor_term(0.02, 1.0, 0.1, 0.05) == pytest.approx(0.03)
    assert neighbor_term(0.0, 2.0, 0.1, None) == pytest.approx(0.2)


def test_neighbor_input_wire_form_and_margin():
    assert NeighborInput(3, 1.0, 2.0).as_list(0.1) == [3, 1.0, 2.0, 0.0, 0.0, 0.0, 0.1]
    assert NeighborInput(3, 1.0, 2.0, 0.2, 0.01, -0.02, 0.03).as_list(0.1) == [
        3,
        1.0,
        2.0,
        0.2,
        0.01,
        -0.02,
        0.03,
    ]
    assert margin_over_disc(0.5, 0.0) == 0.5 and margin_over_disc(0.5, 0.2) == pytest.approx(0.3)
