"""Task controllers: hold, waypoint and coverage produce the documented body-frame u*."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from swarm_runtime.control.coverage import coverage_law, voronoi_centroid
from swarm_runtime.control.tasks import TASK_KINDS, desired_input, neighbors_to_world
from swarm_runtime.errors import ParameterError
from swarm_runtime.scenario import DensityConfig, TaskConfig

RECT = [(0.0, 0.0), (10.0, 0.0), (10.0, 6.0), (0.0, 6.0)]
GAUSS = DensityConfig("gaussian", (7.0, 3.0), 1.0)


def rot(theta: float) -> np.ndarray:
    """wR_i: body -> world."""
    return np.array([[math.cos(theta), -math.sin(theta)], [math.sin(theta), math.cos(theta)]])


def to_body(pose, world_points, ids=None):
    """Independent world -> body conversion of neighbour positions, as the world server would detect them."""
    p = np.asarray(pose[:2], dtype=float)
    out = []
    for n, q in enumerate(world_points):
        bx, by = rot(pose[2]).T @ (np.asarray(q, dtype=float) - p)
        out.append((n if ids is None else ids[n], float(bx), float(by)))
    return out


def random_pose(rng):
    return (float(rng.uniform(0.5, 9.5)), float(rng.uniform(0.5, 5.5)), float(rng.uniform(-math.pi, math.pi)))


def test_task_kinds():
    assert set(TASK_KINDS) == {"coverage", "waypoint", "hold"}


@pytest.mark.parametrize("pose", [(0.0, 0.0, 0.0), (3.0, 2.0, 1.3), (-50.0, 7.0, -3.0)])
def test_hold_is_zero(pose):
    task = TaskConfig(kind="hold")
    assert desired_input(task, pose, [], RECT) == (0.0, 0.0, 0.0)
    assert desired_input(task, pose, [(1, 1.0, 0.2), (4, 2.0, -1.0)], RECT) == (0.0, 0.0, 0.0)
    assert desired_input(SimpleNamespace(kind="hold"), pose, [], RECT) == (0.0, 0.0, 0.0)


def test_waypoint_is_body_frame_proportional_law():
    rng = np.random.default_rng(0)
    for _ in range(100):
        pose = random_pose(rng)
        goal = (float(rng.uniform(0, 10)), float(rng.uniform(0, 6)))
        k = float(rng.uniform(0.0, 2.0))
        task = TaskConfig(kind="waypoint", k_prop=k, goal=goal)
        vx, vy, omega = desired_input(task, pose, to_body(pose, [(5.0, 3.0)]), RECT)
        assert omega == 0.0
        world = rot(pose[2]) @ np.array([vx, vy])
        assert world == pytest.approx(k * (np.asarray(goal) - np.asarray(pose[:2])), abs=1e-12)
    # facing +y with the goal 2 m ahead (+y in the world): straight ahead in the body
    task = SimpleNamespace(kind="waypoint", k_prop=0.5, goal=(1.0, 3.0))
    assert desired_input(task, (1.0, 1.0, math.pi / 2), [], RECT) == pytest.approx((1.0, 0.0, 0.0), abs=1e-12)
    # at the goal: no motion
    assert desired_input(task, (1.0, 3.0, 0.7), [], RECT) == pytest.approx((0.0, 0.0, 0.0), abs=1e-15)


def test_waypoint_without_goal_is_a_parameter_error():
    with pytest.raises(ParameterError):
        desired_input(TaskConfig(kind="waypoint"), (1.0, 1.0, 0.0), [], RECT)


@pytest.mark.parametrize(
    "density", [DensityConfig(), GAUSS, {"kind": "gaussian", "mean": [3.0, 4.0], "sigma": 2.0}]
)
def test_coverage_uses_world_neighbours_reconstructed_from_detections(density):
    rng = np.random.default_rng(1)
    for _ in range(60):
        pose = random_pose(rng)
        world_nbrs = [tuple(rng.uniform((0, 0), (10, 6))) for _ in range(int(rng.integers(0, 6)))]
        ids = [int(i) for i in rng.permutation(50)[: len(world_nbrs)]]
        detections = to_body(pose, world_nbrs, ids)
        radius, k = float(rng.uniform(1.0, 6.0)), float(rng.uniform(0.1, 2.0))
        task = SimpleNamespace(kind="coverage", k_prop=k, sensing_radius=radius, density=density)
        vx, vy, omega = desired_input(task, pose, detections, RECT)
        assert omega == 0.0
        c = voronoi_centroid(pose[:2], world_nbrs, RECT, radius, density)
        expected_world = np.array(coverage_law(pose[:2], c, k))
        assert rot(pose[2]) @ np.array([vx, vy]) == pytest.approx(expected_world, abs=1e-9)
        assert expected_world == pytest.approx(-k * (np.asarray(pose[:2]) - np.asarray(c)), abs=1e-12)


def test_coverage_world_command_does_not_depend_on_heading():
    """Same world configuration, different headings: the detections differ, the world-frame u* does not."""
    world_nbrs = [(4.0, 3.0), (2.0, 5.0), (1.0, 0.5)]
    pose_xy = (2.0, 3.0)
    task = TaskConfig(kind="coverage", k_prop=0.5, sensing_radius=3.0, density=GAUSS)
    worlds = []
    for theta in np.linspace(-math.pi, math.pi, 13):
        pose = (*pose_xy, float(theta))
        vx, vy, _ = desired_input(task, pose, to_body(pose, world_nbrs), RECT)
        worlds.append(rot(theta) @ np.array([vx, vy]))
    for w in worlds[1:]:
        assert w == pytest.approx(worlds[0], abs=1e-9)


def test_neighbors_to_world_inverts_detection():
    pose = (2.0, 3.0, 0.8)
    world = [(4.0, 3.0), (2.0, 5.0)]
    back = neighbors_to_world(pose, to_body(pose, world, [7, 9]))
    for got, want in zip(back, world, strict=True):
        assert got == pytest.approx(want, abs=1e-12)


def test_coverage_outside_q_asks_for_no_motion():
    task = TaskConfig(kind="coverage", sensing_radius=3.0)
    u = desired_input(task, (-20.0, -20.0, 0.3), [], RECT)
    assert u == pytest.approx((0.0, 0.0, 0.0), abs=1e-15)
    assert all(math.isfinite(v) for v in u)


def test_coverage_output_is_finite_floats():
    task = TaskConfig(kind="coverage", density=GAUSS)
    u = desired_input(task, np.array([2.0, 3.0, 0.1]), [(1, 1.0, 0.0), (2, -0.5, 1.0)], RECT)
    assert len(u) == 3
    assert all(isinstance(v, float) and math.isfinite(v) for v in u)


@pytest.mark.parametrize("kind", ["orbit", "", "Coverage", None])
def test_unknown_kind_is_a_parameter_error(kind):
    with pytest.raises(ParameterError):
        desired_input(SimpleNamespace(kind=kind, k_prop=0.5, goal=(1, 1)), (1.0, 1.0, 0.0), [], RECT)
    assert issubclass(ParameterError, ValueError)
