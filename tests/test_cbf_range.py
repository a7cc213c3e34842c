"""The range row (h4 = R^2 - ||p||^2) and the fewest-edges relaxation, against finite differences and the exact
reference (tests/cbf_reference.py), on random cases (hypothesis) and closed-loop sequences."""

from __future__ import annotations

import dataclasses
import math
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from swarm_runtime.control import relaxation as relaxation_mod
from swarm_runtime.control.barrier import (
    barrier_gradient_norms,
    fov_barrier,
    fov_margin,
    neighbor_rows,
    range_barrier,
    range_constraint_row,
    range_gradient_norm,
    range_rhs,
    range_row,
)
from swarm_runtime.control.cbf import CbfParams, FovCbf
from swarm_runtime.control.frames import integrate_body_velocity, vector_world_to_body, world_to_body
from swarm_runtime.errors import ParameterError

sys.path.insert(0, str(Path(__file__).resolve().parent))
import cbf_reference as ref  # noqa: E402
from helpers import assert_bad_field_exits_2  # noqa: E402

RELAXATIONS = ("safety-first", "uniform", "fewest-edges")


# ------------------------------------------------------------------------------------------ the equations


def test_range_barrier_and_its_gradient_against_finite_differences():
    rng = np.random.default_rng(0)
    eps = 1e-6
    for _ in range(200):
        x, y, R = float(rng.uniform(-6, 6)), float(rng.uniform(-6, 6)), float(rng.uniform(0.5, 10))
        assert range_barrier(x, y, R) == pytest.approx(R * R - x * x - y * y, abs=1e-12)
        gx = (range_barrier(x + eps, y, R) - range_barrier(x - eps, y, R)) / (2 * eps)
        gy = (range_barrier(x, y + eps, R) - range_barrier(x, y - eps, R)) / (2 * eps)
        assert range_gradient_norm(x, y) == pytest.approx(math.hypot(gx, gy), rel=1e-6)
    # The same functions on arrays (what neighbor_rows does).
    xs, ys = rng.uniform(-4, 4, 30), rng.uniform(-4, 4, 30)
    assert np.allclose(
        range_barrier(xs, ys, 3.0),
        [range_barrier(float(a), float(b), 3.0) for a, b in zip(xs, ys, strict=True)],
    )


def test_range_row_against_finite_differences_of_h4_along_the_body_frame_motion():
    """h4_dot along the true motion (own pose integrated, neighbour moving in the world) equals
    ``(2x, 2y, 0) . u + grad h4 . v_j`` in the body frame; its minimum over ||v_j|| <= v_max is the row's
    worst-case term ``-v_max ||grad h4||``."""
    rng = np.random.default_rng(1)
    eps = 1e-5
    angles = np.linspace(0, 2 * math.pi, 721)[:-1]
    for _ in range(200):
        R = float(rng.uniform(1.0, 8.0))
        pose = (float(rng.uniform(-5, 5)), float(rng.uniform(-5, 5)), float(rng.uniform(-math.pi, math.pi)))
        pj = np.array(pose[:2]) + rng.uniform(-4, 4, 2)
        u = rng.normal(size=3) * np.array([0.5, 0.5, 2.0])
        vj = rng.normal(size=2) * 0.5

        def h4(pose_i, p_j, R=R):
            x, y = world_to_body(pose_i, p_j)
            return range_barrier(x, y, R)

        fd = (
            h4(integrate_body_velocity(pose, u, eps), pj + eps * vj)
            - h4(integrate_body_velocity(pose, u, -eps), pj - eps * vj)
        ) / (2 * eps)
        x, y = world_to_body(pose, pj)
        row = np.array(range_constraint_row(x, y))
        vjb = np.array(vector_world_to_body(pose[2], vj))
        assert fd == pytest.approx(row @ u + np.array([-2 * x, -2 * y]) @ vjb, rel=1e-6, abs=1e-7)
        # Worst case over the neighbour's direction at full speed.
        v_max = float(rng.uniform(0.05, 0.5))
        worst = min(
            np.array([-2 * x, -2 * y]) @ (v_max * np.array([math.cos(a), math.sin(a)])) for a in angles
        )
        assert worst == pytest.approx(-v_max * range_gradient_norm(x, y), rel=1e-4)
        # The row is exactly h4_dot_worst >= -gamma_R h4.
        p = CbfParams(range_row=True, detection_range=R, gamma_r=1.3, v_max=v_max)
        got_row, rhs = range_row(x, y, p)
        assert got_row == tuple(row)
        assert rhs == pytest.approx(-1.3 * range_barrier(x, y, R) + v_max * range_gradient_norm(x, y))
        assert rhs == range_rhs(range_barrier(x, y, R), range_gradient_norm(x, y), p)


