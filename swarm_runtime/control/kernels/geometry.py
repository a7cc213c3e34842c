"""The world's per-tick geometry as compiled kernels: every pair's sensing and every drone's step.

:func:`sense_pairs` is the pair loop of :meth:`world_server.model.WorldModel.all_sensed` (each drone's camera
sector and proximity disc over every other drone) and :func:`integrate_poses` is
:meth:`~world_server.model.WorldModel.step` with the kinematic plant
(:func:`swarm_runtime.control.frames.integrate_body_velocity` for every drone, eq. 2). Both keep the Python's
IEEE operations in its order, with the C library's ``sin`` / ``cos`` / ``atan2`` (the interpreter's, see
``docs/explanation/compiled-kernels.md``), so their outputs are the Python's bit for bit.

Two functions are not the interpreter's and are handled so that nothing depends on them:

- ``hypot``: CPython's ``math.hypot`` has its own algorithm and differs from libm's (numba's) by an ulp now
  and then. A distance only decides a range test (``dist > reach``, ``dist <= reach``) here; where libm's
  distance lies within :data:`RANGE_BAND` (relative) of the range, the kernel does not decide and reports
  it, and the caller takes the Python path for that tick. Elsewhere the two hypots, each within an ulp of
  the true distance, are on the same side of the range.
- ``math.remainder`` (``frames.wrap_angle``): numba has none; :func:`_remainder` is CPython's
  ``m_remainder`` for finite arguments (the IEEE remainder is exact, so any correct algorithm gives the
  same bits; this one is CPython's, step for step). A non-finite angle is reported, not wrapped: the
  caller takes the Python path, which raises where it raises.
"""

from __future__ import annotations

import math

import numpy as np

from swarm_runtime.control.kernels import njit

#: Relative band about a sensor's range inside which :func:`sense_pairs` leaves the range test to the
#: interpreter's ``math.hypot`` (the two hypots differ by an ulp, 1e-16 relative; the band is far wider).
RANGE_BAND = 1e-12

_TWO_PI = 2.0 * math.pi


@njit
def sense_pairs(
    poses: np.ndarray,
    ids: np.ndarray,
    half_beta: float,
    reach: float,
    reach_p: float,
    band: float,
    out: np.ndarray,
    start: np.ndarray,
) -> bool:
    """Every drone's camera detections and proximity contacts, ``(j, bx, by)`` in its body frame, written
    into ``out`` and ``start`` (preallocated by the caller: returning arrays costs more than the loop).

    Parameters
    ----------
    poses : (n, 3) array
        ``(x, y, theta)`` of each drone, rows in increasing id order.
    ids : (n,) array
        The drones' ids (floats holding integers exactly), increasing.
    half_beta, reach : float
        Half the FOV angle, rad, and the detection range, m (``WorldModel.all_sensed``).
    reach_p : float
        The proximity range, m; <= 0: no proximity sensor (no contacts).
    band : float
        :data:`RANGE_BAND`.
    out : (3, 2 n (n - 1)) array
        Written: columns ``(j, bx, by)``, the detections of drone 0, 1, ... then its contacts, each drone's
        in increasing id order.
    start : (2 n + 1,) int64 array
        Written: drone ``r``'s detections are columns ``start[r]:start[r + 1]`` of ``out``, its contacts
        ``start[n + r]:start[n + r + 1]``.

    Returns
    -------
    bool
        False when a pose is not finite or a distance lies within ``band`` of a range: the caller then
        takes the Python path (``out`` is incomplete).
    """
    n = poses.shape[0]
    for r in range(n):
        for v in range(3):
            if not math.isfinite(poses[r, v]):
                return False
    lo, hi = reach * (1.0 - band), reach * (1.0 + band)
    m = 0
    start[0] = 0
    for r in range(n):  # the camera: not (dist > reach or dist == 0.0) and |atan2(by, bx)| <= half_beta
        x, y, theta = poses[r, 0], poses[r, 1], poses[r, 2]
        c, s = math.cos(theta), math.sin(theta)
        for k in range(n):
            if k == r:
                continue
            dx, dy = poses[k, 0] - x, poses[k, 1] - y
            bx, by = c * dx + s * dy, -s * dx + c * dy
            if bx == 0.0 and by == 0.0:
                continue
            dist = math.hypot(bx, by)
            if lo <= dist <= hi:
                return False
            if dist < lo and abs(math.atan2(by, bx)) <= half_beta:
                out[0, m], out[1, m], out[2, m] = ids[k], bx, by
                m += 1
        start[r + 1] = m
    lo, hi = reach_p * (1.0 - band), reach_p * (1.0 + band)
    for r in range(n):  # the proximity sensor: 0.0 < hypot(dx, dy) <= reach_p
        if reach_p > 0.0:
            x, y, theta = poses[r, 0], poses[r, 1], poses[r, 2]
            c, s = math.cos(theta), math.sin(theta)
            for k in range(n):
                if k == r:
                    continue
                dx, dy = poses[k, 0] - x, poses[k, 1] - y
                if dx == 0.0 and dy == 0.0:
                    continue
                dist = math.hypot(dx, dy)
                if lo <= dist <= hi:
                    return False
                if dist < lo:
                    out[0, m], out[1, m], out[2, m] = ids[k], c * dx + s * dy, -s * dx + c * dy
                    m += 1
        start[n + r + 1] = m
    return True


