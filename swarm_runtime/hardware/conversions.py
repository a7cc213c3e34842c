"""Every frame conversion of the hardware wing, once.

The project's frames (DESIGN.md): the room frame has x, y on the floor and z up, yaw ``theta``
counter-clockwise from the room's x axis; the body frame has x forward, y left and ``omega``
counter-clockwise. Each vendor frame enters or leaves through one function here:

- motion capture: a rigid body's quaternion -> planar yaw (:func:`quaternion_yaw`); the mocap frame ->
  the room (:class:`RoomTransform`, :func:`mocap_to_room`), with an optional y-up axis convention.
- MAVLink (NED: x north, y east, z down, yaw clockwise seen from above): :func:`ned_to_room` /
  :func:`room_to_ned` through each vehicle's local-origin placement (:class:`NedOrigin`), and the body
  command to ``MAV_FRAME_BODY_NED`` (:func:`body_to_mavlink_body_ned`); a room pose (mocap) into a vehicle's
  estimator as NED position and FRD-body-in-NED orientation (:func:`room_pose_to_ned`,
  :func:`quaternion_to_euler`).
- Crazyflie: the body command to a hover setpoint (:func:`body_to_crazyflie_hover`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from swarm_runtime.control.frames import wrap_angle

__all__ = [
    "AXES",
    "body_ned_to_local_ned",
    "NedOrigin",
    "RoomTransform",
    "body_to_crazyflie_hover",
    "body_to_mavlink_body_ned",
    "mocap_rotation_to_room",
    "mocap_to_room",
    "ned_to_room",
    "quaternion_multiply",
    "quaternion_to_euler",
    "quaternion_yaw",
    "room_orientation_to_ned",
    "room_pose_to_ned",
    "room_to_ned",
    "room_velocity_to_ned",
    "yaw_quaternion",
]

#: Axis conventions of a motion-capture frame: ``z-up`` (Vicon, Qualisys, OptiTrack set to z up) or
#: ``y-up`` (OptiTrack Motive's default: x, y up, z; turned into z-up by +90 deg about x).
AXES = ("z-up", "y-up")

Quaternion = tuple[float, float, float, float]  # (w, x, y, z)

# +90 deg about x: (x, y, z)_y-up -> (x, -z, y)_z-up, so the y-up vertical becomes z.
_Y_UP_TO_Z_UP: Quaternion = (math.sqrt(0.5), math.sqrt(0.5), 0.0, 0.0)


def quaternion_multiply(a: Quaternion, b: Quaternion) -> Quaternion:
    """The Hamilton product ``a * b`` of two ``(w, x, y, z)`` quaternions (``b`` applied first)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def quaternion_yaw(w: float, x: float, y: float, z: float) -> float:
    """The planar yaw of a z-up orientation quaternion: the heading of its body x axis projected on the
    floor, counter-clockwise from the frame's x axis, in (-pi, pi].

    ``atan2(2 (w z + x y), 1 - 2 (y^2 + z^2))``: the z-y-x (yaw-pitch-roll) Euler yaw. The quaternion need
    not be normalised (both arguments scale alike).
    """
    return wrap_angle(math.atan2(2.0 * (w * z + x * y), w * w + x * x - y * y - z * z))


def yaw_quaternion(yaw: float) -> Quaternion:
    """The ``(w, x, y, z)`` quaternion of a pure rotation by ``yaw`` about z."""
    return (math.cos(yaw / 2.0), 0.0, 0.0, math.sin(yaw / 2.0))


@dataclass(frozen=True)
class RoomTransform:
    """Where the motion-capture frame sits in the room: ``p_room = Rz(yaw) A p_mocap + translation``.

    ``A`` is the axis convention (identity for ``z-up``; +90 deg about x for ``y-up``).

    Attributes
    ----------
    yaw : float
        Rotation of the (z-up) mocap frame about the vertical, rad counter-clockwise: the room angle of the
        mocap x axis.
    translation : tuple of 3 floats
        The room position of the mocap origin, m.
    axes : str
        ``"z-up"`` or ``"y-up"``.
    """

    yaw: float = 0.0
    translation: tuple[float, float, float] = (0.0, 0.0, 0.0)
    axes: str = "z-up"