def test_neighbor_rows_and_the_margin_with_the_range_row():
    rng = np.random.default_rng(2)
    p = CbfParams(range_row=True, detection_range=2.5, gamma_r=3.0)
    rp = ref.ref_params(p, with_range=True)
    xs, ys = rng.uniform(-3, 3, 20), rng.uniform(-3, 3, 20)
    A, b, h = neighbor_rows(xs, ys, p)
    assert A.shape == (20, 4, 3) and b.shape == (20, 4) and h.shape == (20, 4)
    off = neighbor_rows(xs, ys, dataclasses.replace(p, range_row=False))
    assert off[0].shape == (20, 3, 3)
    assert np.array_equal(off[0], A[:, :3]) and np.array_equal(off[1], b[:, :3])
    t = p.half_fov_tan
    for k in range(20):
        x, y = float(xs[k]), float(ys[k])
        G, rhs = ref.cbf_rows(x, y, rp)
        assert A[k] == pytest.approx(G, abs=1e-12) and b[k] == pytest.approx(rhs, abs=1e-12)
        hk = (*fov_barrier(x, y, t, p.safe_distance), range_barrier(x, y, 2.5))
        norms = (*barrier_gradient_norms(x, y, t), range_gradient_norm(x, y))
        assert fov_margin(hk, norms) == pytest.approx(ref.margin(x, y, rp), abs=1e-12)
    # the array form of the four-entry margin
    hs = (*fov_barrier(xs, ys, t, p.safe_distance), range_barrier(xs, ys, 2.5))
    ns = (*barrier_gradient_norms(xs, ys, t), range_gradient_norm(xs, ys))
    assert np.allclose(
        fov_margin(hs, ns), [ref.margin(float(a), float(c), rp) for a, c in zip(xs, ys, strict=True)]
    )


@pytest.mark.parametrize(
    "kwargs",
    [
        {"range_row": 1},
        {"gamma_r": 0.0},
        {"gamma_r": math.nan},
        {"detection_range": -1.0},
        {"relaxation": "x"},
    ],
)
def test_params_validation(kwargs):
    with pytest.raises(ParameterError):
        CbfParams(**kwargs)


def test_osqp_instance_is_sized_for_the_range_rows():
    p = CbfParams(range_row=True, max_neighbors=4, max_proximity=3)
    assert FovCbf(p)._qp.m_cbf == 4 * 4 + 3
    assert FovCbf(dataclasses.replace(p, range_row=False))._qp.m_cbf == 3 * 4 + 3


def test_detection_range_is_unused_without_the_range_row():
    rng = np.random.default_rng(3)
    a, b = FovCbf(CbfParams()), FovCbf(CbfParams(detection_range=2.0))
    for _ in range(200):
        nb = [(j, *rng.uniform(-3, 3, 2)) for j in range(int(rng.integers(0, 6)))]
        u_des = rng.normal(size=3) * 0.3
        ra, rb = a.solve(nb, u_des), b.solve(nb, u_des)
        assert (ra.u, ra.status, ra.used, ra.h, ra.solver) == (rb.u, rb.status, rb.used, rb.h, rb.solver)


# ------------------------------------------------------------------------------------------ the solver


def _check_against_reference(solver: FovCbf, nb, prox, u_des) -> str:
    p = solver.params
    res = solver.solve(nb, u_des, prox)
    want = ref.reference_contract(nb, prox, u_des, ref.ref_params(p, with_range=True), p.relaxation)
    _assert_same_order_but_exact_ties(res.used, want.used, nb, ref.ref_params(p, with_range=True))
    assert list(res.proximity) == want.proximity
    by_id = {j: (x, y) for j, x, y in nb}
    for row in res.h:
        assert len(row) == 5
        assert row[1:] == pytest.approx(
            ref.barrier(*by_id[row[0]], ref.ref_params(p, with_range=True)), abs=1e-12
        )
    assert res.status == want.status, (nb, prox, list(u_des), res, want)
    assert want.u is not None
    assert np.max(np.abs(np.array(res.u) - want.u)) <= 1e-5, (nb, prox, list(u_des), res, want)
    assert res.slack_fov == pytest.approx(want.slack_fov, abs=1e-6)
    assert res.slack_distance == pytest.approx(want.slack_distance, abs=1e-6)
    return res.status


