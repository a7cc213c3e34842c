"""The tracked variants' kernels against what they replace, bit for bit: the pruned ``fewest-edges``
enumeration (``kernels/robust_vertices.py``) against the full one (``kernels/vertices.py``), and the velocity
estimator's compiled fits (``kernels/tracks.py``) against ``VelocityEstimator._fit``."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from swarm_runtime.control import kernels
from swarm_runtime.control.barrier import speed_polygon

pytestmark = pytest.mark.skipif(not kernels.COMPILED, reason="the kernels are the Python code without numba")


def _bits(values) -> list[str]:
    return [float(v).hex() for v in values]


# ------------------------------------------------------------------- the pruned vertex enumeration


def _robust_l1_problem(rng: np.random.Generator, sides: int = 8):
    """A problem shaped as ``_fewest_edges`` poses it: distance rows, the speed polygon and omega's bounds
    hard; per neighbour h1 and h2 at both ends of the omega interval and the range row soft; and the
    region ``(reach_v, reach_omega)`` the caller gives."""
    v_max, omega_max = float(rng.uniform(0.3, 1.5)), float(rng.uniform(0.5, 2.0))
    normals, offset = speed_polygon(v_max, sides)
    hard, hard_g = [], []
    for _ in range(int(rng.integers(0, 8))):  # distance rows (-2x, -2y, 0)
        x, y = rng.normal(size=2) * 1.5
        hard.append((-2.0 * x, -2.0 * y, 0.0))
        hard_g.append(float(rng.normal() * 0.8 - 0.3))
    hard += [(-float(nx), -float(ny), 0.0) for nx, ny in normals] + [(0.0, 0.0, 1.0), (0.0, 0.0, -1.0)]
    hard_g += [-offset] * sides + [-omega_max, -omega_max]
    soft, soft_g = [], []
    t = math.tan(math.radians(rng.uniform(20, 60)))
    for _ in range(int(rng.integers(1, 7))):
        x, y = rng.uniform(0.3, 6.0), rng.uniform(-3.0, 3.0)
        r = 0.0 if rng.random() < 0.3 else float(rng.uniform(0.0, 0.5))
        spread = r * math.sqrt(t * t + 1.0)
        for side in (1.0, -1.0):
            omega = t * y - x if side > 0 else t * y + x
            rhs = float(rng.normal() * rng.choice([0.05, 0.5, 5.0]))
            soft += [(-t, -side, omega - spread), (-t, -side, omega + spread)]
            soft_g += [rhs, rhs]
        soft.append((2.0 * x, 2.0 * y, 0.0))
        soft_g.append(float(rng.normal() * rng.choice([0.1, 2.0, 20.0])))
    weights = [1.0 / max(math.hypot(a, b), 1e-12) for a, b, _ in soft]
    u_star = tuple(rng.normal(size=3) * np.array([0.5, 0.5, 1.0]))
    H = tuple(rng.uniform(0.5, 2.0, 3))
    reach_v = (offset + 1e-9 * (1.0 + offset)) / math.cos(math.pi / sides)
    reach = (reach_v, omega_max + 1e-9 * (1.0 + omega_max))
    return hard, hard_g, soft, soft_g, weights, u_star, H, reach


def _both(problem, reach):
    from swarm_runtime.control.kernels.robust_vertices import least_l1_vertex_pruned
    from swarm_runtime.control.kernels.vertices import least_l1_vertex

    hard, hard_g, soft, soft_g, weights, u_star, H = problem
    args = [np.array(a, dtype=float).reshape(shape) for a, shape in (
        (hard, (-1, 3)), (hard_g, (-1,)), (soft, (-1, 3)), (soft_g, (-1,)), (weights, (-1,)),
        (u_star, (3,)), (H, (3,)),
    )]  # fmt: skip
    out = []
    for fn, extra in ((least_l1_vertex, ()), (least_l1_vertex_pruned, reach)):
        slacks, u = np.full(len(soft), np.nan), np.full(3, np.nan)
        found = fn(*args, False, 0.0, 0.0, slacks, u, *extra)
        out.append((bool(found), _bits(slacks) if found else None, _bits(u) if found else None))
    return out


def test_pruned_enumeration_equals_the_full_one_bit_for_bit():
    """Leaving out the planes that miss the speed limits' region changes no answer: the same found flag,
    slacks and vertex to the bit, on problems shaped as the tracked rows (the planes left out are most of
    them) and with a few feasible-everywhere or infeasible-everywhere rows."""
    rng = np.random.default_rng(22)
    relaxed = pruned_somewhere = 0
    for _ in range(1500):
        *problem, reach = _robust_l1_problem(rng, int(rng.choice([8, 8, 6, 12])))
        full, pruned = _both(problem, reach)
        assert pruned == full, problem
        relaxed += full[0]
        reach_v, reach_omega = reach
        pruned_somewhere += any(
            abs(b) > math.hypot(r[0], r[1]) * reach_v + abs(r[2]) * reach_omega + 1e-3
            for r, b in zip(problem[2], problem[3], strict=True)
        )
    assert relaxed > 500 and pruned_somewhere > 500  # the answers and the pruning both exercised


def test_pruned_enumeration_on_the_box_problems():
    """The box problems of tests/test_kernels.py (|vx|, |vy| <= v_max: inside the disc of radius
    sqrt(2) v_max) give the full enumeration's answer to the bit."""
    from test_kernels import _random_l1_problem

    rng = np.random.default_rng(7)
    for _ in range(1500):
        hard, hard_g, soft, soft_g, w, u_star, H, v_fixed = _random_l1_problem(rng)
        if v_fixed is not None:
            continue
        v_max, omega_max = -hard_g[0], -hard_g[4]
        tol_v, tol_o = v_max + 1e-9 * (1.0 + v_max), omega_max + 1e-9 * (1.0 + omega_max)
        full, pruned = _both((hard, hard_g, soft, soft_g, w, u_star, H), (math.sqrt(2.0) * tol_v, tol_o))
        assert pruned == full


