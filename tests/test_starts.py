"""Random starts (swarm_runtime.sweep.starts): feasible by an independent check, reproducible per seed."""

from __future__ import annotations

import itertools
import math

import pytest
from shapely.geometry import Point, Polygon

from swarm_runtime.scenario import scenario_from_map
from swarm_runtime.sweep.starts import StartError, StartSpec, random_start
from world_server.model import WorldModel

ROOM = ((0.0, 0.0), (10.0, 0.0), (10.0, 6.0), (0.0, 6.0))
D = 0.5


def _scenario(poses):
    return scenario_from_map(
        {"name": "start", "drones": [{"id": i, "pose": list(p)} for i, p in enumerate(poses)]}
    )


def _undirected_components(n: int, edges) -> int:
    parent = list(range(n))

    def find(a: int) -> int:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    for i, j in edges:
        parent[find(i)] = find(j)
    return len({find(i) for i in range(n)})


def _check_feasible(poses, spec: StartSpec, complete: bool = False) -> None:
    room = Polygon(spec.bounds)
    for x, y, theta in poses:
        # shapely's distance to the boundary, not the module's own wall arithmetic
        assert room.contains(Point(x, y))
        assert room.exterior.distance(Point(x, y)) >= spec.margin - 1e-12
        assert -math.pi < theta <= math.pi
    for a, b in itertools.combinations(poses, 2):
        assert math.dist(a[:2], b[:2]) >= spec.min_separation
    # The world's own detections (what the runs will see at tick 0).
    seen = WorldModel(_scenario(poses)).all_detections()
    edges = WorldModel.edges(seen)
    n = len(poses)
    if n > 1:
        assert all(any(i in e for e in edges) for i in range(n)), "a drone that sees none and is seen by none"
    assert _undirected_components(n, edges) == 1
    if complete:
        assert len(edges) == n * (n - 1)


@pytest.mark.parametrize("n", [1, 2, 3, 6, 12])
def test_random_starts_are_feasible(n: int) -> None:
    spec = StartSpec(bounds=ROOM, margin=0.5, min_separation=1.5 * D)
    for seed in range(8):
        _check_feasible(random_start(n, seed, spec), spec)


def test_facing_cluster_starts_see_each_other() -> None:
    spec = StartSpec(
        bounds=ROOM,
        margin=1.0,
        min_separation=0.75,
        headings="facing",
        heading_noise_deg=20.0,
        cluster_radius=1.2,
        require="complete",
    )
    for seed in range(10):
        poses = random_start(3, seed, spec)
        _check_feasible(poses, spec, complete=True)
        centre = [sum(p[k] for p in poses) / 3 for k in (0, 1)]
        for x, y, theta in poses:  # each faces the centroid within the noise
            bearing = math.atan2(centre[1] - y, centre[0] - x)
            assert abs(math.remainder(theta - bearing, 2 * math.pi)) <= math.radians(20.0) + 1e-9


def test_starts_are_reproducible_per_seed() -> None:
    spec = StartSpec(bounds=ROOM)
    assert random_start(6, 3, spec) == random_start(6, 3, spec)
    assert random_start(6, 3, spec) != random_start(6, 4, spec)
    assert random_start(6, 3, spec)[:4] != random_start(4, 3, spec)  # the count is part of the seed


def test_an_impossible_start_raises_a_clear_error() -> None:
    tiny = StartSpec(bounds=((0, 0), (1, 0), (1, 1), (0, 1)), margin=0.1, min_separation=0.75, max_tries=50)
    with pytest.raises(StartError, match="no feasible start of 5 drones .* in 50 tries"):
        random_start(5, 0, tiny)
    with pytest.raises(ValueError):
        random_start(0, 0, StartSpec())
