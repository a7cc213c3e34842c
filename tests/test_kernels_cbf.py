"""The FOV CBF's compiled steps (``kernels.cbf_rows``, ``kernels.active_set``, ``kernels.cbf_step``, ``kernels.libm``)
against the Python they replace, bit for bit: the same operations in the same order."""

from __future__ import annotations

import math
import random

import numpy as np
import pytest

from swarm_runtime.control import active_set, kernels, qp_build, selection
from swarm_runtime.control.cbf import CbfParams, FovCbf
from swarm_runtime.control.kernels import active_set as kas
from swarm_runtime.control.kernels import cbf_rows
from swarm_runtime.control.kernels.libm import libm_pow

pytestmark = pytest.mark.skipif(not kernels.COMPILED, reason="numba not importable or SWARM_NO_JIT set")


def _bits(value):
    """Every float of a nested structure by its hex (-0.0 and 0.0 apart), the rest as it is."""
    if isinstance(value, float):
        return value.hex()
    if isinstance(value, tuple | list):
        return tuple(_bits(v) for v in value)
    return value


def _fields(res) -> dict:
    out = {k: _bits(v) for k, v in res.__dict__.items() if k != "solve_us"}
    out["types"] = tuple(type(j) for j in res.used + res.proximity)
    return out


def _python_twin(params: CbfParams) -> FovCbf:
    """A FovCbf that always runs the Python steps (its compiled state taken away)."""
    cbf = FovCbf(params)
    cbf._compiled = None
    return cbf


def test_libm_pow_is_cpythons_power():
    import numba

    @numba.njit
    def norms(values, out):
        for i in range(values.size):
            out[i] = 2.0 * libm_pow(values[i], 0.5)

    rng = np.random.default_rng(22)
    xs, ys = rng.uniform(-10, 10, 300_000), rng.uniform(-10, 10, 300_000)
    values = np.concatenate([xs * xs + ys * ys, rng.uniform(0, 1e-6, 50_000), [0.0, 1.0, 4.0, 1e300]])
    got = np.empty_like(values)
    norms(values, got)
    want = np.array([2.0 * v**0.5 for v in values.tolist()])
    assert np.array_equal(got.view(np.int64), want.view(np.int64))
    # and the reason it is needed: sqrt is not CPython's ** 0.5 on these values
    assert (2.0 * np.sqrt(values) != want).sum() > 10


def _random_neighbors(rng: random.Random, n: int, ties: bool = False):
    out = [(j, rng.uniform(-1, 6), rng.uniform(-4, 4)) for j in rng.sample(range(40), n)]
    # mirror images: equal h3, equal margins where h3 decides; and an exact duplicate position
    if ties and out:
        j, x, y = out[0]
        out.append((41, x, -y))
        out.append((43, x, y))
    rng.shuffle(out)
    return out


@pytest.mark.parametrize("range_row", [False, True])
def test_rank_and_rows_kernels_equal_python(range_row):
    rng = random.Random(7 + range_row)
    params = CbfParams(range_row=range_row, max_proximity=3)
    t = params.half_fov_tan
    R = params.detection_range if range_row else None
    c = np.zeros(cbf_rows.C_SIZE)
    c[cbf_rows.C_T], c[cbf_rows.C_D], c[cbf_rows.C_R] = t, params.safe_distance, params.detection_range
    c[cbf_rows.C_VMAX], c[cbf_rows.C_GF], c[cbf_rows.C_GS], c[cbf_rows.C_GR] = 0.1, 1.0, 2.0, 2.0
    c[cbf_rows.C_SIDE] = math.sqrt(t * t + 1.0)
    for trial in range(1500):
        nbrs = _random_neighbors(rng, rng.randint(0, 9), ties=trial % 3 == 0)
        prox = _random_neighbors(rng, rng.randint(0, 6))
        chosen = selection.rank_fov(nbrs, t, params.safe_distance, R, params.max_neighbors)
        rows = qp_build.paper_rows(chosen, t, params)
        sensed = selection.rank_proximity(prox, rows.used, params.safe_distance, params.max_proximity)
        qp_build.proximity_rows(rows, sensed, params)

        scored = np.empty((params.max_neighbors, 8))
        arr = np.array(nbrs, dtype=float).reshape(-1, 3)
        n_used = cbf_rows.rank_fov(arr, c, range_row, params.max_neighbors, scored)
        G, g = np.zeros((40, 4)), np.zeros(40)
        k = cbf_rows.paper_rows(scored, n_used, c, range_row, G, g)
        used = np.array([int(v) for v in scored[:n_used, 0]], dtype=np.int64)
        prox_ids = np.zeros(10, dtype=np.int64)
        n_prox = cbf_rows.proximity_rows(
            np.array(prox, dtype=float).reshape(-1, 3), used, n_used, c, 3, G, g, k, prox_ids
        )
        assert used.tolist() == rows.used and prox_ids[:n_prox].tolist() == rows.prox
        per = 4 if range_row else 3
        h = [tuple(scored[a, 3 : 3 + per].tolist()) for a in range(n_used)]
        assert _bits(h) == _bits([hr[1:] for hr in rows.h_report])
        got_rows = [tuple(r) for r in G[: k + n_prox, :3].tolist()]
        assert _bits(got_rows) == _bits([tuple(r) for r in rows.rows])
        assert _bits(g[: k + n_prox].tolist()) == _bits(list(rows.g))


