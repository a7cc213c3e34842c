"""Range-limited Voronoi cells, centroids, control law and coverage cost (eqs. 12-14) against independent
computations: shapely polygons for the geometry, a Green's-theorem boundary quadrature for the Gaussian
density, and a fine grid for the locational cost."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from scipy.special import erf
from shapely.geometry import MultiPoint, Point, Polygon

from swarm_runtime.control.coverage import (
    Density,
    _pairwise_sum,
    _uniform_moments,
    ccw,
    cell_moments,
    cell_pieces,
    coverage_cost,
    coverage_law,
    coverage_law_body,
    density_mass,
    voronoi_centroid,
    voronoi_polygon,
)
from swarm_runtime.errors import ParameterError
from swarm_runtime.scenario import DensityConfig

RECT = [(0.0, 0.0), (10.0, 0.0), (10.0, 6.0), (0.0, 6.0)]
CENTROID_TOL = 0.01  # m: the accuracy contract for centroids
MIN_GAUSSIAN_MASS = 1e-3  # below this a Gaussian cell's centroid is ill-defined (0/0 in the tail)


# ------------------------------------------------------------------------------ independent references


def half_plane(p: np.ndarray, j: np.ndarray, size: float = 1e4) -> Polygon:
    """The half-plane ``||q - p|| <= ||q - j||`` as a huge shapely rectangle."""
    n = (j - p) / np.linalg.norm(j - p)
    t = np.array([-n[1], n[0]])
    m = 0.5 * (p + j)
    return Polygon([m + size * t, m - size * t, m - size * t - size * n, m + size * t - size * n])


def shapely_cell(p, neighbors, bounds, radius, quad_segs: int = 1024):
    """Eq. (12) with shapely: Q ∩ bisector half-planes ∩ a finely polygonised sensing disc."""
    pa = np.asarray(p, dtype=float)
    geom = Polygon(bounds)
    for nb in neighbors:
        ja = np.asarray(nb, dtype=float)
        if np.any(ja != pa):
            geom = geom.intersection(half_plane(pa, ja))
    return geom.intersection(Point(pa).buffer(radius, quad_segs=quad_segs))


_GL_X, _GL_W = np.polynomial.legendre.leggauss(64)
_GL_X = 0.5 * (_GL_X + 1.0)
_GL_W = 0.5 * _GL_W


def green_gaussian_moments(geom, mean, sigma) -> tuple[float, float, float]:
    """``(int phi, int x phi, int y phi)`` over shapely polygon(s), by Green's theorem.

    With ``phi = f(x) g(y)``, ``f, g`` unnormalised 1-D Gaussians and ``F' = f`` (an erf), the area integrals
    become ``oint P dy`` with ``P = F g``, ``(m_x F - s^2 f) g`` and ``F y g``; each polygon edge is integrated
    with 64-point Gauss-Legendre. Independent of the fan/Duffy quadrature of the code under test.
    """
    mx, my = mean
    s = sigma
    total = np.zeros(3)
    for part in shapely.get_parts(geom):
        if part.geom_type != "Polygon" or part.is_empty or part.area == 0.0:
            continue
        ring = np.asarray(shapely.orient_polygons(part).exterior.coords)
        a, b = ring[:-1], ring[1:]
        x = a[:, 0, None] + _GL_X[None] * (b[:, 0] - a[:, 0])[:, None]
        y = a[:, 1, None] + _GL_X[None] * (b[:, 1] - a[:, 1])[:, None]
        dy = (b[:, 1] - a[:, 1])[:, None] * _GL_W[None]
        big_f = s * math.sqrt(math.pi / 2.0) * (1.0 + erf((x - mx) / (s * math.sqrt(2.0))))
        f = np.exp(-((x - mx) ** 2) / (2 * s * s))
        g = np.exp(-((y - my) ** 2) / (2 * s * s))
        total += [
            float((big_f * g * dy).sum()),
            float(((mx * big_f - s * s * f) * g * dy).sum()),
            float((big_f * y * g * dy).sum()),
        ]
    return float(total[0]), float(total[1]), float(total[2])


def gaussian_box_mass(x0, x1, y0, y1, mean, sigma) -> float:
    """Closed form of the unnormalised Gaussian over an axis-aligned box."""

    def one(a, b, m):
        return (
            sigma
            * math.sqrt(math.pi / 2.0)
            * (erf((b - m) / (sigma * math.sqrt(2))) - erf((a - m) / (sigma * math.sqrt(2))))
        )

    return one(x0, x1, mean[0]) * one(y0, y1, mean[1])


def grid_cost(positions, bounds, radius, density, h: float = 0.005) -> float:
    """``int_Q min(min_i ||q - p_i||^2, r^2) phi(q) dq`` on a midpoint grid (the cost of ``coverage_cost``:
    ``q`` lies in the nearest drone's Voronoi cell, and in the union of discs iff that drone is within r)."""
    poly = Polygon(bounds)
    minx, miny, maxx, maxy = poly.bounds
    xs = np.arange(minx + h / 2, maxx, h)
    ys = np.arange(miny + h / 2, maxy, h)
    X, Y = np.meshgrid(xs, ys)
    best = np.full(X.shape, float(radius) ** 2)
    for px, py in positions:
        np.minimum(best, (X - px) ** 2 + (Y - py) ** 2, out=best)
    weight = best * shapely.contains_xy(poly, X, Y)
    if density["kind"] == "gaussian":
        (mx, my), s = density["mean"], density["sigma"]
        weight = weight * np.exp(-((X - mx) ** 2 + (Y - my) ** 2) / (2 * s * s))
    return float(weight.sum() * h * h)


def polar_moment(poly: Polygon, about) -> float:
    """Exact ``int ||q - about||^2 dq`` over a polygon (shoelace-type formula)."""
    pts = np.asarray(shapely.orient_polygons(poly).exterior.coords) - np.asarray(about)
    x0, y0, x1, y1 = pts[:-1, 0], pts[:-1, 1], pts[1:, 0], pts[1:, 1]
    cross = x0 * y1 - x1 * y0
    return float((cross * (x0 * x0 + x0 * x1 + x1 * x1 + y0 * y0 + y0 * y1 + y1 * y1)).sum() / 12.0)


# ------------------------------------------------------------------------------------- random cells


def random_convex_polygon(rng: np.random.Generator) -> list[tuple[float, float]]:
    while True:
        hull = MultiPoint(
            rng.uniform((0.0, 0.0), (10.0, 6.0), size=(int(rng.integers(3, 12)), 2))
        ).convex_hull
        if hull.geom_type == "Polygon" and hull.area > 4.0:
            return [tuple(c) for c in np.asarray(hull.exterior.coords)[:-1]]


def random_cell(rng: np.random.Generator, bounds_kind: str):
    bounds = RECT if bounds_kind == "rect" else random_convex_polygon(rng)
    poly = Polygon(bounds)
    minx, miny, maxx, maxy = poly.bounds
    while True:
        p = rng.uniform((minx, miny), (maxx, maxy))
        if poly.contains(Point(p)):
            break
    radius = float(rng.uniform(0.5, 6.0))
    count = int(rng.integers(0, 9))
    # Half anywhere in the bounding box, half near p (so they really cut the cell).
    far = rng.uniform((minx, miny), (maxx, maxy), size=(count, 2))
    near = p + rng.normal(scale=radius, size=(count, 2))
    neighbors = np.where(rng.random((count, 1)) < 0.5, far, near)
    return bounds, (float(p[0]), float(p[1])), [tuple(map(float, n)) for n in neighbors], radius


# ---------------------------------------------------------------------------------- reference checks


def test_green_reference_matches_closed_form_on_a_box():
    box = Polygon([(1, 0.5), (9, 0.5), (9, 5), (1, 5)])
    for mean, sigma in (((7.0, 3.0), 1.0), ((2.0, 1.0), 0.4), ((5.0, 5.0), 3.0)):
        mass, fx, fy = green_gaussian_moments(box, mean, sigma)
        assert mass == pytest.approx(gaussian_box_mass(1, 9, 0.5, 5, mean, sigma), rel=1e-10)
    # A very wide Gaussian is uniform: the centroid is shapely's.
    mass, fx, fy = green_gaussian_moments(box, (0.0, 0.0), 1e4)
    assert (fx / mass, fy / mass) == pytest.approx(box.centroid.coords[0], abs=1e-6)


def test_grid_reference_matches_exact_polar_moment():
    sq = [(0, 0), (2, 0), (2, 2), (0, 2)]
    # One drone at the corner, radius covering the square: int ||q||^2 over [0,2]^2 = 2 * (8/3) * 2 = 32/3.
    assert grid_cost([(0.0, 0.0)], sq, 10.0, {"kind": "uniform"}) == pytest.approx(32 / 3, rel=1e-4)
    assert polar_moment(Polygon(sq), (0, 0)) == pytest.approx(32 / 3, rel=1e-12)


# --------------------------------------------------------------------------------------- uniform cells


@pytest.mark.parametrize("bounds_kind", ["rect", "polygon"])
@pytest.mark.parametrize("seed", range(3))
def test_uniform_cell_matches_shapely(bounds_kind, seed):
    rng = np.random.default_rng(1000 * seed + (bounds_kind == "polygon"))
    for _ in range(150):
        bounds, p, neighbors, radius = random_cell(rng, bounds_kind)
        ref = shapely_cell(p, neighbors, bounds, radius)
        moments = cell_moments(p, neighbors, bounds, radius)
        ctx = f"p={p} neighbors={neighbors} bounds={bounds} r={radius}"
        # mass = area, to the accuracy of a 4096-gon disc (relative error of its area < 4e-7)
        assert moments.mass == pytest.approx(ref.area, rel=1e-6, abs=1e-12), ctx
        # the straight-edged cell (before the disc) is shapely's Q ∩ half-planes and contains p
        polygon = voronoi_polygon(p, neighbors, bounds)
        ref_poly = shapely_cell(p, neighbors, bounds, 1e3, quad_segs=4)
        assert Polygon(polygon).symmetric_difference(ref_poly).area < 1e-9, ctx
        assert Polygon(polygon).buffer(1e-9).contains(Point(p)), ctx
        c = voronoi_centroid(p, neighbors, bounds, radius)
        assert all(math.isfinite(v) for v in c)
        if ref.area > 1e-9:
            assert math.dist(c, ref.centroid.coords[0]) < CENTROID_TOL, ctx
            assert ref.buffer(1e-6).contains(Point(c)), ctx  # convex cell: the centroid lies in it
            # p lies in its own cell
            assert ref.buffer(1e-9).contains(Point(p)), ctx


# -------------------------------------------------------------------------------------- gaussian cells


@pytest.mark.parametrize("bounds_kind", ["rect", "polygon"])
@pytest.mark.parametrize(
    ("mean", "sigma"),
    [((7.0, 3.0), 1.0), ((7.0, 3.0), 2.5), ((3.0, 2.0), 0.5)],
    ids=["paper", "wide", "narrow"],
)
def test_gaussian_centroid_matches_boundary_quadrature(bounds_kind, mean, sigma):
    rng = np.random.default_rng(int(sigma * 100) + (bounds_kind == "polygon"))
    density = {"kind": "gaussian", "mean": list(mean), "sigma": sigma}
    checked = 0
    for _ in range(300):
        bounds, p, neighbors, radius = random_cell(rng, bounds_kind)
        mass, fx, fy = green_gaussian_moments(shapely_cell(p, neighbors, bounds, radius, 512), mean, sigma)
        if mass <= MIN_GAUSSIAN_MASS:
            continue
        checked += 1
        ctx = f"p={p} neighbors={neighbors} bounds={bounds} r={radius} density={density}"
        moments = cell_moments(p, neighbors, bounds, radius, density)
        assert moments.mass == pytest.approx(mass, rel=1e-3), ctx
        c = voronoi_centroid(p, neighbors, bounds, radius, density)
        assert math.dist(c, (fx / mass, fy / mass)) < CENTROID_TOL, ctx
    assert checked > 50


def test_gaussian_paper_start_cell():
    """Regression: a lone drone at (2, 3), r = 3, sigma = 1 (the DESIGN example). A single 10-point rule over
    the 2 pi sector had the mass 9 % low and the centroid 6.6 cm off."""
    density = {"kind": "gaussian", "mean": [7.0, 3.0], "sigma": 1.0}
    mass, fx, fy = green_gaussian_moments(shapely_cell((2, 3), [], RECT, 3.0, 2048), (7, 3), 1.0)
    moments = cell_moments((2.0, 3.0), [], RECT, 3.0, density)
    assert moments.mass == pytest.approx(mass, rel=1e-5)
    assert math.dist(moments.centroid, (fx / mass, fy / mass)) < 1e-4


def test_density_accepts_config_mapping_and_object():
    by_map = voronoi_centroid((2, 3), [(4, 3)], RECT, 3.0, {"kind": "gaussian", "mean": [7, 3], "sigma": 1.0})
    by_cfg = voronoi_centroid((2, 3), [(4, 3)], RECT, 3.0, DensityConfig("gaussian", (7.0, 3.0), 1.0))
    by_obj = voronoi_centroid((2, 3), [(4, 3)], RECT, 3.0, Density("gaussian", (7.0, 3.0), 1.0))
    assert by_map == pytest.approx(by_cfg, abs=1e-12)
    assert by_map == pytest.approx(by_obj, abs=1e-12)
    assert voronoi_centroid((2, 3), [], RECT, 3.0) == pytest.approx(
        voronoi_centroid((2, 3), [], RECT, 3.0, DensityConfig())
    )
    assert Density.of(None) == Density()
    with pytest.raises(ParameterError):
        Density.of({"kind": "banana"})
    with pytest.raises(ParameterError):
        Density.of({"kind": "gaussian", "mean": [1, 1], "sigma": 0.0})
    with pytest.raises(ParameterError):
        Density.of({"kind": "gaussian", "mean": [1, 1]})


# ------------------------------------------------------------------------------------- special cells


@pytest.mark.parametrize("bounds_kind", ["rect", "polygon"])
def test_zero_neighbours_cell_is_bounds_cap_disc(bounds_kind):
    rng = np.random.default_rng(7)
    for _ in range(60):
        bounds, p, _, radius = random_cell(rng, bounds_kind)
        poly = voronoi_polygon(p, [], bounds)
        assert Polygon(poly).symmetric_difference(Polygon(bounds)).area < 1e-12
        assert poly == ccw(bounds)
        ref = Polygon(bounds).intersection(Point(p).buffer(radius, quad_segs=1024))
        assert cell_moments(p, [], bounds, radius).mass == pytest.approx(ref.area, rel=1e-6)
        assert math.dist(voronoi_centroid(p, [], bounds, radius), ref.centroid.coords[0]) < 1e-4
    # a disc well inside Q is the whole disc, exactly
    m = cell_moments((5.0, 3.0), [], RECT, 1.5)
    assert m.mass == pytest.approx(math.pi * 1.5**2, rel=1e-12)
    assert m.centroid == pytest.approx((5.0, 3.0), abs=1e-12)
    assert m.second == pytest.approx(math.pi * 1.5**4 / 2, rel=1e-12)
    # a disc containing Q is Q
    m = cell_moments((5.0, 3.0), [], RECT, 50.0)
    assert m.mass == pytest.approx(60.0, rel=1e-12)
    assert m.centroid == pytest.approx((5.0, 3.0), abs=1e-12)


@pytest.mark.parametrize(
    ("bounds", "p", "neighbors"),
    [
        (RECT, (5.0, 3.0), []),  # disc tangent to both long walls, at their midpoints
        (RECT, (5.0, 3.0), [(5.0, 9.0)]),  # ... and a bisector on the wall
        ([(0, 0), (10, 0), (10, 6), (3, 6)], (5.0, 3.0), []),  # tangent at the bottom edge's midpoint only
        (RECT, (3.0, 3.0), []),  # tangent to three walls
    ],
)
def test_disc_tangent_to_an_edge(bounds, p, neighbors):
    """Regression: an edge whose midpoint is exactly the tangent point was classified as inside the disc
    (mass 39.7 instead of 9 pi for p = (5, 3), r = 3; centroid 43 cm off in the trapezoid)."""
    ref = shapely_cell(p, neighbors, bounds, 3.0, 4096)
    m = cell_moments(p, neighbors, bounds, 3.0)
    assert m.mass == pytest.approx(ref.area, rel=1e-6)
    assert math.dist(m.centroid, ref.centroid.coords[0]) < 1e-4


def test_disc_through_vertices():
    r = math.hypot(3.0, 3.0)  # the circle passes through (0, 0) and (0, 6)
    ref = shapely_cell((3.0, 3.0), [], RECT, r, 4096)
    m = cell_moments((3.0, 3.0), [], RECT, r)
    assert m.mass == pytest.approx(ref.area, rel=1e-6)
    assert math.dist(m.centroid, ref.centroid.coords[0]) < 1e-4


@pytest.mark.parametrize(
    "density",
    [{"kind": "uniform"}, {"kind": "gaussian", "mean": [7.0, 3.0], "sigma": 1.0}],
    ids=["uniform", "gauss"],
)
@pytest.mark.parametrize(
    "p",
    [(-1.0, 3.0), (-5.0, 3.0), (12.0, 7.0), (5.0, -3.0), (5.0, -0.5), (1e6, -1e6), (0.0, 0.0), (10.0, 3.0)],
)
def test_drone_outside_or_on_the_border_of_q(p, density):
    neighbors_sets = ([], [(4.0, 3.0)], [(p[0] + 0.3, p[1]), (2.0, 2.0)])
    for neighbors in neighbors_sets:
        c = voronoi_centroid(p, neighbors, RECT, 3.0, density)
        assert all(math.isfinite(v) for v in c)
        ref = shapely_cell(p, neighbors, RECT, 3.0, 4096)  # thin caps: a finer disc
        if density["kind"] == "uniform":
            assert cell_moments(p, neighbors, RECT, 3.0, density).mass == pytest.approx(
                ref.area, rel=1e-6, abs=1e-9
            )
            if ref.area > 1e-6:
                assert math.dist(c, ref.centroid.coords[0]) < CENTROID_TOL
            else:
                assert c == pytest.approx(p)  # no cell: no motion
        else:
            mass, fx, fy = green_gaussian_moments(ref, (7.0, 3.0), 1.0)
            if mass > MIN_GAUSSIAN_MASS:
                assert math.dist(c, (fx / mass, fy / mass)) < CENTROID_TOL


def test_orientation_and_ring_closure_of_bounds_do_not_matter():
    base = voronoi_centroid((2, 3), [(4, 3), (3, 5)], RECT, 3.0)
    for bounds in (RECT[::-1], [*RECT, RECT[0]], [(0, 0), (5, 0), (10, 0), (10, 6), (0, 6)]):
        assert voronoi_centroid((2, 3), [(4, 3), (3, 5)], bounds, 3.0) == pytest.approx(base, abs=1e-12)


def test_neighbour_on_top_is_ignored_and_far_neighbour_changes_nothing():
    base = cell_moments((2.0, 3.0), [], RECT, 2.0)
    assert cell_moments((2.0, 3.0), [(2.0, 3.0)], RECT, 2.0) == base
    far = cell_moments((2.0, 3.0), [(9.0, 3.0)], RECT, 2.0)  # bisector at x = 5.5, beyond the disc
    assert far.mass == pytest.approx(base.mass, rel=1e-12)
    assert far.centroid == pytest.approx(base.centroid, abs=1e-12)


def test_cell_empty_when_bisectors_leave_nothing_inside_q():
    # p outside Q, its neighbour inside: the bisector half-plane misses Q entirely
    assert voronoi_polygon((-5.0, 3.0), [(1.0, 3.0)], RECT) == []
    m = cell_moments((-5.0, 3.0), [(1.0, 3.0)], RECT, 100.0)
    assert m.mass == 0.0
    assert voronoi_centroid((-5.0, 3.0), [(1.0, 3.0)], RECT, 100.0) == (-5.0, 3.0)


# ------------------------------------------------------------------------------------------ control law


def test_coverage_law_is_proportional_to_centroid_error():
    rng = np.random.default_rng(3)
    for _ in range(50):
        p, c = rng.uniform(-10, 10, 2), rng.uniform(-10, 10, 2)
        k = float(rng.uniform(0, 3))
        assert coverage_law(p, c, k) == pytest.approx(tuple(-k * (p - c)), abs=1e-12)
    assert coverage_law((1.0, 2.0), (1.0, 2.0), 0.5) == (0.0, 0.0)


def test_coverage_law_body_is_the_rotated_world_law():
    rng = np.random.default_rng(4)
    for _ in range(50):
        pose = (*rng.uniform(-10, 10, 2), float(rng.uniform(-4 * math.pi, 4 * math.pi)))
        c = rng.uniform(-10, 10, 2)
        k = float(rng.uniform(0, 3))
        world = np.array(coverage_law(pose[:2], c, k))
        th = pose[2]
        rot = np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])  # wR_i
        body = np.array(coverage_law_body(pose, c, k))
        assert body == pytest.approx(rot.T @ world, abs=1e-12)
        assert rot @ body == pytest.approx(world, abs=1e-12)
        assert np.linalg.norm(body) == pytest.approx(np.linalg.norm(world), abs=1e-12)
    # facing +y, a centroid straight ahead in the world (+y) is straight ahead in the body (+x)
    assert coverage_law_body((0.0, 0.0, math.pi / 2), (0.0, 2.0), 0.5) == pytest.approx((1.0, 0.0), abs=1e-12)


