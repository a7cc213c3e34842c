"""Each frame conversion of the hardware wing, each sign."""

from __future__ import annotations

import math

import pytest

from swarm_runtime.hardware.conversions import (
    NedOrigin,
    RoomTransform,
    body_ned_to_local_ned,
    body_to_crazyflie_hover,
    body_to_mavlink_body_ned,
    mocap_to_room,
    ned_to_room,
    quaternion_to_euler,
    quaternion_yaw,
    room_orientation_to_ned,
    room_pose_to_ned,
    room_to_ned,
    room_velocity_to_ned,
    yaw_quaternion,
)


@pytest.mark.parametrize("yaw", [0.0, 0.3, 1.5, -2.0, math.pi - 0.01])
def test_quaternion_yaw_of_a_pure_yaw(yaw: float) -> None:
    assert quaternion_yaw(*yaw_quaternion(yaw)) == pytest.approx(yaw, abs=1e-12)


def test_quaternion_yaw_is_counter_clockwise_and_ignores_small_tilt() -> None:
    # +90 deg about z: the body x axis points along +y: yaw +pi/2 (counter-clockwise).
    s = math.sqrt(0.5)
    assert quaternion_yaw(s, 0.0, 0.0, s) == pytest.approx(math.pi / 2)
    # A 10 deg roll on top of a 30 deg yaw leaves the planar yaw at 30 deg.
    w, x, y, z = yaw_quaternion(math.radians(30))
    r = math.radians(10) / 2
    roll = (math.cos(r), math.sin(r), 0.0, 0.0)
    from swarm_runtime.hardware.conversions import quaternion_multiply

    q = quaternion_multiply((w, x, y, z), roll)
    assert quaternion_yaw(*q) == pytest.approx(math.radians(30), abs=1e-9)
    # unnormalised is fine
    assert quaternion_yaw(2 * s, 0.0, 0.0, 2 * s) == pytest.approx(math.pi / 2)


def test_mocap_to_room_rotates_then_translates() -> None:
    t = RoomTransform(yaw=math.pi / 2, translation=(1.0, 2.0, 0.1))
    x, y, theta, z = mocap_to_room(t, (1.0, 0.0, 0.5), yaw_quaternion(0.0))
    # mocap x axis is room +y: (1, 0) -> (0, 1), then + (1, 2)
    assert (x, y, z) == pytest.approx((1.0, 3.0, 0.6))
    assert theta == pytest.approx(math.pi / 2)


def test_mocap_y_up_axes_become_z_up() -> None:
    t = RoomTransform(axes="y-up")
    # y-up: height is mocap y; mocap z points towards the viewer, i.e. room -y
    x, y, theta, z = mocap_to_room(t, (1.0, 0.8, 2.0), (1.0, 0.0, 0.0, 0.0))
    assert (x, y, z) == pytest.approx((1.0, -2.0, 0.8))
    assert theta == pytest.approx(0.0)
    # a body turned +90 deg about the (vertical) mocap y axis: its x axis points along mocap -z = room +y
    s = math.sqrt(0.5)
    _, _, theta, _ = mocap_to_room(t, (0.0, 0.0, 0.0), (s, 0.0, s, 0.0))
    assert theta == pytest.approx(math.pi / 2)


def test_ned_to_room_signs_with_north_along_room_x() -> None:
    o = NedOrigin()
    # 1 m north -> room +x; 1 m east -> room -y; 1 m down -> z = -1; yaw 90 deg (east) -> theta = -90 deg
    assert ned_to_room(o, 1.0, 0.0, 0.0, 0.0)[:2] == pytest.approx((1.0, 0.0))
    assert ned_to_room(o, 0.0, 1.0, 0.0, 0.0)[:2] == pytest.approx((0.0, -1.0))
    assert ned_to_room(o, 0.0, 0.0, -1.0, 0.0)[3] == pytest.approx(1.0)
    assert ned_to_room(o, 0.0, 0.0, 0.0, math.pi / 2)[2] == pytest.approx(-math.pi / 2)


def test_ned_origin_placement_and_round_trip() -> None:
    o = NedOrigin(x=2.0, y=1.0, north=math.pi / 2)  # north along room +y
    x, y, theta, z = ned_to_room(o, 1.0, 0.0, -0.5, 0.0)
    assert (x, y, theta, z) == pytest.approx((2.0, 2.0, math.pi / 2, 0.5))
    # east is then room +x
    assert ned_to_room(o, 0.0, 1.0, 0.0, 0.0)[:2] == pytest.approx((3.0, 1.0))
    for pose in [(3.0, -1.0, 0.4, 1.2), (-2.0, 5.0, -2.5, 0.0)]:
        n, e, d, yaw = room_to_ned(o, *pose)
        assert ned_to_room(o, n, e, d, yaw) == pytest.approx(pose)
    assert room_velocity_to_ned(o, 1.0, 0.0) == pytest.approx((0.0, 1.0))  # room +x is east here
    assert room_velocity_to_ned(NedOrigin(), 0.0, 1.0) == pytest.approx((0.0, -1.0))