@njit
def _remainder(x: float, y: float) -> float:
    """CPython's ``math.remainder`` (``m_remainder``) for finite ``x`` and finite, nonzero ``y``."""
    absx, absy = abs(x), abs(y)
    m = np.fmod(absx, absy)
    c = absy - m
    if m < c:
        r = m
    elif m > c:
        r = -c
    else:  # halfway: the even multiple (every step exact)
        r = m - 2.0 * np.fmod(0.5 * (absx - m), absy)
    return math.copysign(1.0, x) * r


@njit
def integrate_poses(poses: np.ndarray, commands: np.ndarray, dt: float, new: np.ndarray) -> bool:
    """:func:`swarm_runtime.control.frames.integrate_body_velocity` of every row: ``poses`` (n, 3) held at
    the body commands ``commands`` (n, 3) for ``dt`` (eq. 2, exact), the same operations in the same order,
    ``wrap_angle`` included; the poses after ``dt`` written into ``new`` (n, 3).

    Returns
    -------
    bool
        False when a command or a new pose is not finite (the caller then takes the Python path, which keeps such a
        drone where it was, or raises where ``math.remainder`` raises; ``new`` is incomplete).
    """
    n = poses.shape[0]
    for r in range(n):
        x, y, theta = poses[r, 0], poses[r, 1], poses[r, 2]
        vx, vy, omega = commands[r, 0], commands[r, 1], commands[r, 2]
        if not (math.isfinite(vx) and math.isfinite(vy) and math.isfinite(omega)):
            return False  # (the interpreter's sin / cos raise for inf, libm's give nan)
        phi = omega * dt
        if abs(phi) < 1e-4:
            phi2 = phi * phi
            a = 1.0 - phi2 / 6.0 + phi2 * phi2 / 120.0
            b = phi / 2.0 - phi * phi2 / 24.0 + phi * phi2 * phi2 / 720.0
        else:
            a = math.sin(phi) / phi
            b = (1.0 - math.cos(phi)) / phi
        dx_body = (a * vx - b * vy) * dt
        dy_body = (b * vx + a * vy) * dt
        c, s = math.cos(theta), math.sin(theta)
        nx = x + c * dx_body - s * dy_body
        ny = y + s * dx_body + c * dy_body
        angle = theta + phi
        if not (math.isfinite(nx) and math.isfinite(ny) and math.isfinite(angle)):
            return False
        wrapped = _remainder(angle, _TWO_PI)
        if wrapped == -math.pi:
            wrapped = math.pi
        new[r, 0], new[r, 1], new[r, 2] = nx, ny, wrapped
    return True
