"""Neighbour tracks: a neighbour the camera misses stays in the QP for a while, in a growing disc.

Tracks are kept in the **world frame**. A detection is a body-frame position measured in the camera frame
taken at tick ``captured``; it is placed in the world with the drone's own odometry *at that tick*
(``pose`` of the detections message that tick, kept in a short history), and then stays put: between
frames and while the neighbour is missed, only the drone moves, and the track is expressed in the body
frame of the current ``pose`` each tick. Why the world frame rather than body-frame positions propagated
by the own motion: the odometry is given in the world frame, so a world-frame track of a static
neighbour is exactly static whatever the drone does (propagating in the body frame integrates the own
velocity and rotation, tick by tick, and accumulates their round-off and the zero-order-hold error of
the commanded against the flown motion); and a late frame (sensor latency) is placed exactly with the
pose at its capture, a dictionary look-up.

The uncertainty radius of a track at tick k, last measured in a frame captured at tick c::

    r = eps(rho_m) + v_max (k - c) dt        eps(rho_m) = (epsilon0 + epsilon1 rho_m) / (1 - epsilon1)

``v_max (k - c) dt``: the neighbour moved at most ``v_max`` since its frame was taken (its age, which
includes the sensor's latency: a fresh detection of a late frame is as old as the frame).
``eps``: the measurement-robust margin. The error bound is ``epsilon0 + epsilon1 rho`` in the *true*
range rho; with the measured range ``rho_m`` and ``rho <= rho_m + err``, ``err <= epsilon0 + epsilon1
(rho_m + err)``, which gives ``eps(rho_m)`` above (``epsilon1 < 1``). With ``epsilon0 = epsilon1 = 0``
and no latency a fresh detection has ``r = 0`` and its rows are the paper's.

A neighbour enters the QP when it is in this tick's detections (whatever its age), or when its last frame
is at most ``timeout`` s old; past that it is dropped, as without tracks. With tracking off
(``enabled = false``) only this tick's detections enter, with ``r = 0`` (the paper), and the tracker
only keeps what the estimator needs.

If the pose at the capture tick is unknown (a frame older than the first message, or than the history)
the oldest known pose places it, and the radius grows by what the own motion can have done in between:
``v_max gap + rho_m min(omega_max gap, pi)`` (translation, and the chord of a rotation at range rho_m).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from swarm_runtime.control.frames import body_to_world, world_to_body
from swarm_runtime.errors import ParameterError

__all__ = ["Track", "Tracker", "TrackingParams", "measurement_error_bound"]


@dataclass(frozen=True)
class TrackingParams:
    """The ``[tracking]`` table of a scenario (absent: off, the paper).

    Parameters
    ----------
    enabled : bool
        Keep missed neighbours in the QP as tracks, and enlarge every disc by the measurement bound.
    timeout : float
        A neighbour not seen for longer than this (s, age of its last frame) is dropped.
    epsilon0, epsilon1 : float
        The measurement error bound ``epsilon0 + epsilon1 * range`` (m, and a fraction < 1 of the range).
    velocity_window : float
        The estimator's fit window, s (:mod:`swarm_runtime.control.estimator`).
    accel_max : float
        The neighbour acceleration the estimator's bound assumes, m/s^2.
    velocity_floor : float
        The smallest error bound the estimator reports, m/s.
    """

    enabled: bool = False
    timeout: float = 1.0
    epsilon0: float = 0.0
    epsilon1: float = 0.0
    velocity_window: float = 0.5
    accel_max: float = 0.1
    velocity_floor: float = 0.005

    def __post_init__(self) -> None:
        if not isinstance(self.enabled, bool):
            raise ParameterError(f"enabled must be true or false, got {self.enabled!r}")
        for name in ("timeout", "epsilon0", "accel_max", "velocity_floor"):
            value = getattr(self, name)
            if isinstance(value, bool) or not (isinstance(value, int | float) and math.isfinite(value)):
                raise ParameterError(f"{name} must be a finite number >= 0, got {value!r}")
            if value < 0:
                raise ParameterError(f"{name} must be a finite number >= 0, got {value!r}")
        e1 = self.epsilon1
        if isinstance(e1, bool) or not (isinstance(e1, int | float) and 0.0 <= e1 < 1.0):
            raise ParameterError(f"epsilon1 must be a number in [0, 1), got {e1!r}")
        w = self.velocity_window
        if isinstance(w, bool) or not (isinstance(w, int | float) and math.isfinite(w) and w > 0):
            raise ParameterError(f"velocity_window must be a finite number > 0, got {w!r}")


def measurement_error_bound(measured_range: float, epsilon0: float, epsilon1: float) -> float:
    """``eps(rho_m) = (epsilon0 + epsilon1 rho_m) / (1 - epsilon1)``: the position error bound of a
    detection at measured range ``rho_m``, from ``err <= epsilon0 + epsilon1 * true range`` (module text)."""
    if not (epsilon0 or epsilon1):
        return 0.0
    return (epsilon0 + epsilon1 * measured_range) / (1.0 - epsilon1)


@dataclass(frozen=True)
class Track:
    """One neighbour's track.

    Attributes
    ----------
    id : int
    world : (x, y)
        Its last measured position, world frame, m.
    captured : int
        The tick of the frame it was measured in.
    eps : float
        That measurement's error bound (plus the own-motion margin of an unknown capture pose), m.
    seen : int
        The tick of the last detections message that listed it.
    """

    id: int
    world: tuple[float, float]
    captured: int
    eps: float
    seen: int


class Tracker:
    """World-frame tracks of the neighbours one sensor reports (see the module text).

    Parameters
    ----------
    params : TrackingParams
    v_max : float
        The neighbours' (and the own) speed bound, m/s.
    omega_max : float
        The own yaw-rate bound, rad/s (only for a frame whose capture pose is unknown).
    dt : float
        The tick length, s.
    """

    def __init__(self, params: TrackingParams, v_max: float, omega_max: float, dt: float) -> None:
        self.params = params
        self.v_max, self.omega_max, self.dt = float(v_max), float(omega_max), float(dt)
        self.tracks: dict[int, Track] = {}
        self._poses: dict[int, tuple[float, float, float]] = {}
        # Ticks of pose history kept: the oldest frame a track can still come from, and a margin for latency.
        self._horizon = max(int(math.ceil(params.timeout / self.dt)), 0) + 64

    def capture_pose(self, captured: int) -> tuple[tuple[float, float, float], int]:
        """The own pose at tick ``captured`` and the gap (ticks) to the nearest known one (0: exact)."""
        pose = self._poses.get(captured)
        if pose is not None:
            return pose, 0
        ticks = [t for t in self._poses if t >= captured]
        nearest = min(ticks) if ticks else max(self._poses)
        return self._poses[nearest], abs(nearest - captured)

    def unknown_pose_margin(self, gap: int, rho: float) -> float:
        """What the own motion can have moved a point at range ``rho`` in ``gap`` ticks (0 for 0 ticks):
        ``v_max gap dt + rho min(omega_max gap dt, pi)``."""
        if not gap:
            return 0.0
        gap_s = gap * self.dt
        return self.v_max * gap_s + rho * min(self.omega_max * gap_s, math.pi)

    def update(
        self,
        tick: int,
        pose: Sequence[float],
        neighbors: Sequence[tuple[int, float, float]],
        captured: int | None = None,
    ) -> list[tuple[int, float, float, float, int, bool]]:
        """Take one detections message; return what enters the QP, by id.

        Parameters
        ----------
        tick : int
            The message's tick.
        pose : (x, y, theta)
            The own odometry at ``tick``, world frame.
        neighbors : sequence of (id, x, y)
            The detected neighbours, body frame of the pose at ``captured``.
        captured : int, optional
            The tick of the frame (None: this tick).

        Returns
        -------
        list of (id, x, y, r, captured, fresh)
            Body-frame position (current pose), uncertainty radius, the tick of its frame, and whether it
            is in this message; sorted by id.
        """
        p = self.params
        pose = (float(pose[0]), float(pose[1]), float(pose[2]))
        self._poses[tick] = pose
        oldest = tick - self._horizon
        if len(self._poses) > self._horizon + 8:
            for old in [t for t in self._poses if t < oldest]:
                del self._poses[old]
        frame = tick if captured is None else int(captured)
        cap_pose, gap = self.capture_pose(frame)
        listed: dict[int, tuple[float, float]] = {}
        for item in neighbors:
            j, bx, by = int(item[0]), float(item[1]), float(item[2])
            listed[j] = (bx, by)
            known = self.tracks.get(j)
            if known is not None and known.captured == frame:  # a repeated frame: nothing new
                self.tracks[j] = Track(j, known.world, known.captured, known.eps, tick)
                continue
            rho = math.hypot(bx, by)
            eps = measurement_error_bound(rho, p.epsilon0, p.epsilon1) if p.enabled else 0.0
            eps += self.unknown_pose_margin(gap, rho)
            self.tracks[j] = Track(j, body_to_world(cap_pose, (bx, by)), frame, eps, tick)
        out = []
        for j in sorted(self.tracks):
            tr = self.tracks[j]
            fresh = j in listed
            age = (tick - tr.captured) * self.dt
            if not fresh and (not p.enabled or age > p.timeout):
                if age > max(p.timeout, p.velocity_window):
                    del self.tracks[j]
                continue
            if fresh and (tr.captured == tick or not p.enabled):
                # This tick's frame (or tracking off: the detection as measured, the paper): as given.
                bx, by = listed[j]
            else:
                bx, by = world_to_body(pose, tr.world)
            r = tr.eps + self.v_max * age if p.enabled else 0.0
            out.append((j, bx, by, r, tr.captured, fresh))
        return out