def test_fewest_edges_commands_equal_without_the_pruning(monkeypatch):
    """``FovCbf.solve_robust`` with ``fewest-edges`` on random robust problems (discs, estimates, proximity
    drones): every command bit for bit the one of the full enumeration (``reach`` dropped)."""
    from swarm_runtime.control import relaxation
    from swarm_runtime.control.cbf import CbfParams, FovCbf
    from swarm_runtime.control.robust_rows import NeighborInput

    rng = np.random.default_rng(12)
    params = dataclasses.replace(CbfParams(range_row=True, detection_range=3.0), relaxation="fewest-edges")
    problems = []
    for _ in range(500):
        nb = []
        for j in range(int(rng.integers(2, 7))):
            b, d = math.radians(rng.uniform(-50, 50)), rng.uniform(0.5, 3.2)
            e = None if rng.random() < 0.5 else float(rng.uniform(0.01, 0.5))
            v = rng.normal(size=2) * 0.2 if e is not None else (0.0, 0.0)
            r = float(rng.uniform(0.0, 0.3)) if rng.random() < 0.8 else 0.0
            nb.append(NeighborInput(j, d * math.cos(b), d * math.sin(b), r, float(v[0]), float(v[1]), e))
        prox = [(10 + k, *(rng.normal(size=2) * 0.8), float(rng.uniform(0, 0.1))) for k in range(3)]
        problems.append((nb, rng.normal(size=3) * np.array([0.3, 0.3, 2.0]), prox))
    pruned = FovCbf(params, robust=True)
    got = [pruned.solve_robust(nb, u_des, prox) for nb, u_des, prox in problems]
    full_slacks = relaxation.least_l1_slacks

    def unpruned(*args, reach=None):
        return full_slacks(*args)

    monkeypatch.setattr(relaxation, "least_l1_slacks", unpruned)
    reference = FovCbf(params, robust=True)
    want = [reference.solve_robust(nb, u_des, prox) for nb, u_des, prox in problems]
    relaxed = 0
    for a, b in zip(got, want, strict=True):
        assert (a.status, _bits(a.u), a.slack_fov, a.slack_distance) == (
            b.status,
            _bits(b.u),
            b.slack_fov,
            b.slack_distance,
        )
        relaxed += a.status == "relaxed"
    assert relaxed > 30


# ------------------------------------------------------------------- the velocity estimator's fits