# ------------------------------------------------------------------------------------------ coverage cost


def test_density_mass():
    assert density_mass(RECT) == pytest.approx(60.0, rel=1e-12)
    assert density_mass(RECT, {"kind": "gaussian", "mean": [7, 3], "sigma": 1.0}) == pytest.approx(
        gaussian_box_mass(0, 10, 0, 6, (7, 3), 1.0), rel=1e-8
    )
    tri = [(0, 0), (8, 1), (3, 5)]
    assert density_mass(tri) == pytest.approx(Polygon(tri).area, rel=1e-12)
    mass, _, _ = green_gaussian_moments(Polygon(tri), (4, 2), 0.7)
    assert density_mass(tri, {"kind": "gaussian", "mean": [4, 2], "sigma": 0.7}) == pytest.approx(
        mass, rel=1e-8
    )


SPREAD = [(2.5, 1.5), (7.5, 1.5), (2.5, 4.5), (7.5, 4.5)]
CLUMPED = [(1.0, 1.0), (1.2, 1.0), (1.0, 1.2), (1.2, 1.2)]
GAUSS = {"kind": "gaussian", "mean": [7.0, 3.0], "sigma": 1.0}


@pytest.mark.parametrize("density", [{"kind": "uniform"}, GAUSS], ids=["uniform", "gauss"])
@pytest.mark.parametrize("radius", [1.0, 3.0, 20.0])
def test_cost_lower_when_spread_than_clumped(density, radius):
    assert coverage_cost(SPREAD, RECT, radius, density) < coverage_cost(CLUMPED, RECT, radius, density)
    around_mean = [(6.5, 3.0), (7.5, 3.0), (7.0, 2.5), (7.0, 3.5)]
    if density["kind"] == "gaussian":
        assert coverage_cost(around_mean, RECT, radius, density) < coverage_cost(
            CLUMPED, RECT, radius, density
        )