def mocap_rotation_to_room(transform: RoomTransform, rotation: Quaternion) -> Quaternion:
    """A rigid body's mocap orientation ``(w, x, y, z)`` as a room-frame (z-up) orientation: ``Rz(yaw) A q``."""
    q = quaternion_multiply(_Y_UP_TO_Z_UP, rotation) if transform.axes == "y-up" else tuple(rotation)
    return quaternion_multiply(yaw_quaternion(transform.yaw), q)  # type: ignore[arg-type]


def mocap_to_room(
    transform: RoomTransform,
    position: tuple[float, float, float],
    rotation: Quaternion,
) -> tuple[float, float, float, float]:
    """A rigid body's mocap pose as a room pose.

    Parameters
    ----------
    transform : RoomTransform
    position : (x, y, z)
        In the mocap frame, m.
    rotation : (w, x, y, z)
        The body's orientation in the mocap frame (its x axis is the drone's forward).

    Returns
    -------
    (x, y, theta, z)
        Room position (m), planar yaw (rad, counter-clockwise, in (-pi, pi]) and height (m).
    """
    px, py, pz = position
    if transform.axes == "y-up":
        px, py, pz = px, -pz, py
    c, s = math.cos(transform.yaw), math.sin(transform.yaw)
    tx, ty, tz = transform.translation
    theta = quaternion_yaw(*mocap_rotation_to_room(transform, rotation))
    return (c * px - s * py + tx, s * px + c * py + ty, theta, pz + tz)


@dataclass(frozen=True)
class NedOrigin:
    """Where a MAVLink vehicle's local NED origin sits in the room.

    Attributes
    ----------
    x, y : float
        Room position of the NED origin, m.
    north : float
        Room angle of north (the NED x axis), rad counter-clockwise from the room's x axis. With ``0``
        north is along room x and east along room -y.
    """

    x: float = 0.0
    y: float = 0.0
    north: float = 0.0


def ned_to_room(origin: NedOrigin, north: float, east: float, down: float, yaw_ned: float) -> tuple:
    """A NED pose (m, m, m, yaw rad clockwise from north) as a room pose ``(x, y, theta, z)``.

    With north along room x: room x = north, room y = -east, z = -down, theta = -yaw_ned; then rotated by
    ``origin.north`` and shifted to ``(origin.x, origin.y)``.
    """
    fx, fy = north, -east  # the z-up frame at the origin, x along north
    c, s = math.cos(origin.north), math.sin(origin.north)
    return (
        origin.x + c * fx - s * fy,
        origin.y + s * fx + c * fy,
        wrap_angle(origin.north - yaw_ned),
        -down,
    )


def room_to_ned(origin: NedOrigin, x: float, y: float, theta: float, z: float = 0.0) -> tuple:
    """The inverse of :func:`ned_to_room`: a room pose as ``(north, east, down, yaw_ned)``."""
    dx, dy = x - origin.x, y - origin.y
    c, s = math.cos(origin.north), math.sin(origin.north)
    fx, fy = c * dx + s * dy, -s * dx + c * dy
    return (fx, -fy, -z, wrap_angle(origin.north - theta))


def room_velocity_to_ned(origin: NedOrigin, vx: float, vy: float) -> tuple[float, float]:
    """A room-frame planar velocity as NED ``(v_north, v_east)`` of the vehicle placed by ``origin``."""
    c, s = math.cos(origin.north), math.sin(origin.north)
    return (c * vx + s * vy, -(-s * vx + c * vy))


def body_to_mavlink_body_ned(vx: float, vy: float, omega: float) -> tuple[float, float, float]:
    """The project's body command as a ``MAV_FRAME_BODY_NED`` (8) velocity + yaw rate.

    BODY_NED is x forward, y right, z down, yaw rate clockwise seen from above (PX4 and ArduPilot both
    rotate its velocity by the current heading only). From x forward / y left / omega counter-clockwise:
    ``(vx, -vy, -omega)``.

    Returns
    -------
    (vx_forward, vy_right, yaw_rate_clockwise)
        m/s, m/s, rad/s.
    """
    return (vx, -vy, -omega)


def body_ned_to_local_ned(yaw_ned: float, forward: float, right: float) -> tuple[float, float]:
    """A BODY_NED planar velocity (forward, right) as LOCAL_NED (north, east), for a heading ``yaw_ned``
    (rad clockwise from north): the yaw-only rotation ArduPilot applies to frame 8 (PX4 applies the full
    attitude)."""
    c, s = math.cos(yaw_ned), math.sin(yaw_ned)
    return (c * forward - s * right, s * forward + c * right)


