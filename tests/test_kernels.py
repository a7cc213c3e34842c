"""The compiled kernels against the Python they replace, bit for bit (``swarm_runtime.control.kernels``)."""

from __future__ import annotations

import math
import random

import numpy as np
import pytest

from swarm_runtime.control import coverage, kernels
from swarm_runtime.control.kernels.cell import uniform_cell_moments

pytestmark = pytest.mark.skipif(not kernels.COMPILED, reason="numba not importable or SWARM_NO_JIT set")

ROOM = ((0.0, 0.0), (10.0, 0.0), (10.0, 6.0), (0.0, 6.0))


def _python_moments(p, neighbors, bounds, r):
    """The uniform cell by the Python functions (the reference the kernel must equal bit for bit)."""
    polygon = coverage.voronoi_polygon(p, neighbors, bounds)
    if not polygon:
        return (False, 0.0, 0.0, 0.0, 0.0)
    triangles, sectors = coverage._fan(float(p[0]), float(p[1]), polygon, r)
    return (True, *coverage._uniform_sums(triangles, sectors, r))


def _kernel_moments(p, neighbors, bounds, r):
    nbrs = np.array(neighbors, dtype=float).reshape(-1, 2)
    q = np.array(coverage.ccw(bounds), dtype=float)
    return uniform_cell_moments(float(p[0]), float(p[1]), nbrs, q, r, (2.0 / 3.0) * r**3, 0.5 * r * r, r**4)


def _bits(values) -> tuple:
    return tuple(v if isinstance(v, bool) else float(v).hex() for v in values)


def _random_case(rng: random.Random):
    kind = rng.random()
    if kind < 0.1:  # a convex random polygon as Q (a hexagon-ish), not the room
        cx, cy, rad = rng.uniform(-5, 5), rng.uniform(-5, 5), rng.uniform(0.5, 8)
        angles = sorted(rng.uniform(0, 2 * math.pi) for _ in range(rng.randint(3, 9)))
        bounds = tuple((cx + rad * math.cos(a), cy + rad * math.sin(a)) for a in angles)
        if rng.random() < 0.5:
            bounds = bounds[::-1]  # clockwise: ccw() must turn it
    else:
        bounds = ROOM
    p = (rng.uniform(-1, 11), rng.uniform(-1, 7))
    n = rng.randint(0, 14)
    nbrs = [(rng.uniform(-1, 11), rng.uniform(-1, 7)) for _ in range(n)]
    if n and rng.random() < 0.1:
        nbrs.append(p)  # a neighbour on top of the drone: no bisector
    if n and rng.random() < 0.1:
        nbrs.append(nbrs[0])  # the same neighbour twice
    if rng.random() < 0.1:  # neighbours very near: a tiny cell
        nbrs += [(p[0] + rng.uniform(-1e-3, 1e-3), p[1] + rng.uniform(-1e-3, 1e-3)) for _ in range(3)]
    r = rng.choice([rng.uniform(0.05, 1.0), rng.uniform(1.0, 4.0), rng.uniform(4.0, 20.0), 2.0, 3.0])
    return p, nbrs, bounds, r


def test_uniform_cell_kernel_equals_python_bit_for_bit():
    rng = random.Random(20261222)
    with_sectors = empty = 0
    for _ in range(6000):
        p, nbrs, bounds, r = _random_case(rng)
        want = _python_moments(p, nbrs, bounds, r)
        got = _kernel_moments(p, nbrs, bounds, r)
        assert _bits(got) == _bits(want), (p, nbrs, bounds, r)
        empty += not want[0]
        polygon = coverage.voronoi_polygon(p, nbrs, bounds)
        if polygon and coverage._fan(float(p[0]), float(p[1]), polygon, r)[1]:
            with_sectors += 1
    assert with_sectors > 1000 and empty > 50  # both kinds of piece, and empty cells, were exercised


