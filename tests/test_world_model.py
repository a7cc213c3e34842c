"""The world's ground truth (world_server.model): detections and integration, against swarm_runtime.control.frames."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarm_runtime.control import frames
from swarm_runtime.scenario import load_scenario
from world_server.model import HOVER, WorldModel


def _model(n: int, rng, spread: float = 6.0) -> WorldModel:
    model = WorldModel(load_scenario("ring-12"))
    ids = [int(j) for j in rng.permutation(40)[:n]]  # ids not in order: detections must still be sorted
    model.ids = tuple(ids)
    model.poses = {
        j: (
            float(rng.uniform(0, spread)),
            float(rng.uniform(0, spread)),
            float(rng.uniform(-math.pi, math.pi)),
        )
        for j in ids
    }
    return model


def _reference_detections(model: WorldModel, i: int) -> list[tuple[int, float, float]]:
    """The definition, through the frames functions: j is seen iff in_fov(world_to_body(pose_i, p_j))."""
    out = []
    for j in sorted(model.ids):
        if j == i:
            continue
        rel = frames.world_to_body(model.poses[i], model.poses[j][:2])
        if frames.in_fov(rel, model.beta_rad, model.detection_range):
            out.append((j, rel[0], rel[1]))
    return out


def test_detections_are_in_fov_of_world_to_body_exactly():
    rng = np.random.default_rng(3)
    seen = 0
    for _ in range(200):
        model = _model(int(rng.integers(1, 15)), rng)
        for i in model.ids:
            got = model.detections(i)
            assert got == _reference_detections(model, i)  # bit for bit: the same arithmetic
            seen += len(got)
        assert model.all_detections() == {i: model.detections(i) for i in model.ids}
    assert seen > 500


def test_detection_boundaries():
    model = _model(1, np.random.default_rng(0))
    half = model.beta_rad / 2.0
    reach = model.detection_range
    model.ids = (0, 1, 2, 3, 4)
    model.poses = {
        0: (0.0, 0.0, 0.0),
        1: (
            reach * math.cos(half * 0.999),
            reach * math.sin(half * 0.999),
            0.0,
        ),  # on the range, inside the FOV
        2: (math.cos(half * 1.001), math.sin(half * 1.001), 0.0),  # just outside the FOV
        3: (0.0, 0.0, 1.0),  # coincident: not a detection
        4: (reach * 1.0001, 0.0, 0.0),  # beyond the range
    }
    assert [j for j, _, _ in model.detections(0)] == [1]
    assert model.detections(0) == _reference_detections(model, 0)


def test_step_is_the_exact_integration_and_hovers_without_a_command():
    rng = np.random.default_rng(5)
    model = _model(6, rng)
    before = dict(model.poses)
    ids = list(model.ids)
    commands = {j: (0.1, -0.05, 0.7) for j in ids[:4]}
    model.step(commands)
    for j in ids[:4]:
        assert model.poses[j] == frames.integrate_body_velocity(before[j], commands[j], model.dt)
    for j in ids[4:]:
        assert model.poses[j] == pytest.approx(frames.integrate_body_velocity(before[j], HOVER, model.dt))
    # A command that would make the pose non-finite is not applied: ground truth never becomes inf.
    held = model.poses[ids[0]]
    model.step({ids[0]: (math.inf, 0.0, 0.0)})
    assert model.poses[ids[0]] == held


def _numpy_proximity(model: WorldModel, i: int, reach: float) -> list[tuple[int, float, float]]:
    """Independent geometry: world offsets rotated by the rotation matrix R(theta)^T, distances by
    numpy's norm (not the model's arithmetic)."""
    ids = np.array(sorted(j for j in model.ids if j != i))
    if reach <= 0.0 or not len(ids):
        return []
    P = np.array([model.poses[j][:2] for j in ids])
    xi, yi, th = model.poses[i]
    R = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    body = (P - np.array([xi, yi])) @ R  # rows: R^T (p_j - p_i)
    dist = np.linalg.norm(P - np.array([xi, yi]), axis=1)
    keep = (dist <= reach) & (dist > 0.0)
    return [(int(j), float(x), float(y)) for j, (x, y) in zip(ids[keep], body[keep], strict=True)]


def test_proximity_against_independent_geometry():
    rng = np.random.default_rng(11)
    sensed = 0
    for _ in range(200):
        model = _model(int(rng.integers(1, 15)), rng)
        model.proximity_range = float(rng.choice([0.5, 1.0, 2.5]))
        for i in model.ids:
            got = model.proximity(i)
            want = _numpy_proximity(model, i, model.proximity_range)
            assert [j for j, _, _ in got] == [j for j, _, _ in want]  # sorted by id, same drones
            for (_, x, y), (_, wx, wy) in zip(got, want, strict=True):
                assert abs(x - wx) <= 1e-12 and abs(y - wy) <= 1e-12
                assert math.hypot(x, y) <= model.proximity_range + 1e-12  # any direction, within range
            sensed += len(got)
        assert model.all_proximity() == {i: model.proximity(i) for i in model.ids}
    assert sensed > 300


def test_proximity_senses_all_round_and_only_within_range():
    model = _model(1, np.random.default_rng(0))
    model.proximity_range = 1.0
    model.ids = (0, 1, 2, 3, 4, 5)
    model.poses = {
        0: (5.0, 3.0, math.pi / 2),  # facing +y
        1: (5.0, 2.2, 0.0),  # 0.8 m behind: not in the FOV, sensed
        2: (5.9, 3.0, 0.0),  # 0.9 m to its right
        3: (5.0, 4.0, 0.0),  # exactly on the range, ahead
        4: (6.01, 3.0, 0.0),  # just beyond
        5: (5.0, 3.0, 1.0),  # coincident: no bearing, not sensed
    }
    got = model.proximity(0)
    assert [j for j, _, _ in got] == [1, 2, 3]
    (_, x1, y1), (_, x2, y2), (_, x3, y3) = got
    assert (x1, y1) == pytest.approx((-0.8, 0.0), abs=1e-12)  # behind: body x < 0
    assert (x2, y2) == pytest.approx((0.0, -0.9), abs=1e-12)  # right: body y < 0
    assert (x3, y3) == pytest.approx((1.0, 0.0), abs=1e-12)
    assert [j for j, _, _ in model.detections(0)] == [3]  # the camera sees only the one ahead


def test_no_proximity_sensor_senses_nothing():
    """proximity_range = 0 (the paper and every built-in paper scenario): nothing, whatever the poses."""
    for name in ("paper-coverage", "paper-validation", "ring-12"):
        model = WorldModel(load_scenario(name))
        assert model.proximity_range == 0.0
        assert all(v == [] for v in model.all_proximity().values())
    model = _model(10, np.random.default_rng(1), spread=1.0)
    model.proximity_range = 0.0
    assert all(model.proximity(i) == [] for i in model.ids)