COST_CONFIGS = [
    (RECT, SPREAD, 3.0),
    (RECT, CLUMPED, 3.0),
    (RECT, [(1.0, 1.0), (5.0, 3.0), (9.0, 5.0), (6.5, 2.0), (3.0, 4.5)], 1.5),
    (RECT, [(2.0, 3.0), (4.0, 3.0), (7.0, 2.0)], 10.0),
    ([(0.5, 0.2), (9.0, 1.0), (8.0, 5.5), (2.0, 5.0)], [(2.0, 1.5), (6.0, 2.0), (5.0, 4.0)], 2.5),
    ([(0.5, 0.2), (9.0, 1.0), (8.0, 5.5), (2.0, 5.0)], [(3.0, 3.0), (12.0, 3.0)], 4.0),  # one drone outside Q
]


@pytest.mark.parametrize("density", [{"kind": "uniform"}, GAUSS], ids=["uniform", "gauss"])
@pytest.mark.parametrize(("bounds", "positions", "radius"), COST_CONFIGS)
def test_cost_matches_grid(bounds, positions, radius, density):
    got = coverage_cost(positions, bounds, radius, density)
    assert got == pytest.approx(grid_cost(positions, bounds, radius, density), rel=0.01)


@pytest.mark.parametrize(("bounds", "positions", "radius"), COST_CONFIGS)
def test_uniform_cost_matches_exact_polygons(bounds, positions, radius):
    """Uniform: sum of exact polar moments of shapely cells, plus r^2 times the uncovered area."""
    q = Polygon(bounds)
    cost = 0.0
    covered = []
    for i, p in enumerate(positions):
        cell = shapely_cell(p, positions[:i] + positions[i + 1 :], bounds, radius, 1024)
        covered.append(cell)
        for part in shapely.get_parts(cell):
            if part.geom_type == "Polygon" and part.area > 0:
                cost += polar_moment(part, p)
    uncovered = q.difference(shapely.union_all([Point(p).buffer(radius, quad_segs=1024) for p in positions]))
    cost += radius**2 * uncovered.area
    assert coverage_cost(positions, bounds, radius) == pytest.approx(cost, rel=1e-5)