def test_body_to_mavlink_body_ned_signs() -> None:
    assert body_to_mavlink_body_ned(1.0, 0.0, 0.0) == (1.0, -0.0, -0.0)  # forward stays forward
    assert body_to_mavlink_body_ned(0.0, 1.0, 0.0)[1] == -1.0  # left is -right
    assert body_to_mavlink_body_ned(0.0, 0.0, 0.5)[2] == -0.5  # CCW is -CW


def test_body_ned_to_local_ned_by_the_heading() -> None:
    assert body_ned_to_local_ned(0.0, 1.0, 0.0) == pytest.approx((1.0, 0.0))  # facing north: forward is north
    assert body_ned_to_local_ned(math.pi / 2, 1.0, 0.0) == pytest.approx((0.0, 1.0))  # facing east
    assert body_ned_to_local_ned(math.pi / 2, 0.0, 1.0) == pytest.approx(
        (-1.0, 0.0)
    )  # right of east is south


def test_body_to_crazyflie_hover_signs_and_units() -> None:
    vx, vy, yawrate = body_to_crazyflie_hover(0.3, -0.2, math.pi / 4)
    assert (vx, vy) == (0.3, -0.2)  # both x forward, y left
    assert yawrate == pytest.approx(
        45.0
    )  # deg/s, counter-clockwise positive (cflib start_turn_left sends +rate)


# ------------------------------------------------------------------ a mocap pose into PX4's estimator


def _rotate(q, v):
    """Vector ``v`` rotated by the ``(w, x, y, z)`` quaternion ``q``."""
    w, x, y, z = q
    r = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ]
    return tuple(sum(r[i][k] * v[k] for k in range(3)) for i in range(3))


def _axis_angle(axis, angle):
    s = math.sin(angle / 2)
    return (math.cos(angle / 2), axis[0] * s, axis[1] * s, axis[2] * s)


def test_room_pose_to_ned_position_signs() -> None:
    o = NedOrigin()  # north along room x, east along room -y
    (n, e, d), q = room_pose_to_ned(o, 2.0, 1.0, 1.5, 0.0)
    assert (n, e, d) == pytest.approx((2.0, -1.0, -1.5))  # room +y is west; up is -down
    assert q == pytest.approx((1.0, 0.0, 0.0, 0.0))  # level, facing north: FRD = NED
    placed = NedOrigin(x=1.0, y=1.0, north=math.pi / 2)  # north along room +y
    (n, e, d), _ = room_pose_to_ned(placed, 1.0, 3.0, 0.0, 0.0)
    assert (n, e, d) == pytest.approx((2.0, 0.0, 0.0))


@pytest.mark.parametrize(("theta", "yaw_ned"), [(math.pi / 2, -math.pi / 2), (-0.3, 0.3), (math.pi, math.pi)])
def test_room_yaw_counter_clockwise_is_ned_yaw_clockwise(theta: float, yaw_ned: float) -> None:
    _, q = room_pose_to_ned(NedOrigin(), 0.0, 0.0, 1.0, theta)
    roll, pitch, yaw = quaternion_to_euler(q)
    assert (roll, pitch) == pytest.approx((0.0, 0.0), abs=1e-12)
    assert math.remainder(yaw - yaw_ned, 2 * math.pi) == pytest.approx(0.0, abs=1e-12)


def test_nose_up_in_the_room_is_positive_pitch_in_ned() -> None:
    # a rotation about the room body's left (+y) axis by -0.2 rad lifts the nose (x towards +z)
    q_room = _axis_angle((0.0, 1.0, 0.0), -0.2)
    assert _rotate(q_room, (1.0, 0.0, 0.0))[2] > 0
    _, q = room_pose_to_ned(NedOrigin(), 0.0, 0.0, 1.0, 0.0, q_room)
    roll, pitch, yaw = quaternion_to_euler(q)
    assert pitch == pytest.approx(0.2) and roll == pytest.approx(0.0, abs=1e-12)
    assert _rotate(q, (1.0, 0.0, 0.0))[2] < 0  # the FRD forward axis points up: negative down


def test_left_wing_up_in_the_room_is_positive_roll_in_ned() -> None:
    # about the room body's forward axis by +0.3 rad: the left wing (+y) goes up, the right one down
    q_room = _axis_angle((1.0, 0.0, 0.0), 0.3)
    _, q = room_pose_to_ned(NedOrigin(), 0.0, 0.0, 1.0, 0.0, q_room)
    roll, pitch, _ = quaternion_to_euler(q)
    assert roll == pytest.approx(0.3) and pitch == pytest.approx(0.0, abs=1e-12)
    assert _rotate(q, (0.0, 1.0, 0.0))[2] > 0  # the FRD right axis points down


def test_room_orientation_to_ned_with_north_elsewhere() -> None:
    # north along room +y: a body facing room +y faces north (yaw 0); one facing room +x faces east (+90 deg)
    o = NedOrigin(north=math.pi / 2)
    assert quaternion_to_euler(room_orientation_to_ned(o, yaw_quaternion(math.pi / 2)))[2] == pytest.approx(
        0.0
    )
    assert quaternion_to_euler(room_orientation_to_ned(o, yaw_quaternion(0.0)))[2] == pytest.approx(
        math.pi / 2
    )
    q = room_orientation_to_ned(o, _axis_angle((0.3, -0.5, 0.8), 1.1))
    assert sum(c * c for c in q) == pytest.approx(1.0) and q[0] >= 0
