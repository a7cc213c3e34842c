"""Coverage control on range-limited Voronoi cells (eqs. 12-14) and the locational cost.

The cell of drone i (eq. 12) is the bounds polygon Q cut by the bisector half-planes of the neighbours
it detects, intersected with its sensing disc. The cell is convex, so its boundary is a sequence of
straight pieces (inside the disc) and circular arcs; every integral over the cell is a signed sum over
a fan from the drone's position: triangles for straight pieces, circular sectors for arcs. For a uniform
density those sums are closed-form (exact); for a Gaussian density each triangle and sector is
integrated with a composite tensor Gauss-Legendre rule
(panels a few sigmas long; see ``PANEL_SIGMAS``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from swarm_runtime.control import frames, kernels
from swarm_runtime.control.gaussian_cell import (  # noqa: F401  (re-exported: the rule's constants)
    _U,
    _W,
    MAX_PANELS,
    PANEL_ANGLE,
    PANEL_SIGMAS,
    QUADRATURE_ORDER,
    _composite_rule,
    _gaussian_moments,
    _sector_rule,
    _triangle_rule,
)
from swarm_runtime.control.kernels import warm
from swarm_runtime.control.kernels.cell import uniform_cell_moments, uniform_coverage_command
from swarm_runtime.control.kernels.gaussian import gaussian_cell_moments
from swarm_runtime.control.voronoi import (  # noqa: F401  (re-exported: the cell polygon's API)
    _ccw_array_of_bounds,
    _ccw_of_bounds,
    ccw,
    clip_half_plane,
    voronoi_polygon,
)
from swarm_runtime.errors import ParameterError

Point = tuple[float, float]
_np_sin, _np_cos = np.sin, np.cos


@dataclass(frozen=True)
class Density:
    """The importance density phi(q) of eq. (13): uniform, or an isotropic Gaussian.

    The Gaussian is unnormalised, ``phi(q) = exp(-||q - mean||^2 / (2 sigma^2))``; centroids do not
    depend on the normalisation and costs are comparable across runs of one scenario.
    """

    kind: str = "uniform"
    mean: Point = (0.0, 0.0)
    sigma: float = 1.0

    @classmethod
    def of(cls, spec: Any) -> Density:
        """Build from a ``Density``, a mapping ``{"kind": ..., "mean": ..., "sigma": ...}`` or an object
        with those attributes (e.g. the scenario's ``DensityConfig``)."""
        if isinstance(spec, Density):
            return spec
        if spec is None:
            return cls()
        get = spec.get if isinstance(spec, Mapping) else (lambda k, d=None: getattr(spec, k, d))
        kind = get("kind", "uniform")
        if kind == "uniform":
            return cls()
        if kind == "gaussian":
            mean, sigma = get("mean"), get("sigma")
            if mean is None or sigma is None or not float(sigma) > 0:
                raise ParameterError("gaussian density needs mean [x, y] and sigma > 0")
            return cls("gaussian", (float(mean[0]), float(mean[1])), float(sigma))
        raise ParameterError(f"unknown density kind {kind!r}")


def _density_of(spec: Any) -> Density:
    """:meth:`Density.of` of ``spec``, kept for a frozen dataclass spec (a scenario's ``DensityConfig``, the
    same object every tick) by identity, as ``voronoi._ccw_entry`` keeps Q: its answer cannot change."""
    if type(spec) is Density:
        return spec
    hit = _DENSITY_BY_ID.get(id(spec))
    if hit is not None and hit[0] is spec:
        return hit[1]
    dens = Density.of(spec)  # raises for a bad spec, every time (nothing kept)
    params = getattr(type(spec), "__dataclass_params__", None)
    if params is not None and params.frozen:
        try:
            hash(spec)  # frozen with hashable fields (no list inside): immutable all through
        except TypeError:
            return dens
        if len(_DENSITY_BY_ID) >= 64:
            _DENSITY_BY_ID.clear()
        _DENSITY_BY_ID[id(spec)] = (spec, dens)  # holding spec keeps its id from being reused
    return dens


_DENSITY_BY_ID: dict[int, tuple[Any, Density]] = {}
#: The uniform coverage kernel's detections when there are none (it only reads them).
_NO_DETECTIONS = np.empty((0, 3))


# --------------------------------------------------------------- fan decomposition of cell = polygon ∩ disc


@dataclass(frozen=True)
class CellPieces:
    """The cell as a signed fan about the drone: triangles ``(0, a, b)`` and sectors ``(theta0, dtheta)``.

    Coordinates are relative to the drone position ``origin`` (world frame axes).
    """

    origin: Point
    radius: float
    triangles: np.ndarray  # (k, 2, 2): a, b
    sectors: np.ndarray  # (s, 2): start angle, CCW sweep in (0, 2 pi]


def _segment_circle_params(ax: float, ay: float, bx: float, by: float, r: float) -> list[float] | None:
    """Parameters s in (0, 1) where the segment a + s (b - a) crosses the circle of radius r about 0.

    None when the segment's line misses the open disc or only touches it (the segment lies outside).
    """
    dx, dy = bx - ax, by - ay
    qa = dx * dx + dy * dy
    qb = 2.0 * (ax * dx + ay * dy)
    qc = ax * ax + ay * ay - r * r
    disc = qb * qb - 4.0 * qa * qc
    if qa == 0.0:
        return []
    if disc <= 0.0:
        return None
    root = math.sqrt(disc)
    # In order already: root >= 0, qa > 0, and rounding is monotonic.
    s0, s1 = (-qb - root) / (2 * qa), (-qb + root) / (2 * qa)
    if s0 >= 1.0 or s1 <= 0.0:
        return []  # both crossings beyond the segment's ends (the common case)
    return [s for s in (s0, s1) if 0.0 < s < 1.0]


def cell_pieces(p: Sequence[float], polygon: Sequence[Point], sensing_radius: float) -> CellPieces:
    """Decompose ``polygon ∩ disc(p, sensing_radius)`` (eq. 12) into a signed fan about ``p``."""
    px, py = float(p[0]), float(p[1])
    r = float(sensing_radius)
    inside_segments, sectors = _fan(px, py, polygon, r)
    triangles = np.array(inside_segments, dtype=float).reshape(-1, 2, 2)
    return CellPieces((px, py), r, triangles, np.array(sectors, dtype=float).reshape(-1, 2))


def _fan(
    px: float, py: float, polygon: Sequence[Point], r: float
) -> tuple[list[tuple[Point, Point]], list[tuple[float, float]]]:
    """:func:`cell_pieces` as plain lists: the triangles' ``(a, b)`` and the sectors' ``(theta0, dtheta)``
    (the uniform density's sums need no arrays, and building them cost more than the sums)."""
    rel = [(x - px, y - py) for x, y in polygon]
    inside_segments: list[tuple[Point, Point]] = []
    any_outside = False
    rr = r * r
    count = len(rel)
    for k in range(count):
        ax, ay = rel[k]
        bx, by = rel[(k + 1) % count]
        params = _segment_circle_params(ax, ay, bx, by, r)
        if params is None:
            # Tangent or missing: outside. (A midpoint test would call an edge inside when its midpoint
            # is exactly the tangent point, e.g. p = (5, 3), r = 3 in the 10 x 6 rectangle.)
            any_outside = True
            continue
        if not params:  # the common case, an edge with no crossing: one piece, s from 0 to 1
            mx, my = ax + 0.5 * (bx - ax), ay + 0.5 * (by - ay)
            if mx * mx + my * my <= rr:
                # The general case's arithmetic at s = 0 and 1, signed zeros included.
                start = (ax + 0.0 * (bx - ax), ay + 0.0 * (by - ay))
                inside_segments.append((start, (ax + (bx - ax), ay + (by - ay))))
            else:
                any_outside = True
            continue
        cuts = [0.0, *params, 1.0]
        for s0, s1 in zip(cuts[:-1], cuts[1:], strict=True):
            sm = 0.5 * (s0 + s1)
            mx, my = ax + sm * (bx - ax), ay + sm * (by - ay)
            start = (ax + s0 * (bx - ax), ay + s0 * (by - ay))
            end = (ax + s1 * (bx - ax), ay + s1 * (by - ay))
            if mx * mx + my * my <= rr:
                inside_segments.append((start, end))
            else:
                any_outside = True
    sectors: list[tuple[float, float]] = []
    if not inside_segments:
        if rel and _contains_origin(rel):
            sectors.append((0.0, 2.0 * math.pi))  # the whole disc lies inside the polygon
    elif any_outside:
        # Walk the boundary: where one inside piece ends and the next begins, the boundary follows the
        # circle counter-clockwise.
        count = len(inside_segments)
        for k in range(count):
            end = inside_segments[k][1]
            nxt = inside_segments[(k + 1) % count][0]
            if (end[0] - nxt[0]) ** 2 + (end[1] - nxt[1]) ** 2 > 1e-24:
                a0 = math.atan2(end[1], end[0])
                a1 = math.atan2(nxt[1], nxt[0])
                sweep = (a1 - a0) % (2.0 * math.pi)
                if sweep > 0.0:
                    sectors.append((a0, sweep))
    return inside_segments, sectors


def _contains_origin(polygon: Sequence[Point]) -> bool:
    count = len(polygon)
    for k in range(count):
        ax, ay = polygon[k]
        bx, by = polygon[(k + 1) % count]
        if ax * by - ay * bx < 0.0:
            return False
    return True


# ------------------------------------------------------------------------------------------ integrals


@dataclass(frozen=True)
class CellMoments:
    """Integrals of phi over the cell: mass, first moment (world frame) and polar second moment about p."""

    mass: float
    first: Point
    second: float

    @property
    def centroid(self) -> Point:
        """Eq. (13): the centroid ``C_V = (1 / M_V) int q phi(q) dq`` (world frame)."""
        return (self.first[0] / self.mass, self.first[1] / self.mass)


def _uniform_moments(pieces: CellPieces) -> tuple[float, float, float, float]:
    tri = [((ax, ay), (bx, by)) for (ax, ay), (bx, by) in pieces.triangles.tolist()]
    return _uniform_sums(tri, [(t0, dt) for t0, dt in pieces.sectors.tolist()], pieces.radius)


def _uniform_sums(
    triangles: Sequence[tuple[Point, Point]], sectors: Sequence[tuple[float, float]], r: float
) -> tuple[float, float, float, float]:
    """Mass, first moment (about the drone) and polar second moment of the uniform density over the fan.

    Closed forms per triangle ``(0, a, b)`` and per sector, summed in scalar Python with exactly the
    arithmetic of the numpy expressions they replace (elementwise, then :func:`_pairwise_sum`, numpy's
    summation order), so the sums are bit for bit those numpy gave; at a dozen pieces numpy's per-call
    overhead was most of a cell's cost. The sines and cosines stay numpy's (its float64 ``sin`` / ``cos``
    may differ from libm's in the last bit on some CPUs).
    """
    mass = mx = my = second = 0.0
    if triangles:
        areas, fx, fy, polar = [], [], [], []
        for (ax, ay), (bx, by) in triangles:
            area = 0.5 * (ax * by - ay * bx)
            areas.append(area)
            fx.append(area * (ax + bx) / 3.0)
            fy.append(area * (ay + by) / 3.0)
            polar.append(area / 6.0 * ((ax * ax + ay * ay) + (bx * bx + by * by) + (ax * bx + ay * by)))
        mass += _pairwise_sum(areas)
        mx += _pairwise_sum(fx)
        my += _pairwise_sum(fy)
        second += _pairwise_sum(polar)
    if sectors:
        # Centroid of a sector at distance 4 r sin(sweep/2) / (3 sweep) along its bisector.
        scale, rr, r4 = (2.0 / 3.0) * r**3, 0.5 * r * r, r**4
        areas, fx, fy, polar = [], [], [], []
        for theta0, sweep in sectors:
            first = scale * float(_np_sin(sweep / 2.0))  # numpy's sin on one value: its array loop's bits
            mid = theta0 + sweep / 2.0
            areas.append(rr * sweep)
            fx.append(first * float(_np_cos(mid)))
            fy.append(first * float(_np_sin(mid)))
            polar.append(r4 * sweep / 4.0)
        mass += _pairwise_sum(areas)
        mx += _pairwise_sum(fx)
        my += _pairwise_sum(fy)
        second += _pairwise_sum(polar)
    return mass, mx, my, second


def _pairwise_sum(values: list[float]) -> float:
    """``float(np.array(values).sum())`` in scalar Python: numpy's pairwise summation order, bit for bit
    (in order below 8 items; 8 running partial sums up to 128; halves, each a multiple of 8, above)."""
    n = len(values)
    if n < 8:
        total = 0.0
        for v in values:
            total += v
        return total
    if n <= 128:
        r0, r1, r2, r3, r4, r5, r6, r7 = values[:8]
        end = n - n % 8
        for i in range(8, end, 8):
            r0 += values[i]
            r1 += values[i + 1]
            r2 += values[i + 2]
            r3 += values[i + 3]
            r4 += values[i + 4]
            r5 += values[i + 5]
            r6 += values[i + 6]
            r7 += values[i + 7]
        total = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
        for v in values[end:]:
            total += v
        return total
    half = n // 2
    half -= half % 8
    return _pairwise_sum(values[:half]) + _pairwise_sum(values[half:])


def cell_moments(
    p: Sequence[float],
    neighbors: Sequence[Sequence[float]],
    bounds: Sequence[Sequence[float]],
    sensing_radius: float,
    density: Any = None,
) -> CellMoments:
    """Mass, first and polar second moment of phi over the range-limited Voronoi cell of eq. (12).

    Parameters
    ----------
    p : (x, y)
        The drone's world position.
    neighbors : sequence of (x, y)
        World positions of the neighbours it detects.
    bounds : sequence of (x, y)
        The convex environment polygon Q.
    sensing_radius : float
        Radius of the sensing disc, m.
    density : Density, mapping or DensityConfig, optional
        phi; uniform when omitted.
    """
    dens = Density.of(density)
    if dens.kind == "uniform" and kernels.COMPILED:  # the same arithmetic, compiled (kernels.cell)
        if "uniform" not in warm.WARM:
            warm.warm_up(("uniform",))
        ox, oy, r = float(p[0]), float(p[1]), float(sensing_radius)
        nbrs = np.array(neighbors, dtype=float).reshape(-1, 2)
        found, mass, mx, my, second = uniform_cell_moments(
            ox, oy, nbrs, _ccw_array_of_bounds(bounds), r, (2.0 / 3.0) * r**3, 0.5 * r * r, r**4
        )
        if not found:
            return CellMoments(0.0, (ox, oy), 0.0)
        return CellMoments(mass, (mx + ox * mass, my + oy * mass), second)
    if dens.kind == "gaussian" and kernels.COMPILED:  # numpy's arithmetic and order, compiled
        if "gaussian" not in warm.WARM:
            warm.warm_up(("gaussian",))
        ox, oy, r = float(p[0]), float(p[1]), float(sensing_radius)
        sigma = dens.sigma
        found, mass, mx, my, second = gaussian_cell_moments(
            ox,
            oy,
            np.array(neighbors, dtype=float).reshape(-1, 2),
            _ccw_array_of_bounds(bounds),
            r,
            dens.mean[0],
            dens.mean[1],
            sigma,
            1.0 / (2.0 * sigma**2),
            _U,
            _W,
            PANEL_SIGMAS,
            PANEL_ANGLE,
            MAX_PANELS,
        )
        if not found:
            return CellMoments(0.0, (ox, oy), 0.0)
        return CellMoments(mass, (mx + ox * mass, my + oy * mass), second)
    polygon = voronoi_polygon(p, neighbors, bounds)
    if not polygon:
        return CellMoments(0.0, (float(p[0]), float(p[1])), 0.0)
    if dens.kind == "uniform":  # the fan as lists: no arrays to build (the same sums, see _uniform_sums)
        ox, oy, r = float(p[0]), float(p[1]), float(sensing_radius)
        triangles, sectors = _fan(ox, oy, polygon, r)
        mass, mx, my, second = _uniform_sums(triangles, sectors, r)
    else:
        pieces = cell_pieces(p, polygon, sensing_radius)
        mass, mx, my, second = _gaussian_moments(pieces, dens)
        ox, oy = pieces.origin
    return CellMoments(mass, (mx + ox * mass, my + oy * mass), second)


def coverage_command_body(
    pose: Sequence[float],
    detections: Sequence[Sequence[float]],
    bounds: Sequence[Sequence[float]],
    sensing_radius: float,
    density: Any,
    k_prop: float,
) -> Point:
    """Eqs. (12)-(14) from the drone's detections: ``coverage_law_body(pose, voronoi_centroid(...))`` with
    the neighbours placed in the world from the body-frame detections ``(id, x, y)`` seen from ``pose``.

    For the uniform density with the kernels compiled this is one call of
    :func:`~swarm_runtime.control.kernels.cell.uniform_coverage_command` (the same operations, bit for bit);
    otherwise the Python functions, one after the other.
    """
    dens = density if type(density) is Density else _density_of(density)
    if dens.kind == "uniform" and kernels.COMPILED:
        if "uniform" not in warm.WARM:
            warm.warm_up(("uniform",))
        r = float(sensing_radius)
        return uniform_coverage_command(
            float(pose[0]),
            float(pose[1]),
            float(pose[2]),
            np.array(detections, dtype=float).reshape(-1, 3) if len(detections) else _NO_DETECTIONS,
            _ccw_array_of_bounds(bounds),
            r,
            (2.0 / 3.0) * r**3,
            0.5 * r * r,
            r**4,
            float(k_prop),
        )
    world = [frames.body_to_world(pose, (float(n[1]), float(n[2]))) for n in detections]
    return coverage_law_body(pose, voronoi_centroid(pose[:2], world, bounds, sensing_radius, dens), k_prop)


def voronoi_centroid(
    p: Sequence[float],
    neighbors: Sequence[Sequence[float]],
    bounds: Sequence[Sequence[float]],
    sensing_radius: float,
    density: Any = None,
) -> Point:
    """Eqs. (12)-(13): the centroid of the range-limited Voronoi cell of a drone at ``p`` (world frame).

    A cell of (numerically) zero mass, e.g. a drone outside Q or far from all density, has no centroid:
    ``p`` itself is returned, so the control law commands no motion.
    """
    moments = cell_moments(p, neighbors, bounds, sensing_radius, density)
    if moments.mass <= 1e-12:
        return (float(p[0]), float(p[1]))
    return moments.centroid


def coverage_law(p: Sequence[float], centroid: Sequence[float], k_prop: float) -> Point:
    """Eq. (14): ``u* = -k_prop (p - C_V)``, world frame, m/s."""
    return (-k_prop * (float(p[0]) - centroid[0]), -k_prop * (float(p[1]) - centroid[1]))


def coverage_law_body(pose: Sequence[float], centroid: Sequence[float], k_prop: float) -> Point:
    """Eq. (14) expressed in the body frame of ``pose``: ``iR_w u*``."""
    vx, vy = coverage_law(pose, centroid, k_prop)
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return (c * vx + s * vy, -s * vx + c * vy)


def density_mass(bounds: Sequence[Sequence[float]], density: Any = None) -> float:
    """``int_Q phi``: the total mass of the density over the environment."""
    polygon = ccw(bounds)
    cx = sum(x for x, _ in polygon) / len(polygon)
    cy = sum(y for _, y in polygon) / len(polygon)
    radius = 2.0 * max(math.hypot(x - cx, y - cy) for x, y in polygon) + 1.0
    return cell_moments((cx, cy), [], polygon, radius, density).mass


def coverage_cost(
    positions: Sequence[Sequence[float]],
    bounds: Sequence[Sequence[float]],
    sensing_radius: float,
    density: Any = None,
) -> float:
    """The range-limited locational cost of a configuration (lower is better).

    ``H = sum_i int_{V_i ∩ B(p_i, r)} ||q - p_i||^2 phi(q) dq + r^2 int_{Q minus the union of B(p_i, r)} phi``
    with V_i the Voronoi cells of all drones (global knowledge: for metrics, not for control). The sets
    ``V_i ∩ B(p_i, r)`` tile ``Q ∩ union B``, so the second term is ``r^2 (M_Q - sum_i M_i)``.
    """
    pts = [(float(x), float(y)) for x, y in positions]
    r = float(sensing_radius)
    covered_mass = 0.0
    cost = 0.0
    for i, p in enumerate(pts):
        others = pts[:i] + pts[i + 1 :]
        m = cell_moments(p, others, bounds, r, density)
        covered_mass += m.mass
        cost += m.second
    return cost + r * r * max(density_mass(bounds, density) - covered_mass, 0.0)