def test_window_fits_equal_the_python_fit_bit_for_bit():
    """``window_fits`` (both fits) against ``VelocityEstimator._fit`` on random windows: uneven frame times,
    offsets far from 0 (the shifted sums), noise from none to large, each error bound."""
    from swarm_runtime.control.estimator import RECENT, VelocityEstimator
    from swarm_runtime.control.kernels.tracks import window_fits

    rng = np.random.default_rng(5)
    est = VelocityEstimator(0.5, 0.5, 0.1, 0.005)
    for _ in range(3000):
        n = int(rng.integers(3, 40))
        t = np.cumsum(rng.uniform(0.005, 0.05, n)) + rng.uniform(0, 1000)
        v = rng.normal(size=2) * 0.3
        p0 = rng.normal(size=2) * rng.choice([1.0, 100.0])
        noise = rng.choice([0.0, 1e-4, 1e-2, 0.3])
        frames = [
            (float(ti), float(p0[0] + v[0] * ti + rng.normal() * noise), float(p0[1] + v[1] * ti + rng.normal() * noise),
             float(rng.uniform(0, 0.1)))
            for ti in t
        ]  # fmt: skip
        now = float(t[-1] + rng.uniform(0, 0.2))
        rows = np.array(frames + [(0.0, 0.0, 0.0, 0.0)] * 3)  # rows past the window are not read
        start = 0
        out = np.full(6, np.nan)
        window_fits(rows, start, n, now, est.accel_max, RECENT, out)
        assert _bits(out[:3]) == _bits(est._fit(frames, now))
        if n > RECENT:
            assert _bits(out[3:]) == _bits(est._fit(frames[-RECENT:], now))


def test_estimator_streams_equal_the_python_path(monkeypatch):
    """A stream of frames with gaps, repeats, a velocity jump (the model check's restart) and forgotten
    neighbours: every estimate of the compiled path equals the plain-Python path's to the bit."""
    from swarm_runtime.control import estimator as estimator_mod

    def stream(compiled: bool) -> list:
        monkeypatch.setattr(estimator_mod.kernels, "COMPILED", compiled)
        rng = np.random.default_rng(9)
        est = estimator_mod.VelocityEstimator(0.5, 0.5, 0.1, 0.005)
        got = []
        pos = {j: rng.normal(size=2) for j in range(4)}
        vel = {j: rng.normal(size=2) * 0.2 for j in range(4)}
        for tick in range(1500):
            t = tick * 0.02
            for j in range(4):
                if tick == 700 + 50 * j:
                    vel[j] = -vel[j] * 2.0  # a jump: the model check restarts the window
                pos[j] = pos[j] + vel[j] * 0.02
                if rng.random() < 0.8:
                    age = int(rng.integers(0, 4))
                    noisy = pos[j] + rng.normal(size=2) * 0.01
                    est.add(
                        j, t - age * 0.02, (float(noisy[0]), float(noisy[1])), float(rng.uniform(0, 0.05))
                    )
                if tick % 300 == 299 and j == tick // 300 % 4:
                    est.forget(j)
                got.append(est.estimate(j, t))
        return got

    python, compiled = stream(False), stream(True)
    assert len({e.samples for e in compiled}) > 10  # fits of many window sizes, and worst cases
    assert [(e.vx.hex(), e.vy.hex(), e.e.hex(), e.samples) for e in compiled] == [
        (e.vx.hex(), e.vy.hex(), e.e.hex(), e.samples) for e in python
    ]


# ------------------------------------------------------------------- the sweep's sensing figures