def _random_qp(rng: random.Random):
    m = rng.randint(1, 14)
    rows = [(rng.uniform(-2, 2), rng.uniform(-2, 2), rng.uniform(-1, 1), 0.0) for _ in range(m)]
    if rng.random() < 0.3:  # a duplicated and a parallel row: dependent active sets
        rows.append(rows[0])
        rows.append(tuple(2.0 * v for v in rows[0]))
    g = [rng.uniform(-1, 0.5) for _ in rows]
    d_inv = (0.5, 0.5, 10.0, 1.0)
    q = (rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), rng.uniform(-0.2, 0.2), 0.0)
    return rows, g, d_inv, q


def test_active_set_kernels_equal_python():
    rng = random.Random(2026)
    kinds = {"optimal": 0, "infeasible": 0, "certified": 0}
    for _ in range(3000):
        rows, g, d_inv, q = _random_qp(rng)
        norms = [active_set.row_norm(r, d_inv) for r in rows]
        want = active_set.solve_prepared(d_inv, q, rows, g, norms, n=3)
        R, G_, N_ = np.array(rows), np.array(g), np.array(norms)
        x, act, lam = np.empty(4), np.empty(5, dtype=np.int64), np.empty(5)
        status, k, blocking = kas.solve_prepared(
            R, G_, N_, len(g), 3, np.array(d_inv), np.array(q), x, act, lam
        )
        assert status == {"optimal": 0, "infeasible": 1, "iteration_limit": 2}[want.status]
        assert act[:k].tolist() == list(want.active) and _bits(lam[:k].tolist()) == _bits(
            list(want.multipliers)
        )
        if want.x is not None:
            assert _bits(x.tolist()) == _bits(list(want.x))
            kinds["optimal"] += 1
        else:
            assert blocking == want.blocking
            kinds["infeasible"] += 1
        # certify: the right active set, a wrong one, a random one
        guesses = [list(want.active), sorted(rng.sample(range(len(g)), min(len(g), rng.randint(0, 3))))]
        for guess in guesses:
            ref = active_set.certify_prepared(d_inv, q, rows, g, guess)
            nu = np.empty(5)
            ok = kas.certify(
                R,
                G_,
                len(g),
                np.array(d_inv),
                np.array(q),
                np.array(guess, dtype=np.int64),
                len(guess),
                x,
                nu,
            )
            assert ok == (ref is not None)
            if ok:
                kinds["certified"] += 1
                assert _bits(x.tolist()) == _bits(list(ref[0])) and _bits(nu[: len(guess)].tolist()) == _bits(
                    ref[1]
                )
    assert min(kinds.values()) > 100


