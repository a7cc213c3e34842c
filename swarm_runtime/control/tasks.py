"""Task controllers: what a drone wants to do (u*, body frame) before the CBF makes it safe.

``coverage`` is eq. (14) on the drone's range-limited Voronoi cell, from its detections only;
``waypoint`` flies towards a goal with the same proportional gain; ``hold`` asks for no motion.
Desired yaw rate is 0 for every task (the CBF turns the drone when keeping a neighbour in view needs it).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from swarm_runtime.control import frames
from swarm_runtime.control.coverage import coverage_command_body
from swarm_runtime.errors import ParameterError

TASK_KINDS = ("coverage", "waypoint", "hold")


def neighbors_to_world(
    pose: Sequence[float], neighbors: Sequence[Sequence[float]]
) -> list[tuple[float, float]]:
    """World positions of body-frame detections ``(id, x, y)`` seen from ``pose``."""
    return [frames.body_to_world(pose, (float(n[1]), float(n[2]))) for n in neighbors]


def desired_input(
    task: Any,
    pose: Sequence[float],
    neighbors: Sequence[Sequence[float]],
    bounds: Sequence[Sequence[float]],
) -> tuple[float, float, float]:
    """The task's desired body-frame command ``u* = (vx, vy, omega)``.

    Parameters
    ----------
    task : TaskConfig-like
        Has ``kind`` and, as the kind needs, ``k_prop``, ``sensing_radius``, ``density``, ``goal``.
    pose : (x, y, theta)
        The drone's own odometry pose (world frame).
    neighbors : sequence of (id, x, y)
        Its detections, body frame.
    bounds : sequence of (x, y)
        The environment polygon Q.
    """
    kind = task.kind
    if kind == "hold":
        return (0.0, 0.0, 0.0)
    if kind == "waypoint":
        goal = task.goal
        if goal is None:
            raise ParameterError("waypoint task without a goal")
        vx, vy = frames.vector_world_to_body(
            pose[2], (task.k_prop * (goal[0] - pose[0]), task.k_prop * (goal[1] - pose[1]))
        )
        return (vx, vy, 0.0)
    if kind == "coverage":
        # neighbors_to_world, voronoi_centroid and coverage_law_body in one (compiled for the uniform density)
        vx, vy = coverage_command_body(
            pose, neighbors, bounds, task.sensing_radius, task.density, task.k_prop
        )
        return (vx, vy, 0.0)
    raise ParameterError(f"unknown task kind {kind!r}; expected one of {TASK_KINDS}")