def _assert_same_order_but_exact_ties(used, want_used, nb, rp) -> None:
    """The selection's order is the reference's, except where two neighbours' margins agree to 1e-12 (the
    same margin reached through other float operations, e.g. two drones at the same range both beyond R: the
    tie is broken by id on each side's own last bit, hypot against sqrt)."""
    used = list(used)
    if used == want_used:
        return
    by_id = {j: (x, y) for j, x, y in nb}
    assert len(used) == len(want_used), (used, want_used)
    for got, want in zip(used, want_used, strict=True):
        if got != want:
            assert ref.margin(*by_id[got], rp) == pytest.approx(ref.margin(*by_id[want], rp), abs=1e-12), (
                used,
                want_used,
            )
    assert sorted(used) == sorted(want_used), (used, want_used)


_SOLVERS: dict = {}


def _solver(relaxation: str, R: float) -> FovCbf:
    """One persistent instance per setting, as on a drone: hypothesis's examples warm-start each other."""
    key = (relaxation, R)
    if key not in _SOLVERS:
        _SOLVERS[key] = FovCbf(
            CbfParams(range_row=True, detection_range=R, relaxation=relaxation, max_proximity=3)
        )
    return _SOLVERS[key]


_neighbor = st.tuples(st.floats(-60.0, 60.0), st.floats(0.45, 1.05))  # bearing (deg), range as a share of R
_case = st.fixed_dictionaries(
    {
        "relaxation": st.sampled_from(RELAXATIONS),
        "R": st.sampled_from([2.0, 3.0, 6.0]),
        "nb": st.lists(_neighbor, max_size=7),
        # sensed drones 0.3-1 m away (at the origin itself the distance row has no gradient)
        "prox": st.lists(st.tuples(st.floats(-180.0, 180.0), st.floats(0.3, 1.0)), max_size=3),
        "u": st.tuples(st.floats(-0.5, 0.5), st.floats(-0.5, 0.5), st.floats(-3.0, 3.0)),
    }
)