def body_to_crazyflie_hover(vx: float, vy: float, omega: float) -> tuple[float, float, float]:
    """The project's body command as a Crazyflie hover setpoint's ``(vx, vy, yawrate)``.

    The sign of the yaw rate, read from the sources (December 2026):

    - cflib 0.1.34 ``Commander.send_hover_setpoint(vx, vy, yawrate, zdistance)``: "vx, vy in m/s [body
      frame], yawrate in degrees/s". For a firmware of CRTP protocol version >= 9 it packs
      ``TYPE_HOVER`` (10) with ``yawrate`` unchanged; for an older one ``TYPE_HOVER_LEGACY`` (5) with
      ``-yawrate``.
    - crazyflie-firmware ``crtp_commander_generic.c``: ``hoverDecoder`` (type 10) sets
      ``setpoint->attitudeRate.yaw = values->yawrate``; ``legacyHoverDecoder`` (type 5) sets
      ``= -values->yawrate``. So cflib's double negation cancels out on old firmware: either way the
      firmware gets ``attitudeRate.yaw = +yawrate``, which ``controller_pid.c`` integrates into the
      desired yaw (``attitudeDesired.yaw += attitudeRate.yaw * dt``), and the firmware's yaw is
      counter-clockwise positive (z up). cflib's own ``MotionCommander.start_turn_left(rate)`` sends
      ``+rate``: positive is a left (counter-clockwise) turn.
    - Crazyswarm2 negates the yaw rate in its backends, matching the legacy decoder's negation; with the
      installed cflib and a current firmware that would turn the drone the wrong way.

    The sign chosen: **yawrate = +degrees(omega)** (counter-clockwise positive, as the project's omega);
    vx, vy pass unchanged (both body frames are x forward, y left).

    Returns
    -------
    (vx, vy, yawrate_deg)
        m/s, m/s, deg/s counter-clockwise.
    """
    return (vx, vy, math.degrees(omega))


def room_orientation_to_ned(origin: NedOrigin, q_room: Quaternion) -> Quaternion:
    """A body's room-frame orientation (FLU body, z-up room) as an FRD body in the vehicle's NED frame.

    ``q_ned = q(NED <- room) * q_room * q(FLU <- FRD)``: the room -> NED rotation is a half turn about the
    horizontal axis half-way between room x and north (``(0, cos(n/2), sin(n/2), 0)`` for north at room
    angle ``n``), FRD -> FLU a half turn about the forward axis (``(0, 1, 0, 0)``). Returned with ``w >= 0``.
    """
    n = origin.north
    q = quaternion_multiply((0.0, math.cos(n / 2.0), math.sin(n / 2.0), 0.0), q_room)
    q = quaternion_multiply(q, (0.0, 1.0, 0.0, 0.0))
    norm = math.sqrt(sum(c * c for c in q))
    sign = 1.0 if q[0] >= 0.0 else -1.0
    return tuple(sign * c / norm for c in q)  # type: ignore[return-value]


def room_pose_to_ned(
    origin: NedOrigin,
    x: float,
    y: float,
    z: float,
    theta: float,
    orientation: Quaternion | None = None,
) -> tuple[tuple[float, float, float], Quaternion]:
    """A room pose (motion capture) as what a PX4 estimator takes (ODOMETRY / VISION_POSITION_ESTIMATE):
    NED position ``(north, east, down)`` and the FRD body's orientation in NED ``(w, x, y, z)``.

    ``orientation`` is the full room-frame orientation when the source measures it; without it the body
    is taken as level with yaw ``theta``.
    """
    north, east, down, _ = room_to_ned(origin, x, y, theta, z)
    q_room = orientation if orientation is not None else yaw_quaternion(theta)
    return (north, east, down), room_orientation_to_ned(origin, q_room)


def quaternion_to_euler(q: Quaternion) -> tuple[float, float, float]:
    """``(roll, pitch, yaw)`` (z-y-x Euler, rad) of a ``(w, x, y, z)`` quaternion (VISION_POSITION_ESTIMATE's
    angles: for an FRD body in NED, roll right-wing-down, pitch nose-up, yaw clockwise from north)."""
    w, x, y, z = q
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw
