"""The world's ground truth: poses, mocap-derived detections, integration through the scenario's plant.
Pure: no Zenoh here."""

from __future__ import annotations

import math
import operator
from collections.abc import Mapping
from typing import Any

import numpy as np

from swarm_runtime.control import frames, kernels
from swarm_runtime.control.kernels import geometry, warm
from swarm_runtime.dynamics import DronePlant, build_plant
from swarm_runtime.scenario import Scenario

Command3 = tuple[float, float, float]
Sensed = dict[int, list[tuple[int, float, float]]]
HOVER: Command3 = (0.0, 0.0, 0.0)
#: From this many drones on, :meth:`WorldModel.all_detections` and :meth:`WorldModel.all_proximity` run
#: vectorised (numpy, N^2 pairs at once); below, the scalar loop is faster.
VECTOR_MIN_N = 16
#: Relative band around a range or angle boundary inside which the vectorised path defers a pair to the
#: scalar definition (numpy's arctan2 / sqrt may differ from math's in the last bits; the band is far wider).
_BAND = 1e-9
#: From this many drones on, the sensing and the kinematic step run compiled
#: (:mod:`swarm_runtime.control.kernels.geometry`, the same arithmetic); below, the kernel's fixed cost
#: (arrays in and out) exceeds the Python loop's.
COMPILED_MIN_N = 5
#: Ids up to this size in magnitude cross the compiled pair loop as floats exactly (2**53).
_EXACT_ID = 2**53