def _reference_sensing_errors(rec, scenario, window_s, bound):
    """``sweep.sensing.sensing_errors`` as it was (the plain walk over every pair and tick, the trig per
    point): the reference of the faster one."""
    from swarm_runtime.sweep.sensing import SensingErrors, _bearing_error, _body

    states = rec.world_states()
    poses = {st.tick: {int(r[0]): (r[1], r[2], r[3]) for r in st.poses} for st in states}
    edges = {st.tick: {(int(a), int(b)) for a, b in st.edges} for st in states}
    eps0, eps1 = bound
    D = scenario.cbf.safe_distance
    first_close = {}
    for st in states:
        p = poses[st.tick]
        ids = sorted(p)
        for a, i in enumerate(ids):
            for j in ids[a + 1 :]:
                if (i, j) not in first_close and math.hypot(p[i][0] - p[j][0], p[i][1] - p[j][1]) < D:
                    first_close[i, j] = st.tick
    window = round(window_s / scenario.dt)
    worst_ratio = dict.fromkeys(first_close, 0.0)
    max_r = max_b = max_p = max_now = 0.0
    delivered = 0
    for i, series in rec.detections().items():
        for tick, det in series:
            now = poses.get(tick)
            if now is None:
                continue
            truth = edges[tick]
            delivered += sum(1 for j, _, _ in det.neighbors if (i, j) in truth)
            for points, captured in ((det.neighbors, det.captured), (det.proximity, det.proximity_captured)):
                c = tick if captured is None else captured
                then = poses.get(c)
                if then is None:
                    continue
                for j, x, y in points:
                    if j not in then or i not in then:
                        continue
                    tx, ty = _body(then[i], then[j][0], then[j][1])
                    r_true = math.hypot(tx, ty)
                    err = math.hypot(x - tx, y - ty)
                    max_r = max(max_r, abs(math.hypot(x, y) - r_true))
                    max_b = max(max_b, _bearing_error((x, y), (tx, ty)))
                    max_p = max(max_p, err)
                    nx, ny = _body(now[i], now[j][0], now[j][1])
                    max_now = max(max_now, math.hypot(x - nx, y - ny))
                    pair = (min(i, j), max(i, j))
                    start = first_close.get(pair)
                    if start is not None and start - window <= tick <= start:
                        b = eps0 + eps1 * r_true
                        ratio = err / b if b > 0 else (math.inf if err > 0 else 0.0)
                        worst_ratio[pair] = max(worst_ratio[pair], ratio)
    true_total = sum(len(e) for e in edges.values())
    return SensingErrors(
        max_range_error=max_r,
        max_bearing_error_deg=math.degrees(max_b),
        max_position_error=max_p,
        max_error_now=max_now,
        camera_recall=delivered / true_total if true_total else None,
        collisions_beyond_bound=sum(1 for r in worst_ratio.values() if r > 1.0),
        collision_error_ratio=max(worst_ratio.values()) if worst_ratio else None,
    )


@pytest.mark.parametrize("level", ["good", "poor"])
def test_sensing_errors_equal_the_plain_walk(level, tmp_path):
    """The sweep's sensing figures (the first close tick of each pair found on all ticks at once, the
    trig once per pose) equal the plain walk's to the bit, with a safe distance from none to most pairs
    close and the error bounds of the level and of none."""
    from pathlib import Path

    from swarm_runtime.scenario import scenario_from_toml
    from swarm_runtime.sweep.engine import run_lockstep
    from swarm_runtime.sweep.sensing import error_bound, sensing_errors
    from swarm_runtime.sweep.spec import load_sweep

    # The reduced sensing sweep cut to one run per variant and level (its starts are drawn up front).
    text = (Path(__file__).parents[1] / "benchmarks" / "sweep_sensing_reduced.toml").read_text()
    text = text.replace("counts = [4, 8, 12]", "counts = [6]").replace("seeds = 3", "seeds = 1")
    (tmp_path / "mini.toml").write_text(text)
    spec = next(
        r
        for r in load_sweep(str(tmp_path / "mini.toml")).runs()
        if (r.variant, r.level) == ("tracked", level)
    )
    run = run_lockstep(dataclasses.replace(scenario_from_toml(spec.scenario_toml, "<t>"), duration=3.0))
    checked_close = 0
    for D in (0.01, run.scenario.cbf.safe_distance, 1.5, 3.0, 8.0):
        scenario = dataclasses.replace(
            run.scenario, cbf=dataclasses.replace(run.scenario.cbf, safe_distance=D)
        )
        for bound in (error_bound(run.scenario), (0.0, 0.0), (0.01, 0.05)):
            got = sensing_errors(run, scenario, window_s=1.0, bound=bound)
            want = _reference_sensing_errors(run, scenario, 1.0, bound)
            assert got == want
            checked_close += want.collision_error_ratio is not None
    assert checked_close >= 6  # the collision windows exercised