@pytest.mark.parametrize(
    ("p", "r"),
    [((5.0, 3.0), 3.0), ((5.0, 3.0), 100.0), ((0.0, 0.0), 1.0), ((5.0, 3.0), 0.5), ((12.0, 3.0), 1.0)],
)
def test_uniform_cell_kernel_special_cells(p, r):
    """Tangent edges (p = (5, 3), r = 3 in the 10 x 6 room), the whole room, a corner, the whole disc,
    a drone outside Q."""
    for nbrs in ([], [(6.0, 3.0)], [(5.0, 3.0)]):
        assert _bits(_kernel_moments(p, nbrs, ROOM, r)) == _bits(_python_moments(p, nbrs, ROOM, r))


def test_cell_moments_takes_the_kernel_and_agrees_with_python():
    """``coverage.cell_moments`` (the kernel when compiled) against the Python path, through the public API."""
    rng = random.Random(7)
    for _ in range(500):
        p, nbrs, bounds, r = _random_case(rng)
        m = coverage.cell_moments(p, nbrs, bounds, r)
        found, mass, mx, my, second = _python_moments(p, nbrs, bounds, r)
        if not found:
            assert (m.mass, m.second, m.first) == (0.0, 0.0, (float(p[0]), float(p[1])))
            continue
        want = (mass, mx + p[0] * mass, my + p[1] * mass, second)
        assert _bits((m.mass, *m.first, m.second)) == _bits(want)


# ------------------------------------------------------------------- the fewest-edges vertex enumeration


def _random_l1_problem(rng: np.random.Generator):
    v_max, omega_max = rng.uniform(0.3, 1.5), rng.uniform(0.5, 2.0)
    hard = [(1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1)]
    hard_g = [-v_max, -v_max, -v_max, -v_max, -omega_max, -omega_max]
    for _ in range(int(rng.integers(0, 6))):  # distance rows on (vx, vy)
        a = rng.normal(size=2)
        hard.append((a[0], a[1], 0.0))
        hard_g.append(float(rng.normal() * 0.3 - 0.5))
    m = int(rng.integers(1, 14))
    soft = [tuple(rng.normal(size=3)) for _ in range(m)]
    if m > 1 and rng.random() < 0.3:
        soft[1] = soft[0]  # a duplicated row: dependent triples, a degenerate vertex
    if rng.random() < 0.2:
        soft.append((soft[0][0] * 2.0, soft[0][1] * 2.0, soft[0][2] * 2.0))  # a parallel row
    soft_g = list(rng.normal(size=len(soft)) * 2)
    w = list(rng.uniform(0.5, 2.0, len(soft)))
    u_star = tuple(rng.normal(size=3))
    H = tuple(rng.uniform(0.5, 2.0, 3))
    v_fixed = (
        (float(rng.uniform(-v_max, v_max)), float(rng.uniform(-v_max, v_max))) if rng.random() < 0.2 else None
    )
    if v_fixed is not None:
        hard, hard_g = [(0.0, 0.0, 1.0), (0.0, 0.0, -1.0)], [-omega_max, -omega_max]
    return hard, hard_g, soft, soft_g, w, u_star, H, v_fixed


def test_fewest_edges_kernel_within_1e12_of_numpy():
    """The compiled enumeration (scalar elimination) against numpy's (LAPACK / BLAS): the same vertex up
    to round-off: slacks, u and the weighted sum within 1e-12 (the values are O(1))."""
    from swarm_runtime.control import relaxation

    rng = np.random.default_rng(20261222)
    exact = 0
    for _ in range(1500):
        problem = _random_l1_problem(rng)
        want = relaxation.least_l1_slacks_numpy(*problem)
        got = relaxation.least_l1_slacks(*problem)
        assert (got is None) == (want is None), problem
        if want is None:
            continue
        assert len(got[0]) == len(want[0])
        assert np.max(np.abs(np.subtract(got[0], want[0])), initial=0.0) <= 1e-12, problem
        assert np.max(np.abs(np.subtract(got[1], want[1]))) <= 1e-12, problem
        w = problem[4]
        assert abs(float(np.dot(w, got[0])) - float(np.dot(w, want[0]))) <= 1e-12
        exact += got == want
    assert exact > 0  # most agree to the bit; the test bounds the rest