class WorldModel:
    """Ground-truth poses of every drone of a scenario, what each drone's camera sees, and what its
    all-round proximity sensor senses.

    Parameters
    ----------
    scenario : Scenario
        Drone ids and initial poses, FOV angle, detection range, proximity range, dt, and the ``[plant]``
        the drones fly through (:mod:`swarm_runtime.dynamics`; absent or kinematic: eq. 2, exactly).
    """

    def __init__(self, scenario: Scenario) -> None:
        self.ids = tuple(d.id for d in scenario.drones)
        self.poses: dict[int, frames.Pose] = {d.id: tuple(float(v) for v in d.pose) for d in scenario.drones}  # type: ignore[misc]
        self.beta_rad = math.radians(scenario.cbf.beta_deg)
        self.detection_range = scenario.world.detection_range
        self.proximity_range = scenario.world.proximity_range
        self.dt = scenario.dt
        #: The drones' dynamics; None for the kinematic plant (eq. 2: the step is the one it always was).
        self.dynamics: DronePlant | None = build_plant(scenario.plant, self.poses, self.dt, scenario.seed)

    def detections(self, drone_id: int) -> list[tuple[int, float, float]]:
        """Neighbours drone ``drone_id`` detects: ``(j, x, y)`` in its body frame, sorted by id.

        j is detected iff it lies in the sector of angle beta about the drone's body x axis and within
        ``detection_range`` (the boundary counts as inside): :func:`swarm_runtime.control.frames.in_fov` of
        :func:`swarm_runtime.control.frames.world_to_body`, the same arithmetic inlined (this runs N^2 times a tick).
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
        """:meth:`detections` of every drone (compiled, or vectorised from :data:`VECTOR_MIN_N` drones on:
        the same result)."""
        both = self._sensed_compiled(proximity=False) if len(self.poses) >= COMPILED_MIN_N else None
        if both is not None:
            return both[0]
        if len(self.poses) < VECTOR_MIN_N:
            return {i: self.detections(i) for i in self.ids}
        return self._sensed_vectorised(fov=True)

    def _body_offsets(self) -> tuple[list[int], np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Every pair's world offset ``dx, dy`` (row i, column j: ``x_j - x_i``) and body-frame offset
        ``bx, by``, with exactly the scalar arithmetic (same operations, same order, math.cos / math.sin)."""
        ids = list(self.poses)
        pose = np.array([self.poses[j] for j in ids], dtype=float)
        x, y = pose[:, 0], pose[:, 1]
        c = np.array([math.cos(th) for th in pose[:, 2].tolist()])[:, None]
        s = np.array([math.sin(th) for th in pose[:, 2].tolist()])[:, None]
        dx = x[None, :] - x[:, None]
        dy = y[None, :] - y[:, None]
        return ids, dx, dy, c * dx + s * dy, -s * dx + c * dy

    def _sensed_vectorised(self, fov: bool) -> dict[int, list[tuple[int, float, float]]]:
        """FOV detections (``fov``) or proximity of every drone, deciding pairs in numpy and deferring those
        within :data:`_BAND` of a boundary to the scalar test, so the result is the scalar one exactly."""
        ids, dx, dy, bx, by = self._body_offsets()
        if fov:
            reach = self.detection_range
            d2 = bx * bx + by * by
            ang = np.abs(np.arctan2(by, bx))
            half = self.beta_rad / 2.0
            sure = (ang < half * (1 - _BAND)) & (d2 < reach * reach * (1 - _BAND))
            out = (ang > half * (1 + _BAND) + _BAND) | (d2 > reach * reach * (1 + _BAND))
        else:
            reach = self.proximity_range
            d2 = dx * dx + dy * dy
            sure = d2 < reach * reach * (1 - _BAND)
            out = d2 > reach * reach * (1 + _BAND)
        tiny = d2 < 1e-200  # coincident (or nearly): the scalar test decides
        sure &= ~tiny
        np.fill_diagonal(sure, False)
        maybe = ~sure & ~out
        np.fill_diagonal(maybe, False)
        bxl, byl = bx.tolist(), by.tolist()
        rows: list[list[tuple[int, float, float]]] = [[] for _ in ids]
        for r, k in zip(*(a.tolist() for a in np.nonzero(sure)), strict=True):
            rows[r].append((ids[k], bxl[r][k], byl[r][k]))
        for r, k in zip(*(a.tolist() for a in np.nonzero(maybe)), strict=True):
            if self._sees_scalar(fov, dx[r, k].item(), dy[r, k].item(), bxl[r][k], byl[r][k]):
                rows[r].append((ids[k], bxl[r][k], byl[r][k]))
        index = {j: k for k, j in enumerate(ids)}
        result: dict[int, list[tuple[int, float, float]]] = {}
        for i in self.ids:
            row = rows[index[i]]
            row.sort()
            result[i] = row
        return result

    def _sees_scalar(self, fov: bool, dx: float, dy: float, bx: float, by: float) -> bool:
        """The scalar tests of :meth:`detections` / :meth:`proximity` for one pair."""
        if fov:
            dist = math.hypot(bx, by)
            return (
                not (dist > self.detection_range or dist == 0.0)
                and abs(math.atan2(by, bx)) <= self.beta_rad / 2.0
            )
        dist = math.hypot(dx, dy)
        return 0.0 < dist <= self.proximity_range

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
        """:meth:`proximity` of every drone (compiled, or vectorised from :data:`VECTOR_MIN_N` drones on:
        the same result)."""
        if self.proximity_range <= 0.0:
            return {i: [] for i in self.ids}
        both = self._sensed_compiled(proximity=True) if len(self.poses) >= COMPILED_MIN_N else None
        if both is not None:
            return both[1]
        if len(self.poses) < VECTOR_MIN_N:
            return {i: self.proximity(i) for i in self.ids}
        return self._sensed_vectorised(fov=False)

    def all_sensed(
        self,
    ) -> tuple[dict[int, list[tuple[int, float, float]]], dict[int, list[tuple[int, float, float]]]]:
        """``(all_detections(), all_proximity())``, the same lists. Below :data:`VECTOR_MIN_N` drones with
        the proximity sensor on, one scalar pass over the pairs serves both sensors: a pair's body-frame
        offset is the same arithmetic in :meth:`detections` and :meth:`proximity`. With the kernels
        compiled, one call of :func:`~swarm_runtime.control.kernels.geometry.sense_pairs` (the same
        arithmetic) serves both, whatever the count."""
        reach_p = self.proximity_range
        both = self._sensed_compiled(reach_p > 0.0) if len(self.poses) >= COMPILED_MIN_N else None
        if both is not None:
            return both
        if reach_p <= 0.0 or len(self.poses) >= VECTOR_MIN_N:
            return self.all_detections(), self.all_proximity()
        half_beta, reach = self.beta_rad / 2.0, self.detection_range
        poses = list(self.poses.items())
        seen_all: dict[int, list[tuple[int, float, float]]] = {}
        near_all: dict[int, list[tuple[int, float, float]]] = {}
        for i in self.ids:
            x, y, theta = self.poses[i]
            c, s = math.cos(theta), math.sin(theta)
            seen, near = [], []
            for j, (xj, yj, _) in poses:
                if j == i:
                    continue
                dx, dy = xj - x, yj - y
                bx, by = c * dx + s * dy, -s * dx + c * dy
                dist = math.hypot(bx, by)
                if not (dist > reach or dist == 0.0) and abs(math.atan2(by, bx)) <= half_beta:
                    seen.append((j, bx, by))
                dist = math.hypot(dx, dy)
                if 0.0 < dist <= reach_p:
                    near.append((j, bx, by))
            seen.sort()
            near.sort()
            seen_all[i], near_all[i] = seen, near
        return seen_all, near_all

    def _sensed_compiled(self, proximity: bool) -> tuple[Sensed, Sensed] | None:
        """``(all_detections(), all_proximity())`` by the compiled pair loop, or None when the kernels are
        not compiled or the kernel leaves the tick to the Python (a pose not finite, a distance within
        :data:`~swarm_runtime.control.kernels.geometry.RANGE_BAND` of a range, odd parameters). Without
        ``proximity`` the second dict has empty lists."""
        half_beta, reach = self.beta_rad / 2.0, self.detection_range
        reach_p = self.proximity_range if proximity else 0.0
        if not (kernels.COMPILED and 0.0 < reach < math.inf and 0.0 <= half_beta < math.inf):
            return None
        if not reach_p < math.inf:
            return None
        layout = self._layout()
        if layout is None:
            return None
        order, ids_f, id_rows, out, start = layout
        n = ids_f.shape[0]
        try:
            pose = np.array(order(self.poses) if n > 1 else [self.poses[k] for k in self.poses], dtype=float)
        except (TypeError, ValueError, OverflowError):  # odd poses: the Python decides
            return None
        if pose.shape != (n, 3):
            return None
        if "world" not in warm.WARM:
            warm.warm_up(("world",))
        if not geometry.sense_pairs(pose, ids_f, half_beta, reach, reach_p, geometry.RANGE_BAND, out, start):
            return None
        cut = start.tolist()
        js, xs, ys = out[:, : cut[-1]].tolist()
        flat = list(zip(map(int, js), xs, ys, strict=True))
        seen = {i: flat[cut[r] : cut[r + 1]] for i, r in id_rows}
        near = {i: flat[cut[n + r] : cut[n + r + 1]] for i, r in id_rows}
        return seen, near

    def _layout(self) -> tuple[Any, np.ndarray, tuple[tuple[int, int], ...], np.ndarray, np.ndarray] | None:
        """What the compiled pair loop needs besides the poses, kept while the drones stay the same: a getter
        of the poses in increasing id order, the ids as floats, each of :attr:`ids` with its row, and the
        kernel's output arrays. None when the ids cannot cross as floats exactly (then the Python decides)."""
        key = (tuple(self.poses), self.ids)
        kept = getattr(self, "_kept_layout", None)
        if kept is not None and kept[0] == key:
            return kept[1]
        order = sorted(self.poses)
        n = len(order)
        if not order or not all(type(j) is int and -_EXACT_ID <= j <= _EXACT_ID for j in order):
            return None
        row = {j: k for k, j in enumerate(order)}
        if any(i not in row for i in self.ids):
            return None
        layout = (
            operator.itemgetter(*order),
            np.array(order, dtype=float),
            tuple((i, row[i]) for i in self.ids),
            np.empty((3, max(2 * n * (n - 1), 1))),
            np.empty(2 * n + 1, dtype=np.int64),
        )
        self._kept_layout = (key, layout)
        return layout

    @staticmethod
    def edges(detections: Mapping[int, list[tuple[int, float, float]]]) -> list[tuple[int, int]]:
        """Directed edges ``(i, j)``: i detects j."""
        return [(i, j) for i, seen in sorted(detections.items()) for j, _, _ in seen]

    def step(self, commands: Mapping[int, Command3]) -> None:
        """Advance every drone by dt with its body command held constant (eq. 2, exact), or through the
        scenario's plant; missing -> hover."""
        if self.dynamics is not None:
            self.dynamics.step(self.poses, commands)
            return
        if kernels.COMPILED and len(self.ids) >= COMPILED_MIN_N and self._step_compiled(commands):
            return
        isfinite = math.isfinite
        for i in self.ids:
            u = commands.get(i, HOVER)
            pose = frames.integrate_body_velocity(self.poses[i], u, self.dt)
            if isfinite(pose[0]) and isfinite(pose[1]) and isfinite(pose[2]):  # truth never becomes NaN/inf
                self.poses[i] = pose

    def _step_compiled(self, commands: Mapping[int, Command3]) -> bool:
        """:meth:`step` with the kinematic plant by :func:`~swarm_runtime.control.kernels.geometry.integrate_poses`
        (the same arithmetic); False, nothing done, when it cannot (a value not a float, a pose not finite):
        then the Python loop decides."""
        ids = self.ids
        try:
            pose = np.array([self.poses[i] for i in ids], dtype=float).reshape(-1, 3)
            u = np.array([commands.get(i, HOVER) for i in ids], dtype=float).reshape(-1, 3)
        except (TypeError, ValueError, OverflowError):
            return False
        if pose.shape[0] != len(ids) or u.shape[0] != len(ids):
            return False
        if "world" not in warm.WARM:
            warm.warm_up(("world",))
        new = np.empty((len(ids), 3))
        if not geometry.integrate_poses(pose, u, float(self.dt), new):
            return False
        self.poses.update(zip(ids, map(tuple, new.tolist()), strict=True))
        return True

    def prepare(self) -> None:
        """Ready the plant before the first tick (crazyflow loads and compiles its simulator: seconds);
        nothing for the kinematic and lag plants. The world's compiled kernels loaded (or compiled once)."""
        prepare = getattr(self.dynamics, "prepare", None)
        if prepare is not None:
            prepare()
        warm.warm_up(("world",))

    def twist(self, drone_id: int) -> Command3 | None:
        """Drone ``drone_id``'s measured body-frame velocity ``(vx, vy, omega)`` (what its odometry gives),
        or None with the kinematic plant (the flown velocity is the command)."""
        if self.dynamics is None:
            return None
        return self.dynamics.twist(drone_id, self.poses[drone_id][2])

    def pose_rows(self) -> list[tuple[int, float, float, float]]:
        """``[id, x, y, theta]`` rows for world/state."""
        return [(i, *self.poses[i]) for i in self.ids]