@pytest.mark.parametrize("density", [{"kind": "uniform"}, GAUSS], ids=["uniform", "gauss"])
@pytest.mark.parametrize(
    "start", [[(1.0, 1.0), (1.5, 1.2), (2.0, 0.8)], [(9.0, 5.0), (8.0, 1.0), (1.0, 5.5)]]
)
def test_lloyd_iteration_decreases_cost_monotonically(start, density):
    radius = 50.0  # larger than Q: the classic Lloyd algorithm
    positions = [tuple(p) for p in start]
    costs = [coverage_cost(positions, RECT, radius, density)]
    for _ in range(40):
        positions = [
            voronoi_centroid(p, positions[:i] + positions[i + 1 :], RECT, radius, density)
            for i, p in enumerate(positions)
        ]
        costs.append(coverage_cost(positions, RECT, radius, density))
    diffs = np.diff(costs)
    assert np.all(diffs <= 1e-9 * costs[0]), costs
    assert costs[-1] < 0.5 * costs[0]


# ------------------------------------------------------------------- the scalar sums are numpy's, bit for bit


def numpy_uniform_moments(pieces) -> tuple[float, float, float, float]:
    """The closed-form uniform sums as numpy expressions (the form the scalar sums replaced)."""
    tri, sec, r = pieces.triangles, pieces.sectors, pieces.radius
    mass = mx = my = second = 0.0
    if tri.size:
        a, b = tri[:, 0], tri[:, 1]
        area = 0.5 * (a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0])
        mass += float(area.sum())
        mx += float((area * (a[:, 0] + b[:, 0]) / 3.0).sum())
        my += float((area * (a[:, 1] + b[:, 1]) / 3.0).sum())
        second += float((area / 6.0 * ((a * a).sum(1) + (b * b).sum(1) + (a * b).sum(1))).sum())
    if sec.size:
        theta0, sweep = sec[:, 0], sec[:, 1]
        first = (2.0 / 3.0) * r**3 * np.sin(sweep / 2.0)
        mid = theta0 + sweep / 2.0
        mass += float((0.5 * r * r * sweep).sum())
        mx += float((first * np.cos(mid)).sum())
        my += float((first * np.sin(mid)).sum())
        second += float((r**4 * sweep / 4.0).sum())
    return mass, mx, my, second


