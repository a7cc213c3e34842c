"""The world's ground truth: poses, mocap-derived detections, exact integration. Pure: no Zenoh here."""

from __future__ import annotations

import math
from collections.abc import Mapping

from swarm_runtime import frames
from swarm_runtime.scenario import Scenario

Command3 = tuple[float, float, float]
HOVER: Command3 = (0.0, 0.0, 0.0)


class WorldModel:
    """Ground-truth poses of every drone of a scenario, what each drone's camera sees, and what its
    all-round proximity sensor senses.

    Parameters
    ----------
    scenario : Scenario
        Drone ids and initial poses, FOV angle, detection range, proximity range, dt.
    """

    def __init__(self, scenario: Scenario) -> None:
        self.ids = tuple(d.id for d in scenario.drones)
        self.poses: dict[int, frames.Pose] = {d.id: tuple(float(v) for v in d.pose) for d in scenario.drones}  # type: ignore[misc]
        self.beta_rad = math.radians(scenario.cbf.beta_deg)
        self.detection_range = scenario.world.detection_range
        self.proximity_range = scenario.world.proximity_range
        self.dt = scenario.dt

    def detections(self, drone_id: int) -> list[tuple[int, float, float]]:
        """Neighbours drone ``drone_id`` detects: ``(j, x, y)`` in its body frame, sorted by id.

        j is detected iff it lies in the sector of angle beta about the drone's body x axis and within
        ``detection_range`` (the boundary counts as inside): :func:`swarm_runtime.frames.in_fov` of
        :func:`swarm_runtime.frames.world_to_body`, the same arithmetic inlined (this runs N^2 times a tick).
        """
        x, y, theta = self.poses[drone_id]
        c, s = math.cos(theta), math.sin(theta)
        half_beta, reach = self.beta_rad / 2.0, self.detection_range
        seen = []
        for j, (xj, yj, _) in self.poses.items():
            if j == drone_id:
                continue
            dx, dy = xj - x, yj - y
            bx, by = c * dx + s * dy, -s * dx + c * dy
            dist = math.hypot(bx, by)
            if dist > reach or dist == 0.0:
                continue
            if abs(math.atan2(by, bx)) <= half_beta:
                seen.append((j, bx, by))
        seen.sort()
        return seen

    def all_detections(self) -> dict[int, list[tuple[int, float, float]]]:
        """:meth:`detections` of every drone."""
        return {i: self.detections(i) for i in self.ids}

    def proximity(self, drone_id: int) -> list[tuple[int, float, float]]:
        """Drones the all-round proximity sensor of ``drone_id`` senses: ``(j, x, y)`` in its body frame,
        sorted by id.

        j is sensed iff its distance is at most ``proximity_range``, in any direction (the boundary counts
        as inside; a drone at the very same point has no bearing and is not sensed, as in
        :meth:`detections`). With ``proximity_range = 0`` (no sensor, the paper) nothing is sensed.
        """
        reach = self.proximity_range
        if reach <= 0.0:
            return []
        x, y, theta = self.poses[drone_id]
        c, s = math.cos(theta), math.sin(theta)
        sensed = []
        for j, (xj, yj, _) in self.poses.items():
            if j == drone_id:
                continue
            dx, dy = xj - x, yj - y
            dist = math.hypot(dx, dy)
            if 0.0 < dist <= reach:
                sensed.append((j, c * dx + s * dy, -s * dx + c * dy))
        sensed.sort()
        return sensed

    def all_proximity(self) -> dict[int, list[tuple[int, float, float]]]:
        """:meth:`proximity` of every drone."""
        return {i: self.proximity(i) for i in self.ids}

    @staticmethod
    def edges(detections: Mapping[int, list[tuple[int, float, float]]]) -> list[tuple[int, int]]:
        """Directed edges ``(i, j)``: i detects j."""
        return [(i, j) for i, seen in sorted(detections.items()) for j, _, _ in seen]

    def step(self, commands: Mapping[int, Command3]) -> None:
        """Advance every drone by dt with its body command held constant (eq. 2, exact); missing -> hover."""
        for i in self.ids:
            u = commands.get(i, HOVER)
            pose = frames.integrate_body_velocity(self.poses[i], u, self.dt)
            if all(math.isfinite(v) for v in pose):  # ground truth never becomes NaN/inf
                self.poses[i] = pose

    def pose_rows(self) -> list[tuple[int, float, float, float]]:
        """``[id, x, y, theta]`` rows for world/state."""
        return [(i, *self.poses[i]) for i in self.ids]
