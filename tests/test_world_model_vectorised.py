"""The world's vectorised detections and proximity (many drones) equal the scalar definition bit for bit."""

from __future__ import annotations

import math

import numpy as np
import pytest
from helpers import scattered_world_model as _model

from world_server.model import VECTOR_MIN_N


@pytest.mark.parametrize("n", [VECTOR_MIN_N, 30, 80])
def test_vectorised_equals_scalar_on_random_swarms(n: int) -> None:
    rng = np.random.default_rng(n)
    seen = sensed = 0
    for _ in range(20):
        model = _model(n, rng, spread=float(rng.uniform(2.0, 12.0)))
        det = model.all_detections()
        near = model.all_proximity()
        assert det == {i: model.detections(i) for i in model.ids}  # == on floats: bit for bit
        assert near == {i: model.proximity(i) for i in model.ids}
        seen += sum(map(len, det.values()))
        sensed += sum(map(len, near.values()))
    assert seen > 20 * n and sensed > 0


def test_vectorised_boundaries_are_the_scalar_ones() -> None:
    """Drones exactly on the range, on the FOV edges, coincident, just outside: the boundary band goes to
    the scalar test, so each is classified as :meth:`WorldModel.detections` does."""
    model = _model(VECTOR_MIN_N, np.random.default_rng(1), spread=1.0)
    half, reach = model.beta_rad / 2.0, model.detection_range
    poses = {
        0: (0.0, 0.0, 0.0),
        1: (reach * math.cos(half), reach * math.sin(half), 0.0),  # on both boundaries
        2: (math.cos(half), -math.sin(half), 0.0),  # on the lower FOV edge
        3: (0.0, 0.0, 1.0),  # coincident
        4: (reach, 0.0, 0.0),  # exactly on the range
        5: (reach * (1 + 1e-15), 0.0, 0.0),  # just beyond
        6: (model.proximity_range, 0.0, 2.0),  # proximity boundary
        7: (0.0, -model.proximity_range, 0.0),
    }
    # Far-away fillers keep the count at the vectorised threshold.
    poses.update({100 + k: (1000.0 + 10 * k, 1000.0, 0.0) for k in range(VECTOR_MIN_N - len(poses))})
    model.poses = poses
    model.ids = tuple(poses)
    assert len(model.poses) >= VECTOR_MIN_N
    assert model.all_detections() == {i: model.detections(i) for i in model.ids}
    assert model.all_proximity() == {i: model.proximity(i) for i in model.ids}
    assert [j for j, _, _ in model.all_detections()[0]] == [j for j, _, _ in model.detections(0)]


@pytest.mark.parametrize("n", [2, 5, 12, VECTOR_MIN_N - 1, VECTOR_MIN_N, 30])
@pytest.mark.parametrize("proximity", [0.0, 1.0, 3.0])
def test_all_sensed_is_detections_and_proximity(n: int, proximity: float) -> None:
    """One pass for both sensors (the sweep engine's) gives both sensors' lists, bit for bit, boundaries
    (coincident drones, a drone exactly at the proximity range) included."""
    rng = np.random.default_rng(100 + n)
    sensed = 0
    for trial in range(15):
        model = _model(n, rng, spread=float(rng.uniform(1.0, 8.0)), proximity=proximity)
        if trial == 0 and n >= 3:  # on top of each other, and exactly at the proximity range
            a, b, c = model.ids[:3]
            model.poses[b] = model.poses[a]
            model.poses[c] = (model.poses[a][0] + proximity, model.poses[a][1], 0.3)
        det, near = model.all_sensed()
        assert repr(det) == repr({i: model.detections(i) for i in model.ids})
        assert repr(near) == repr({i: model.proximity(i) for i in model.ids})
        sensed += sum(map(len, near.values()))
    assert sensed > 0 or proximity == 0.0
