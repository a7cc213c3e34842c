"""SE(2) frames: world <-> body transforms and the exact integration of eq. (2).

A pose is ``(x, y, theta)`` in the world frame; the body frame has x forward and y to the left.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

Pose = tuple[float, float, float]


def wrap_angle(theta: float) -> float:
    """Wrap an angle to (-pi, pi]."""
    wrapped = math.remainder(theta, 2.0 * math.pi)
    return math.pi if wrapped == -math.pi else wrapped


def rotation(theta: float) -> np.ndarray:
    """The rotation matrix ``wR_i`` of a body with yaw ``theta``: ``w_x = wR_i @ i_x``."""
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s], [s, c]])


def world_to_body(pose: Sequence[float], point_world: Sequence[float]) -> tuple[float, float]:
    """Express a world point in the body frame of ``pose``: ``i_p = wR_i^T (w_p - w_p_i)``."""
    x, y, theta = pose
    dx, dy = point_world[0] - x, point_world[1] - y
    c, s = math.cos(theta), math.sin(theta)
    return (c * dx + s * dy, -s * dx + c * dy)


def body_to_world(pose: Sequence[float], point_body: Sequence[float]) -> tuple[float, float]:
    """Express a body-frame point of ``pose`` in the world frame: ``w_p = w_p_i + wR_i i_p``."""
    x, y, theta = pose
    c, s = math.cos(theta), math.sin(theta)
    bx, by = point_body
    return (x + c * bx - s * by, y + s * bx + c * by)


def points_world_to_body(pose: Sequence[float], points_world: np.ndarray) -> np.ndarray:
    """Vectorised :func:`world_to_body` for an ``(n, 2)`` array."""
    x, y, theta = pose
    c, s = math.cos(theta), math.sin(theta)
    d = np.asarray(points_world, dtype=float).reshape(-1, 2) - (x, y)
    return np.column_stack((c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]))


def points_body_to_world(pose: Sequence[float], points_body: np.ndarray) -> np.ndarray:
    """Vectorised :func:`body_to_world` for an ``(n, 2)`` array."""
    x, y, theta = pose
    c, s = math.cos(theta), math.sin(theta)
    b = np.asarray(points_body, dtype=float).reshape(-1, 2)
    return np.column_stack((x + c * b[:, 0] - s * b[:, 1], y + s * b[:, 0] + c * b[:, 1]))


def vector_world_to_body(theta: float, v_world: Sequence[float]) -> tuple[float, float]:
    """Rotate a world-frame vector into the body frame of yaw ``theta`` (no translation)."""
    c, s = math.cos(theta), math.sin(theta)
    return (c * v_world[0] + s * v_world[1], -s * v_world[0] + c * v_world[1])


def vector_body_to_world(theta: float, v_body: Sequence[float]) -> tuple[float, float]:
    """Rotate a body-frame vector of yaw ``theta`` into the world frame."""
    c, s = math.cos(theta), math.sin(theta)
    return (c * v_body[0] - s * v_body[1], s * v_body[0] + c * v_body[1])


def integrate_body_velocity(pose: Sequence[float], u: Sequence[float], dt: float) -> Pose:
    """Integrate eq. (2), ``w_chi_dot = wR_i i_u``, exactly over ``dt`` for a constant body velocity.

    The body twist ``(vx, vy, omega)`` held for ``dt`` moves the pose along the SE(2) exponential:
    with ``phi = omega dt`` the body-frame displacement is ``V(phi) (vx, vy) dt`` where
    ``V = [[sin(phi)/phi, -(1-cos(phi))/phi], [(1-cos(phi))/phi, sin(phi)/phi]]``; for small ``phi``
    Taylor series keep it exact to machine precision (no Euler step).

    Parameters
    ----------
    pose : (x, y, theta)
        World pose at the start of the step.
    u : (vx, vy, omega)
        Body-frame linear velocity (m/s) and yaw rate (rad/s).
    dt : float
        Step length, s.

    Returns
    -------
    tuple
        The world pose after ``dt``, theta wrapped to (-pi, pi].
    """
    x, y, theta = map(float, pose)
    vx, vy, omega = map(float, u)
    phi = omega * dt
    if abs(phi) < 1e-4:
        phi2 = phi * phi
        a = 1.0 - phi2 / 6.0 + phi2 * phi2 / 120.0  # sin(phi)/phi
        b = phi / 2.0 - phi * phi2 / 24.0 + phi * phi2 * phi2 / 720.0  # (1 - cos(phi))/phi
    else:
        a = math.sin(phi) / phi
        b = (1.0 - math.cos(phi)) / phi
    dx_body = (a * vx - b * vy) * dt
    dy_body = (b * vx + a * vy) * dt
    c, s = math.cos(theta), math.sin(theta)
    return (x + c * dx_body - s * dy_body, y + s * dx_body + c * dy_body, wrap_angle(theta + phi))


def in_fov(point_body: Sequence[float], beta_rad: float, detection_range: float) -> bool:
    """True iff a body-frame point lies in the sector of angle ``beta`` about +x, within ``detection_range``.

    The boundary is inclusive: ``|atan2(y, x)| <= beta / 2`` and ``||p|| <= detection_range``.
    """
    bx, by = point_body
    dist = math.hypot(bx, by)
    if dist > detection_range or dist == 0.0:
        return False
    return abs(math.atan2(by, bx)) <= beta_rad / 2.0
