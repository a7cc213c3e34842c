"""Random initial poses that are feasible for the paper's problem, reproducible from a seed.

A start is feasible when every drone lies inside the room with a margin, every pair is at least
``min_separation`` apart (default 1.5 D), and the initial detection graph is connected as an undirected
graph (each drone sees or is seen by another, and no group is cut off), or complete when asked (every
drone sees every other, as the paper's coverage experiment starts). Starts are drawn by rejection
sampling from a :class:`numpy.random.Generator` seeded with ``(n, seed)``, so a start depends only on its
drone count and seed; the number of tries is bounded and running out raises :class:`StartError`.

Pure: no Zenoh, no MCAP. The detection rule is the world's (a neighbour is seen iff it lies in the sector
of angle beta about the body x axis and within ``detection_range``, the border counting as inside).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from swarm_runtime.errors import SwarmError

__all__ = [
    "HEADINGS",
    "REQUIREMENTS",
    "StartError",
    "StartSpec",
    "detection_graph",
    "is_feasible",
    "random_start",
]

#: How headings are drawn: uniformly at random, or facing the drones' centroid (plus noise).
HEADINGS = ("random", "facing")
#: What the initial detection graph must be.
REQUIREMENTS = ("connected", "complete")


class StartError(SwarmError):
    """No feasible start was found within the allowed number of tries."""


@dataclass(frozen=True)
class StartSpec:
    """How random starts are drawn.

    Parameters
    ----------
    bounds : sequence of (x, y)
        The room, a convex counter-clockwise polygon, m.
    margin : float
        Least distance from every drone to every wall, m.
    min_separation : float
        Least distance between any two drones, m (the issue asks for 1.5 D).
    beta_deg : float
        Field of view of the camera, degrees.
    detection_range : float
        Range of the camera, m.
    headings : str
        ``"random"`` (uniform in (-pi, pi]) or ``"facing"`` (towards the centroid of the drones, plus a
        uniform error of at most ``heading_noise_deg``).
    heading_noise_deg : float
        Largest heading error of ``"facing"``, degrees.
    cluster_radius : float or None
        When set, drones are drawn in a disc of this radius about a random centre (the paper's drones start
        close together); otherwise anywhere in the room.
    require : str
        ``"connected"`` or ``"complete"`` detection graph.
    max_tries : int
        Bound on the number of candidate starts drawn.
    """

    bounds: tuple[tuple[float, float], ...] = ((0.0, 0.0), (10.0, 0.0), (10.0, 6.0), (0.0, 6.0))
    margin: float = 0.5
    min_separation: float = 0.75
    beta_deg: float = 100.0
    detection_range: float = 6.0
    headings: str = "random"
    heading_noise_deg: float = 0.0
    cluster_radius: float | None = None
    require: str = "connected"
    max_tries: int = 20_000


def detection_graph(poses: np.ndarray, beta_deg: float, detection_range: float) -> np.ndarray:
    """Directed detection adjacency of ``poses``: ``A[i, j]`` iff drone i's camera sees drone j.

    Parameters
    ----------
    poses : (n, 3) array
        World poses ``(x, y, theta)``.
    beta_deg : float
        Field of view, degrees.
    detection_range : float
        Camera range, m.

    Returns
    -------
    (n, n) bool array
        Zero diagonal.
    """
    p = np.asarray(poses, dtype=float)
    dx = p[None, :, 0] - p[:, None, 0]
    dy = p[None, :, 1] - p[:, None, 1]
    c, s = np.cos(p[:, 2])[:, None], np.sin(p[:, 2])[:, None]
    bx, by = c * dx + s * dy, -s * dx + c * dy
    dist = np.hypot(bx, by)
    seen = (
        (dist <= detection_range) & (dist > 0.0) & (np.abs(np.arctan2(by, bx)) <= math.radians(beta_deg) / 2)
    )
    np.fill_diagonal(seen, False)
    return seen


def _connected(adjacency: np.ndarray) -> bool:
    """Whether the undirected graph of ``adjacency`` (either direction counts) is connected."""
    n = len(adjacency)
    if n <= 1:
        return True
    undirected = adjacency | adjacency.T
    reached = np.zeros(n, dtype=bool)
    reached[0] = True
    frontier = [0]
    while frontier:
        i = frontier.pop()
        new = undirected[i] & ~reached
        reached |= new
        frontier.extend(np.flatnonzero(new).tolist())
    return bool(reached.all())


def _inset_box(bounds: Sequence[Sequence[float]]) -> tuple[float, float, float, float]:
    xs, ys = [b[0] for b in bounds], [b[1] for b in bounds]
    return min(xs), max(xs), min(ys), max(ys)


def _wall_distance(points: np.ndarray, bounds: Sequence[Sequence[float]]) -> np.ndarray:
    """Signed distance of each point to the nearest wall of the convex CCW polygon (> 0 inside)."""
    out = np.full(len(points), np.inf)
    n = len(bounds)
    for k in range(n):
        a, b = np.asarray(bounds[k], float), np.asarray(bounds[(k + 1) % n], float)
        edge = b - a
        normal = np.array([-edge[1], edge[0]]) / np.hypot(*edge)  # inward for a CCW polygon
        out = np.minimum(out, (points - a) @ normal)
    return out


def _draw_positions(rng: np.random.Generator, n: int, spec: StartSpec) -> np.ndarray:
    x0, x1, y0, y1 = _inset_box(spec.bounds)
    if spec.cluster_radius is None:
        return np.column_stack([rng.uniform(x0, x1, n), rng.uniform(y0, y1, n)])
    centre = np.array([rng.uniform(x0, x1), rng.uniform(y0, y1)])
    radius = spec.cluster_radius * np.sqrt(rng.uniform(0.0, 1.0, n))  # uniform in the disc
    angle = rng.uniform(-math.pi, math.pi, n)
    return centre + np.column_stack([radius * np.cos(angle), radius * np.sin(angle)])


def _draw_headings(rng: np.random.Generator, positions: np.ndarray, spec: StartSpec) -> np.ndarray:
    n = len(positions)
    if spec.headings == "random":
        return rng.uniform(-math.pi, math.pi, n)
    towards = positions.mean(axis=0) - positions
    noise = math.radians(spec.heading_noise_deg)
    return np.arctan2(towards[:, 1], towards[:, 0]) + rng.uniform(-noise, noise, n)


def is_feasible(poses: np.ndarray, spec: StartSpec) -> bool:
    """Whether ``poses`` (an ``(n, 3)`` array of ``(x, y, theta)``) meet ``spec``'s room margin,
    separation and detection-graph requirement (what :func:`random_start` draws until it holds)."""
    poses = np.asarray(poses, dtype=float)
    points = poses[:, :2]
    if np.any(_wall_distance(points, spec.bounds) < spec.margin):
        return False
    if len(points) > 1:
        d = np.hypot(points[:, None, 0] - points[None, :, 0], points[:, None, 1] - points[None, :, 1])
        if np.min(d[np.triu_indices(len(points), 1)]) < spec.min_separation:
            return False
    seen = detection_graph(poses, spec.beta_deg, spec.detection_range)
    if spec.require == "complete":
        return bool(seen.sum() == len(poses) * (len(poses) - 1))
    return _connected(seen)


def random_start(n: int, seed: int, spec: StartSpec) -> list[tuple[float, float, float]]:
    """A feasible start of ``n`` drones, the same for the same ``(n, seed, spec)``.

    Parameters
    ----------
    n : int
        Number of drones (>= 1).
    seed : int
        Seed (>= 0); the generator is ``numpy.random.default_rng([n, seed])``.
    spec : StartSpec
        Room, separations, headings and the graph required.

    Returns
    -------
    list of (x, y, theta)
        World poses, theta wrapped to (-pi, pi].

    Raises
    ------
    StartError
        If no feasible start turned up within ``spec.max_tries`` candidates.
    ValueError
        If ``n`` or ``seed`` is negative or ``spec`` names an unknown heading or requirement.
    """
    if n < 1 or seed < 0:
        raise ValueError(f"need n >= 1 and seed >= 0, got n = {n}, seed = {seed}")
    if spec.headings not in HEADINGS or spec.require not in REQUIREMENTS:
        raise ValueError(f"headings must be one of {HEADINGS} and require one of {REQUIREMENTS}")
    rng = np.random.default_rng([n, seed])
    for _ in range(spec.max_tries):
        positions = _draw_positions(rng, n, spec)
        headings = _draw_headings(rng, positions, spec)
        poses = np.column_stack([positions, headings])
        if is_feasible(poses, spec):
            wrapped = [math.remainder(float(th), 2.0 * math.pi) for th in headings]
            return [
                (float(x), float(y), math.pi if th <= -math.pi else th)
                for (x, y), th in zip(positions, wrapped, strict=True)
            ]
    raise StartError(
        f"no feasible start of {n} drones (seed {seed}) in {spec.max_tries} tries: inside the room with a "
        f"{spec.margin} m margin, pairs >= {spec.min_separation} m apart, a {spec.require} detection graph; "
        "enlarge the room, lower the separation or raise max_tries"
    )