def bits(values) -> list[str]:
    return [float(v).hex() for v in values]


def test_scalar_uniform_sums_are_numpys_bit_for_bit():
    """The scalar sums give exactly what the numpy expressions gave (signed zeros too), so a run's poses do
    not move: random cells with 0-11 neighbours, drones inside, on the border and outside Q, small and huge
    discs."""
    rng = np.random.default_rng(7)
    checked = 0
    for trial in range(3000):
        p = (float(rng.uniform(-1, 11)), float(rng.uniform(-1, 7)))
        if trial % 7 == 0:
            p = (float(rng.choice([0.0, 5.0, 10.0])), float(rng.choice([0.0, 3.0, 6.0])))
        nbs = [(float(rng.uniform(0, 10)), float(rng.uniform(0, 6))) for _ in range(int(rng.integers(0, 12)))]
        r = float(rng.choice([3.0, 0.5, 20.0, float(rng.uniform(0.1, 6.0))]))
        polygon = voronoi_polygon(p, nbs, RECT)
        if not polygon:
            continue
        pieces = cell_pieces(p, polygon, r)
        expected = numpy_uniform_moments(pieces)
        assert bits(_uniform_moments(pieces)) == bits(expected)
        m = cell_moments(p, nbs, RECT, r)
        ox, oy = pieces.origin
        assert bits((m.mass, *m.first, m.second)) == bits(
            (expected[0], expected[1] + ox * expected[0], expected[2] + oy * expected[0], expected[3])
        )
        checked += 1
    assert checked > 2000