def test_coverage_command_kernel_equals_the_python_chain_bit_for_bit():
    """``tasks.desired_input``'s coverage command (one kernel for the uniform density) against the Python
    chain it replaces: ``neighbors_to_world``, ``voronoi_centroid``, ``coverage_law_body``."""
    from swarm_runtime.control import tasks

    rng = random.Random(3)
    for _ in range(3000):
        p, nbrs, bounds, r = _random_case(rng)
        pose = (p[0], p[1], rng.uniform(-math.pi, math.pi))
        detections = tuple((j, rng.uniform(-4, 4), rng.uniform(-4, 4)) for j in range(len(nbrs)))
        if rng.random() < 0.05:
            detections += ((99, 0.0, 0.0),)  # a detection on top of the drone
        k_prop = rng.choice([0.5, 1.0, rng.uniform(0.1, 2.0)])
        world = tasks.neighbors_to_world(pose, detections)
        found, mass, mx, my, _ = _python_moments(pose[:2], world, bounds, r)  # the cell in Python
        centroid = (pose[0], pose[1])  # voronoi_centroid's rule for a cell of no mass
        if found and not mass <= 1e-12:
            centroid = coverage.CellMoments(mass, (mx + pose[0] * mass, my + pose[1] * mass), 0.0).centroid
        want = coverage.coverage_law_body(pose, centroid, k_prop)
        got = coverage.coverage_command_body(pose, detections, bounds, r, None, k_prop)
        assert _bits(got) == _bits(want), (pose, detections, bounds, r, k_prop)


def test_gaussian_cell_kernel_equals_numpy_bit_for_bit():
    """The compiled Gaussian cell against ``cell_pieces`` + ``_gaussian_moments`` (numpy), bit for bit,
    over sigmas from a tenth of the cell to several cells (panel counts from 1 to the cap)."""
    from swarm_runtime.control.kernels.gaussian import gaussian_cell_moments

    rng = random.Random(11)
    for _ in range(1500):
        p, nbrs, bounds, r = _random_case(rng)
        dens = coverage.Density("gaussian", (rng.uniform(-2, 12), rng.uniform(-2, 8)), rng.choice(
            [rng.uniform(0.05, 0.5), rng.uniform(0.5, 3.0), 1.0, rng.uniform(3.0, 30.0)]
        ))  # fmt: skip
        polygon = coverage.voronoi_polygon(p, nbrs, bounds)
        if polygon:
            pieces = coverage.cell_pieces(p, polygon, r)
            want = (True, *coverage._gaussian_moments(pieces, dens))
        else:
            want = (False, 0.0, 0.0, 0.0, 0.0)
        got = gaussian_cell_moments(
            float(p[0]), float(p[1]), np.array(nbrs, dtype=float).reshape(-1, 2),
            np.array(coverage.ccw(bounds), dtype=float), r, dens.mean[0], dens.mean[1], dens.sigma,
            1.0 / (2.0 * dens.sigma**2), coverage._U, coverage._W, coverage.PANEL_SIGMAS,
            coverage.PANEL_ANGLE, coverage.MAX_PANELS,
        )  # fmt: skip
        assert _bits(got) == _bits(want), (p, nbrs, bounds, r, dens)


# ------------------------------------------------------------- what "the same operations" rests on