def _closed_loop(params: CbfParams, seed: int, steps: int = 120):
    """A drifting swarm seen by one drone: smooth enough that the hot start holds, with neighbours coming
    and going, the task's command turning, and now and then an infeasible QP (the relaxation)."""
    rng = random.Random(seed)
    n = rng.randint(0, 9)
    pos = [(j, rng.uniform(-2, 4), rng.uniform(-3, 3)) for j in rng.sample(range(30), n)]
    vel = [(rng.gauss(0, 0.01), rng.gauss(0, 0.01)) for _ in pos]
    u = [rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1), rng.uniform(-0.5, 0.5)]
    for _ in range(steps):
        pos = [(j, x + vx, y + vy) for (j, x, y), (vx, vy) in zip(pos, vel, strict=True)]
        u = [u[0] + rng.gauss(0, 0.005), u[1] + rng.gauss(0, 0.005), u[2] + rng.gauss(0, 0.02)]
        fov = tuple(p for p in pos if p[1] > 0 and abs(p[2]) < 1.19 * p[1] and math.hypot(p[1], p[2]) < 6)
        prox = tuple(p for p in pos if math.hypot(p[1], p[2]) < 1.0)
        yield fov, tuple(u), prox


@pytest.mark.parametrize(
    "params",
    [
        CbfParams(),
        CbfParams(relaxation="uniform", max_proximity=0),
        CbfParams(range_row=True),
        CbfParams(max_neighbors=2, max_proximity=2, relaxation="fewest-edges"),
        CbfParams(safe_distance=1.2, v_max=0.3),
    ],
    ids=["safe", "paper", "range", "few", "tight"],
)
def test_compiled_solve_equals_the_python_steps_call_by_call(params):
    found_by: dict[str, int] = {}
    for seed in range(40):
        compiled, python = FovCbf(params), _python_twin(params)
        for nbrs, u, prox in _closed_loop(params, seed):
            a, b = compiled.solve(nbrs, u, prox), python.solve(nbrs, u, prox)
            assert _fields(a) == _fields(b)
            found_by[a.solver] = found_by.get(a.solver, 0) + 1
    # the compiled steps answered most calls, and the Python steps the others, on the same state
    assert found_by.get("hot-start", 0) > 1000
    assert sum(v for k, v in found_by.items() if k not in ("hot-start", "speed-limits")) > 0


def test_inputs_the_python_rejects_or_the_arrays_cannot_hold_take_the_python_path():
    cases = [
        (((1, math.nan, 0.5),), (0.1, 0.0, 0.0), ()),  # hold
        (((1, 2.0, 0.5),), (0.1, math.inf, 0.0), ()),  # hold
        (((1, 2.0, 0.5),), (0.1, 0.0), ()),  # hold: u* of two entries
        (((1, 2.0, 0.5), (2, 1.0)), (0.1, 0.0, 0.0), ()),  # ragged: hold
        (((2**60 + 1, 2.0, 0.5), (2**60, 2.5, 0.5)), (0.1, 0.0, 0.3), ()),  # ids beyond float64's integers
        (((1, 2.0, 0.5),), (0.1, 0.0, 0.0), ((1, 0.3, 0.1), (2, math.inf, 0.0))),  # hold
        (((1, 1e200, 0.5),), (0.1, 0.0, 0.0), ()),  # h3 = inf, margin NaN
    ]
    compiled, python = FovCbf(CbfParams()), _python_twin(CbfParams())
    for nbrs, u, prox in cases * 2:
        a, b = compiled.solve(nbrs, u, prox), python.solve(nbrs, u, prox)
        assert _fields(a) == _fields(b)
        assert (
            compiled.solve(((1, 2.0, 0.5),), (0.1, 0.0, 0.0)).solver
            == python.solve(((1, 2.0, 0.5),), (0.1, 0.0, 0.0)).solver
        )


def test_state_carries_over_between_solve_and_solve_robust():
    from swarm_runtime.control.robust_rows import NeighborInput

    params = CbfParams()
    compiled, python = FovCbf(params, robust=True), FovCbf(params, robust=True)
    python._compiled = None
    for i, (nbrs, u, prox) in enumerate(_closed_loop(params, 5, steps=200)):
        if i % 7 == 3:
            inputs = [NeighborInput(j, x, y) for j, x, y in nbrs]
            a, b = compiled.solve_robust(inputs, u), python.solve_robust(inputs, u)
        else:
            a, b = compiled.solve(nbrs, u, prox), python.solve(nbrs, u, prox)
        assert _fields(a) == _fields(b)


def test_the_kernels_tolerances_are_the_pythons():
    assert kas.FEASIBILITY_TOL == active_set.FEASIBILITY_TOL
    assert kas.DEPENDENCE_TOL == active_set._DEPENDENCE_TOL