@pytest.mark.parametrize("n", [*range(0, 20), 63, 64, 65, 127, 128, 129, 200, 300, 1000])
def test_pairwise_sum_is_numpys_order(n):
    rng = np.random.default_rng(n)
    for _ in range(20):
        values = (rng.standard_normal(n) * 10.0 ** rng.integers(-8, 8, n)).tolist()
        assert _pairwise_sum(values).hex() == float(np.array(values).sum()).hex()


def test_cached_quadrature_grids_give_the_uncached_sums():
    """The Gaussian cell's cached tensor grids are the arrays numpy builds afresh: the moments equal
    those of the rule built inline (meshgrid and outer product per call), bit for bit. The Python rule
    (``gaussian_cell``), which the compiled kernel is checked against in test_kernels."""
    from swarm_runtime.control import coverage, gaussian_cell

    def python_moments(p, nbs, r, d):
        pieces = coverage.cell_pieces(p, coverage.voronoi_polygon(p, nbs, RECT), r)
        mass, mx, my, second = gaussian_cell._gaussian_moments(pieces, coverage.Density.of(d))
        return coverage.CellMoments(mass, (mx, my), second)

    def inline_triangle_rule(n_rad, n_ang):
        uq, uw = coverage._composite_rule(n_rad)
        vq, vw = coverage._composite_rule(n_ang)
        uu, vv = np.meshgrid(uq, vq, indexing="ij")
        return uu, vv, np.outer(uw, vw) * uu

    def inline_sector_rule(n_rad, n_ang, r):
        uq, uw = coverage._composite_rule(n_rad)
        vq, vw = coverage._composite_rule(n_ang)
        rho, frac = np.meshgrid(uq * r, vq, indexing="ij")
        return rho, frac, np.outer(uw, vw) * (rho * r)

    rng = np.random.default_rng(3)
    cases = []
    for _ in range(150):
        p = (float(rng.uniform(0, 10)), float(rng.uniform(0, 6)))
        nbs = [(float(rng.uniform(0, 10)), float(rng.uniform(0, 6))) for _ in range(int(rng.integers(0, 8)))]
        density = {
            "kind": "gaussian",
            "mean": [float(rng.uniform(0, 10)), 3.0],
            "sigma": float(rng.choice([0.3, 1.0])),
        }
        cases.append((p, nbs, float(rng.choice([1.0, 3.0])), density))
    cached = [python_moments(p, nbs, r, d) for p, nbs, r, d in cases]
    original = gaussian_cell._triangle_rule, gaussian_cell._sector_rule
    try:
        gaussian_cell._triangle_rule, gaussian_cell._sector_rule = inline_triangle_rule, inline_sector_rule
        inline = [python_moments(p, nbs, r, d) for p, nbs, r, d in cases]
    finally:
        gaussian_cell._triangle_rule, gaussian_cell._sector_rule = original
    assert [bits((m.mass, *m.first, m.second)) for m in cached] == [
        bits((m.mass, *m.first, m.second)) for m in inline
    ]