def test_compiled_libm_is_the_interpreters_and_no_fma():
    """The facts the kernels' bit-identity rests on, on this machine: numba's ``sin`` / ``cos`` / ``atan2``
    / ``sqrt`` / ``exp`` are CPython's ``math`` ones (the same libm) and numpy's float64 ufuncs; its
    ``hypot`` is numpy's (CPython's ``math.hypot`` has its own algorithm: the kernels never mix them); and
    LLVM does not contract ``a * b + c`` into an FMA (no ``fastmath``)."""
    import numba

    @numba.njit
    def unary(x, out):
        for i in range(x.size):
            v = x[i]
            out[0, i] = math.sin(v)
            out[1, i] = math.cos(v)
            out[2, i] = math.sqrt(abs(v))
            out[3, i] = math.exp(-abs(v))

    @numba.njit
    def binary(x, y, out):
        for i in range(x.size):
            out[0, i] = math.atan2(x[i], y[i])
            out[1, i] = math.hypot(x[i], y[i])
            out[2, i] = x[i] * y[i] + out[0, i]

    rng = np.random.default_rng(5)
    x = np.concatenate([rng.uniform(-10, 10, 20000), rng.normal(0, 1e-3, 5000), rng.uniform(-1e3, 1e3, 5000)])
    y = rng.permutation(x)
    u, b = np.empty((4, x.size)), np.empty((3, x.size))
    unary(x, u)
    binary(x, y, b)
    xs, ys = x.tolist(), y.tolist()
    for row, ref in ((0, math.sin), (1, math.cos)):
        assert u[row].tolist() == [ref(v) for v in xs]
    assert u[2].tolist() == [math.sqrt(abs(v)) for v in xs]
    assert u[3].tolist() == [math.exp(-abs(v)) for v in xs]
    assert b[0].tolist() == [math.atan2(p, q) for p, q in zip(xs, ys, strict=True)]
    assert np.array_equal(b[1], np.hypot(x, y))
    assert b[2].tolist() == [p * q + a for p, q, a in zip(xs, ys, b[0].tolist(), strict=True)]
    for name, ufunc in (("sin", np.sin), ("cos", np.cos)):
        assert np.array_equal(u[0 if name == "sin" else 1], ufunc(x)), f"numpy's {name} is not libm's here"
    assert np.array_equal(u[3], np.exp(-np.abs(x)))
    assert np.array_equal(b[0], np.arctan2(x, y))
    asm = next(iter(binary.inspect_asm().values()))
    assert "vfmadd" not in asm and "vfmsub" not in asm


def test_fewest_edges_commands_within_1e12_of_the_numpy_enumeration(monkeypatch):
    """The commands of ``FovCbf`` with ``fewest-edges`` on random infeasible problems, answered once with
    the compiled enumeration and once with numpy's (fresh solvers, the same problems in the same order):
    within 1e-12, the same status, every relaxed one included."""
    import dataclasses

    from swarm_runtime.control import relaxation
    from swarm_runtime.control.cbf import CbfParams, FovCbf

    rng = np.random.default_rng(8)
    params = dataclasses.replace(CbfParams(range_row=True, detection_range=3.0), relaxation="fewest-edges")
    problems = []
    for _ in range(700):
        nb = []
        for j in range(int(rng.integers(2, 7))):
            b, d = math.radians(rng.uniform(-50, 50)), rng.uniform(0.6, 2.9)
            nb.append((j, d * math.cos(b), d * math.sin(b)))
        problems.append((nb, rng.normal(size=3) * np.array([0.3, 0.3, 2.0])))
    compiled = FovCbf(params)
    got = [compiled.solve(nb, u_des) for nb, u_des in problems]
    monkeypatch.setattr(relaxation, "least_l1_slacks", relaxation.least_l1_slacks_numpy)
    reference = FovCbf(params)
    want = [reference.solve(nb, u_des) for nb, u_des in problems]
    relaxed = 0
    for a, b in zip(got, want, strict=True):
        assert a.status == b.status
        assert max(abs(x - y) for x, y in zip(a.u, b.u, strict=True)) <= 1e-12
        relaxed += a.status == "relaxed"
    assert relaxed > 30
