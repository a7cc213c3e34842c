"""From one drone's detections to the inputs of its neighbours' rows: tracks, discs, velocity estimates.

:class:`NeighborInputs` owns a :class:`~swarm_runtime.control.tracking.Tracker` for the camera's
neighbours and a :class:`~swarm_runtime.control.estimator.VelocityEstimator`, and turns each detections
message into the :class:`~swarm_runtime.control.robust_rows.NeighborInput` of every FOV neighbour
(body-frame position, disc radius, body-frame velocity estimate and bound) and the proximity drones'
positions with their radii. Deterministic: the same detections in the same order give the same inputs
(``swarm verify`` re-runs it).

- ``[tracking]`` on: missed neighbours stay as tracks (:mod:`~swarm_runtime.control.tracking`), every disc
  carries the measurement bound and the frame's age; the proximity drones get the measurement bound and
  their frame's age as their disc (they are not tracked through misses).
- ``neighbor_model = "estimated"``: each neighbour's world velocity from the estimator, rotated into the
  body frame of the current pose; otherwise (and for a young track) the worst case, ``e = None``.
"""

from __future__ import annotations

from collections.abc import Sequence

from swarm_runtime.control.estimator import VelocityEstimator
from swarm_runtime.control.frames import body_to_world, vector_world_to_body, world_to_body
from swarm_runtime.control.robust_rows import NeighborInput
from swarm_runtime.control.tracking import Tracker, TrackingParams, measurement_error_bound

__all__ = ["NeighborInputs"]


class NeighborInputs:
    """The row inputs of one drone's neighbours, message by message (module text).

    Parameters
    ----------
    tracking : TrackingParams
        The ``[tracking]`` table (``enabled = False``: no tracks, no margins).
    v_max, omega_max : float
        The speed bounds (neighbours' and own), m/s and rad/s.
    dt : float
        The tick length, s.
    estimated : bool
        Estimate the neighbours' velocities (``cbf.neighbor_model = "estimated"``).
    """

    def __init__(
        self, tracking: TrackingParams, v_max: float, omega_max: float, dt: float, *, estimated: bool
    ) -> None:
        self.params = tracking
        self.v_max, self.dt = float(v_max), float(dt)
        self.tracker = Tracker(tracking, v_max, omega_max, dt)
        self.estimator = (
            VelocityEstimator(v_max, tracking.velocity_window, tracking.accel_max, tracking.velocity_floor)
            if estimated
            else None
        )

    def step(self, det, choose=None) -> tuple[list[NeighborInput], list[tuple[int, float, float, float]]]:
        """The inputs of one detections message.

        Parameters
        ----------
        det : Detections
            ``captured`` / ``proximity_captured`` (when the message has them) give the frames' ticks.
        choose : callable, optional
            Given the inputs with positions and radii only, returns those that enter the QP (the selection
            does not depend on velocities): only they are estimated and returned. None: all of them.

        Returns
        -------
        (neighbors, proximity)
            The FOV neighbours' inputs, by id; the proximity drones as ``(id, x, y, r)``.
        """
        tick, t = det.tick, det.t
        captured = getattr(det, "captured", None)
        before = dict(self.tracker.tracks)
        entries = self.tracker.update(tick, det.pose, det.neighbors, captured)
        est = self.estimator
        if est is not None:
            for j, tr in self.tracker.tracks.items():
                old = before.get(j)
                if old is None or old.captured != tr.captured:  # a new frame of j
                    est.add(j, t - (tick - tr.captured) * self.dt, tr.world, tr.eps)
            for j in before.keys() - self.tracker.tracks.keys():
                est.forget(j)
        positions = [NeighborInput(j, x, y, r) for j, x, y, r, _, _ in entries]
        if choose is not None:
            positions = list(choose(positions))
        if est is None:
            return positions, self._proximity(det)
        theta = det.pose[2]
        inputs = []
        for n in positions:
            j, x, y, r = n.id, n.x, n.y, n.r
            v = est.estimate(j, t)
            if v.samples == 0:
                inputs.append(NeighborInput(j, x, y, r))
            else:
                bvx, bvy = vector_world_to_body(theta, (v.vx, v.vy))
                inputs.append(NeighborInput(j, x, y, r, bvx, bvy, v.e))
        return inputs, self._proximity(det)

    def _proximity(self, det) -> list[tuple[int, float, float, float]]:
        """The proximity drones with their discs: with tracking on, a late frame placed by the own pose at its
        capture (as a track is) and its disc ``eps + v_max age``; else as measured, r = 0."""
        p = self.params
        if not p.enabled:
            return [(int(j), float(x), float(y), 0.0) for j, x, y in det.proximity]
        frame = getattr(det, "proximity_captured", None)
        age = 0.0 if frame is None else (det.tick - frame) * self.dt
        cap_pose, gap = (None, 0) if not age else self.tracker.capture_pose(frame)
        out = []
        for j, x, y in det.proximity:
            x, y = float(x), float(y)
            rho = (x * x + y * y) ** 0.5
            r = measurement_error_bound(rho, p.epsilon0, p.epsilon1) + self.v_max * age
            if cap_pose is not None:
                r += self.tracker.unknown_pose_margin(gap, rho)
                x, y = world_to_body(det.pose, body_to_world(cap_pose, (x, y)))
            out.append((int(j), x, y, r))
        return out

    @staticmethod
    def plain(neighbors: Sequence[NeighborInput]) -> list[tuple[int, float, float]]:
        """``(id, x, y)`` of the inputs (what the task controller sees of its neighbours)."""
        return [(n.id, n.x, n.y) for n in neighbors]