def test_bounds_kept_by_identity_not_by_equality():
    """Q's counter-clockwise vertices are kept per bounds object: bounds equal by == but not bit for bit
    (-0.0, ints) get their own answer, and a list (mutable) is never kept."""
    from swarm_runtime.control.coverage import _ccw_of_bounds

    plain = ((0.0, 0.0), (10.0, 0.0), (10.0, 6.0), (0.0, 6.0))
    signed = ((0.0, -0.0), (10.0, 0.0), (10.0, 6.0), (-0.0, 6.0))
    ints = ((0, 0), (10, 0), (10, 6), (0, 6))
    for bounds in (plain, signed, ints, plain, signed):
        assert repr(_ccw_of_bounds(bounds)) == repr(ccw(bounds))
    as_list = [[0.0, 0.0], [10.0, 0.0], [10.0, 6.0], [0.0, 6.0]]
    assert _ccw_of_bounds(as_list) == ccw(as_list)
    as_list[2] = [10.0, 8.0]
    assert _ccw_of_bounds(as_list) == ccw(as_list)
    first = _ccw_of_bounds(plain)
    first.append((99.0, 99.0))  # the caller's list is its own
    assert _ccw_of_bounds(plain) == ccw(plain)


def edge_by_edge_clip(polygon, normal, offset):
    """Sutherland-Hodgman edge by edge, each end's distance computed afresh (the form clip_half_plane had)."""
    nx, ny = normal
    out = []
    for k in range(len(polygon)):
        ax, ay = polygon[k]
        bx, by = polygon[(k + 1) % len(polygon)]
        da, db = nx * ax + ny * ay - offset, nx * bx + ny * by - offset
        if da <= 0.0:
            out.append((ax, ay))
        if (da < 0.0 < db) or (db < 0.0 < da):
            s = da / (da - db)
            out.append((ax + s * (bx - ax), ay + s * (by - ay)))
    return out


def test_clip_half_plane_is_the_edge_by_edge_clip_bit_for_bit():
    """Same vertices in the same order, bit for bit, on random polygons (NaN vertices included) and
    half-planes that cut, miss or hold the whole polygon."""
    from swarm_runtime.control.coverage import clip_half_plane

    rng = np.random.default_rng(11)
    for _ in range(3000):
        polygon = [
            (float(rng.uniform(-5, 5)), float(rng.uniform(-5, 5))) for _ in range(int(rng.integers(0, 7)))
        ]
        if polygon and rng.random() < 0.1:
            polygon[0] = (math.nan, 1.0)
        normal, offset = (float(rng.normal()), float(rng.normal())), float(rng.normal() * 4)
        assert repr(clip_half_plane(polygon, normal, offset)) == repr(
            edge_by_edge_clip(polygon, normal, offset)
        )