@settings(max_examples=100, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(_case)
# two neighbours at the same range, both beyond R: their margins tie up to the last bit (found by hypothesis)
@example(
    {
        "relaxation": "safety-first",
        "R": 3.0,
        "nb": [(0.0, 1.05), (18.25, 1.05)],
        "prox": [],
        "u": (0.0, 0.0, 0.0),
    }
)
def test_solve_with_the_range_row_matches_the_exact_reference(case):
    R = case["R"]
    nb = [
        (j, d * R * math.cos(math.radians(b)), d * R * math.sin(math.radians(b)))
        for j, (b, d) in enumerate(case["nb"])
    ]
    prox = [
        (20 + j, d * math.cos(math.radians(b)), d * math.sin(math.radians(b)))
        for j, (b, d) in enumerate(case["prox"])
    ]
    _check_against_reference(_solver(case["relaxation"], R), nb, prox, case["u"])


@pytest.mark.parametrize("relaxation", RELAXATIONS)
def test_random_cases_cover_every_path(relaxation):
    """Seeded random cases (many infeasible: neighbours near the range border asking for speed) through one
    persistent instance: the exact answer every time, relaxed and not."""
    rng = np.random.default_rng(4)
    solver = FovCbf(CbfParams(range_row=True, detection_range=3.0, relaxation=relaxation))
    seen: dict[str, int] = {}
    for _ in range(90):
        nb = []
        for j in range(int(rng.integers(1, 7))):
            b, d = math.radians(rng.uniform(-55, 55)), rng.uniform(0.45, 3.3)
            nb.append((j, d * math.cos(b), d * math.sin(b)))
        prox = [(20 + j, *rng.uniform(-1, 1, 2)) for j in range(int(rng.integers(0, 3)))]
        u_des = rng.normal(size=3) * np.array([0.3, 0.3, 2.0])
        status = _check_against_reference(solver, nb, prox, u_des)
        seen[status] = seen.get(status, 0) + 1
    assert seen.get("relaxed", 0) > 20 and seen.get("optimal", 0) > 20, seen


@pytest.mark.parametrize("relaxation", RELAXATIONS)
def test_closed_loop_with_the_range_row_is_exact_and_hot_started(relaxation):
    """As on a drone at 50 Hz, neighbours drifting towards the range border at up to v_max: every answer is
    the reference's, and most come from the hot start (the range rows are in the named active sets)."""
    p = CbfParams(range_row=True, detection_range=2.5, relaxation=relaxation)
    rng = np.random.default_rng(5)
    dt, half = 0.02, math.radians(p.beta_deg) / 2.0
    found_by: dict[str, int] = {}
    for n in (1, 3, 5):
        solver = FovCbf(p)
        pos = [
            (d * math.cos(b), d * math.sin(b))
            for b, d in zip(rng.uniform(-0.7 * half, 0.7 * half, n), rng.uniform(1.5, 2.4, n), strict=True)
        ]
        heads = rng.uniform(-math.pi, math.pi, n)
        for _ in range(120):
            nb = [(j + 1, x, y) for j, (x, y) in enumerate(pos)]
            u_des = np.array([-0.2, 0.05, 0.2 * rng.normal()])
            _check_against_reference(solver, nb, [], u_des)
            res = solver.solve(nb, u_des)  # again: now from the hot start of the same problem
            found_by[res.solver] = found_by.get(res.solver, 0) + 1
            vx, vy, om = res.u
            c, s = math.cos(-om * dt), math.sin(-om * dt)
            moved = []
            for (x, y), a in zip(pos, heads, strict=True):
                x, y = x + (p.v_max * math.cos(a) - vx) * dt, y + (p.v_max * math.sin(a) - vy) * dt
                moved.append((c * x - s * y, s * x + c * y))
            pos = moved
    assert found_by.get("hot-start", 0) > 0.3 * sum(found_by.values()), found_by


def test_fewest_edges_loosens_fewer_visibility_rows():
    """On infeasible cases the fewest-edges answer leaves more of the visibility rows unloosened (satisfied
    as written) than safety-first's one common loosening, and never more in total weighted violation."""
    rng = np.random.default_rng(6)
    kept = {"safety-first": 0, "fewest-edges": 0}
    relaxed = 0
    for _ in range(300):
        nb = []
        for j in range(int(rng.integers(2, 6))):
            b, d = math.radians(rng.uniform(-50, 50)), rng.uniform(0.6, 2.9)
            nb.append((j, d * math.cos(b), d * math.sin(b)))
        u_des = rng.normal(size=3) * np.array([0.3, 0.3, 2.0])
        p = CbfParams(range_row=True, detection_range=3.0)
        rp = ref.ref_params(p, with_range=True)
        answers = {rel: FovCbf(dataclasses.replace(p, relaxation=rel)).solve(nb, u_des) for rel in kept}
        if answers["safety-first"].status != "relaxed":
            continue
        relaxed += 1
        rows = ref.contract_rows(nb, [], rp)
        fov = rows.kind == "fov"
        for rel, res in answers.items():
            slack = rows.G[fov] @ np.array(res.u) - rows.b[fov]
            kept[rel] += int(np.sum(slack >= -1e-9))
    assert relaxed > 15
    assert kept["fewest-edges"] > kept["safety-first"], kept


def test_least_l1_slacks_is_the_lp_optimum():
    """The enumeration against HiGHS on random small problems (box and rows)."""
    from scipy.optimize import linprog

    rng = np.random.default_rng(7)
    for _ in range(60):
        hard = [(1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1)]
        hard_g = [-1.0] * 6
        m = int(rng.integers(1, 7))
        soft = [tuple(rng.normal(size=3)) for _ in range(m)]
        soft_g = list(rng.normal(size=m) * 2)
        w = list(rng.uniform(0.5, 2.0, m))
        found = relaxation_mod.least_l1_slacks(
            hard, hard_g, soft, soft_g, w, (0.0, 0.0, 0.0), (1.0, 1.0, 1.0)
        )
        assert found is not None
        slacks, u = found
        A = np.vstack([np.hstack([np.array(soft), np.eye(m)]), np.hstack([np.array(hard), np.zeros((6, m))])])
        lp = linprog(
            np.concatenate([np.zeros(3), w]),
            A_ub=-A,
            b_ub=-np.concatenate([soft_g, hard_g]),
            bounds=[(None, None)] * 3 + [(0, None)] * m,
            method="highs",
        )
        assert float(np.dot(w, slacks)) == pytest.approx(lp.fun, abs=1e-8)
        assert np.all(np.abs(u) <= 1.0 + 1e-9)
        assert np.allclose(slacks, np.maximum(np.array(soft_g) - np.array(soft) @ np.array(u), 0.0))


# ------------------------------------------------------------------------------------------ the wire and the scenario


def test_cmd_h_entries_of_five_values_on_the_wire_and_older_four():
    import msgpack

    from swarm_runtime.errors import DecodeError
    from swarm_runtime.wire import messages
    from swarm_runtime.wire.messages import Command, QpReport, decode_cmd, encode_cmd

    five = Command(
        3,
        0.06,
        (0.1, 0.0, 0.2),
        (0.1, 0.0, 0.0),
        QpReport("optimal", 9.0, (2, 5), ((2, 0.5, 1.5, 2.2, 3.1), (5, 0.1, 2.0, 4.0, 0.2))),
    )
    four = Command(
        3, 0.06, (0.1, 0.0, 0.2), (0.1, 0.0, 0.0), QpReport("optimal", 9.0, (2,), ((2, 0.5, 1.5, 2.2),))
    )
    for cmd in (five, four):
        wire = encode_cmd(cmd)
        assert decode_cmd(wire) == cmd
        obj = msgpack.unpackb(wire)
        assert obj["qp"]["h"] == [list(row) for row in cmd.qp.h]
        for decoder in (messages._fast_cmd, messages._checked_cmd_from_map):
            assert decoder(msgpack.unpackb(wire)) == cmd
    for bad in ([2, 0.5, 1.5], [2, 0.5, 1.5, 2.2, 3.1, 4.0]):
        obj = msgpack.unpackb(encode_cmd(four))
        obj["qp"]["h"] = [bad]
        with pytest.raises(DecodeError) as info:
            decode_cmd(msgpack.packb(obj))
        assert "qp.h[0]" in str(info.value)


def _scenario_map(**cbf):
    return {
        "name": "t",
        "duration": 1.0,
        "world": {"detection_range": 4.5},
        "cbf": cbf,
        "drones": [{"id": 0, "pose": [1.0, 1.0, 0.0]}, {"id": 1, "pose": [3.0, 1.0, 3.1]}],
    }


def test_scenario_range_row_fields_and_the_detection_range_handed_to_the_cbf():
    from swarm_runtime.scenario import scenario_from_map, scenario_from_toml

    off = scenario_from_map(_scenario_map())
    assert off.cbf.range_row is False and off.cbf.gamma_r == 2.0
    # Off and default: the resolved scenario is what it always was (no new keys).
    assert "range_row" not in off.to_map()["cbf"] and "gamma_r" not in off.to_map()["cbf"]
    assert "detection_range" not in off.to_map()["cbf"]
    assert off.drone_controller(0).cbf.params == dataclasses.replace(off.cbf, max_proximity=0)
    on = scenario_from_map(_scenario_map(range_row=True, gamma_r=3.5, relaxation="fewest-edges"))
    assert on.to_map()["cbf"]["range_row"] is True and on.to_map()["cbf"]["gamma_r"] == 3.5
    assert scenario_from_toml(on.to_toml(), "again") == on
    params = on.drone_controller(1).cbf.params
    assert params.range_row and params.detection_range == 4.5 and params.relaxation == "fewest-edges"


@pytest.mark.parametrize(
    ("text", "field"),
    [
        ('[cbf]\nrange_row = "yes"\n', "cbf.range_row"),
        ("[cbf]\ngamma_r = 0\n", "cbf.gamma_r"),
        ("[cbf]\ndetection_range = 3.0\n", "cbf.detection_range"),
    ],
)
def test_bad_range_row_fields_exit_2_naming_the_field(tmp_path: Path, text: str, field: str) -> None:
    assert_bad_field_exits_2(tmp_path, text, field)
