"""The MAVLink sink's own accounting, against a bare pymavlink peer on loopback (no fake autopilot): every
send counted below pymavlink (a socket that fails is seen, with why), the fixed-rate stream and its stop when
the world stalls, commands re-sent MAVSDK-style with ``confirmation`` counting up until acknowledged or
given up, what a vehicle reports decoded (landed state, battery, failsafe text), and mocap poses forwarded
into the estimator."""

from __future__ import annotations

import errno
import math
import os
import socket
import time

os.environ.setdefault(
    "MAVLINK20", "1"
)  # before pymavlink: ODOMETRY and the ack's target fields are MAVLink 2

import pytest  # noqa: E402
from helpers import wait_for  # noqa: E402
from pymavlink import mavutil  # noqa: E402

from swarm_runtime.hardware.base import PoseSample  # noqa: E402
from swarm_runtime.hardware.conversions import NedOrigin, quaternion_to_euler, yaw_quaternion  # noqa: E402
from swarm_runtime.hardware.mavlink import MavlinkVehicles, VehicleLink  # noqa: E402

mavlink = mavutil.mavlink


def _port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def peer():
    """MavlinkVehicles for drone 0 (system 5) and the bare vehicle side of its endpoint."""
    port = _port()
    vehicle = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=5, source_component=1)
    sink = MavlinkVehicles(
        [VehicleLink(0, 5, f"udpout:127.0.0.1:{port}", NedOrigin())],
        setpoint_rate=50.0,
        stall_timeout=0.3,
        forward_mocap="odometry",
        battery_cells=4,
    )
    sink.start()
    wait_for(lambda: vehicle.recv_match(type="HEARTBEAT", blocking=True, timeout=0.2), 5.0, "our heartbeat")
    try:
        yield sink, vehicle
    finally:
        sink.close()
        vehicle.close()


def _drain(vehicle, kind: str, seconds: float) -> list:
    out, end = [], time.monotonic() + seconds
    while time.monotonic() < end:
        msg = vehicle.recv_match(blocking=True, timeout=0.05)
        if msg is not None and msg.get_type() == kind:
            out.append(msg)
    return out


def _heartbeat(vehicle, custom_mode: int = 6 << 16, armed: bool = True) -> None:
    base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mavlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
    vehicle.mav.heartbeat_send(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, base, custom_mode, 4)


def test_the_stream_keeps_its_rate_whatever_the_calls_and_stops_when_the_world_stalls(peer) -> None:
    sink, vehicle = peer
    t0 = time.monotonic()
    while time.monotonic() - t0 < 1.0:  # a jittery world: a command every 0.1 s only
        sink.send_velocity(0, 0.1, 0.0, 0.0)
        time.sleep(0.1)
    got = _drain(vehicle, "SET_POSITION_TARGET_LOCAL_NED", 0.8)  # 0.3 s more, then the stall stops it
    stats = sink.send_stats()[0]
    assert 35 <= stats.sent <= 75  # about 1.3 s at 50 Hz, loose for a loaded machine
    assert stats.failed == 0 and stats.max_gap < 0.2
    assert got and all(m.vx == pytest.approx(0.1) for m in got)
    time.sleep(0.3)
    assert sink.send_stats()[0].sent == stats.sent  # stalled: nothing more


class _FailingSocket:
    """A socket whose sends fail as a full buffer does."""

    def __init__(self, real) -> None:
        self.real = real

    def sendto(self, buf, addr):
        raise OSError(errno.ENOBUFS, "No buffer space available")

    def __getattr__(self, name):
        return getattr(self.real, name)


def test_failed_sends_are_counted_with_why(peer) -> None:
    sink, _ = peer
    link = next(iter(sink._conns.values()))
    real = link.port._port
    link.port._port = _FailingSocket(real)  # below pymavlink, which swallows the error
    try:
        for _ in range(10):
            sink.hover(0)
            time.sleep(0.02)
        stats = sink.send_stats()[0]
        assert stats.failed >= 5 and stats.consecutive_failed == stats.failed
        assert dict(stats.failures) == {"ENOBUFS": stats.failed}
    finally:
        link.port._port = real
    wait_for(lambda: sink.send_stats()[0].consecutive_failed == 0, 2.0, "a good send again")


def test_a_land_is_resent_with_confirmation_counting_up_then_given_up(peer) -> None:
    sink, vehicle = peer
    sink.land(0)
    lands = [m for m in _drain(vehicle, "COMMAND_LONG", 2.6) if m.command == mavlink.MAV_CMD_NAV_LAND]
    assert [m.confirmation for m in lands] == [0, 1, 2, 3]  # 0.5 s apart, 3 retries
    ack = sink.acks()[0]
    assert (ack.command, ack.result, ack.tries) == ("land", "unanswered", 4)
    assert "no COMMAND_ACK after 4 sends" in ack.detail


def test_an_estop_acknowledged_by_the_vehicle(peer) -> None:
    sink, vehicle = peer
    sink.estop(0)
    cmd = wait_for(lambda: vehicle.recv_match(type="COMMAND_LONG", blocking=True, timeout=0.2), 3.0, "estop")
    assert (cmd.command, cmd.param1, cmd.param2) == (400, 0, 21196)
    vehicle.mav.command_ack_send(400, mavlink.MAV_RESULT_ACCEPTED, 0, 0, 255, 190)
    wait_for(lambda: sink.acks()[0].result == "accepted", 3.0, "the ack")
    sink.land(1 - 1)  # nothing lands over an estop's ack
    assert sink.acks()[0].command == "land"


def test_what_a_vehicle_reports_is_decoded(peer) -> None:
    sink, vehicle = peer

    def reported():
        _heartbeat(vehicle, (4 << 16) | (6 << 24))  # AUTO.LAND
        vehicle.mav.extended_sys_state_send(0, mavlink.MAV_LANDED_STATE_LANDING)
        vehicle.mav.sys_status_send(0, 0, 0, 0, 14800, -1, 55, 0, 0, 0, 0, 0, 0)
        vehicle.mav.statustext_send(mavlink.MAV_SEVERITY_CRITICAL, b"Failsafe activated: Land")
        st = sink.vehicle_status().get(0)
        return st if st is not None and st.failsafe else None

    st = wait_for(reported, 5.0, "the reports")
    assert (st.mode, st.offboard, st.armed, st.landed) == ("AUTO.LAND", False, True, "landing")
    assert st.battery_v == pytest.approx(14.8) and st.battery_v_per_cell == pytest.approx(3.7)  # 4 cells
    assert st.battery_pct == 55.0 and st.failsafe == "Failsafe activated: Land" and st.link_ok
    cells = [3900, 3910, 3890] + [0xFFFF] * 7
    wait_for(
        lambda: (
            vehicle.mav.battery_status_send(0, 0, 0, 0, cells, -1, -1, -1, 40)
            or sink.vehicle_status()[0].battery_pct == 40.0
        ),
        5.0,
        "a BATTERY_STATUS",
    )
    st = sink.vehicle_status()[0]
    assert st.battery_v_per_cell == pytest.approx(3.9) and st.battery_v == pytest.approx(11.7)
    vehicle.mav.statustext_send(mavlink.MAV_SEVERITY_INFO, b"Takeoff detected")
    time.sleep(0.2)
    assert sink.vehicle_status()[0].failsafe == "Failsafe activated: Land"  # info is not a failsafe


def test_a_fresh_mocap_pose_goes_into_the_estimator_once(peer) -> None:
    sink, vehicle = peer
    stamp = time.monotonic()
    pose = PoseSample(0, 2.0, 1.0, math.pi / 2, 1.2, stamp, "mocap", yaw_quaternion(math.pi / 2))
    sink.forward_poses({0: pose})
    sink.forward_poses({0: pose})  # the same pose again: not forwarded twice
    (odo,) = _drain(vehicle, "ODOMETRY", 0.5)
    assert (odo.x, odo.y, odo.z) == pytest.approx((2.0, -1.0, -1.2))
    assert odo.frame_id == mavlink.MAV_FRAME_LOCAL_NED and odo.child_frame_id == mavlink.MAV_FRAME_BODY_FRD
    assert odo.estimator_type == mavlink.MAV_ESTIMATOR_TYPE_VISION  # what EKF2 fuses
    assert quaternion_to_euler(tuple(odo.q))[2] == pytest.approx(-math.pi / 2)
    assert odo.time_usec == int(stamp * 1e6)
    assert sink.state(0).height == pytest.approx(1.2)  # and the height hold uses it


def test_forwarded_mocap_is_fused_by_a_fake_px4_on_vision() -> None:
    """``forward_mocap = "odometry"`` against the fake PX4 on a vision estimator: every pose fused."""
    from swarm_runtime.hardware.fake import FakeVehicle

    port = _port()
    fake = FakeVehicle(3, f"udpin:127.0.0.1:{port}", (1.0, 2.0, 0.0), estimator="vision", seed=4)
    fake.start()
    sink = MavlinkVehicles([VehicleLink(0, 3, f"udpout:127.0.0.1:{port}")], forward_mocap="odometry")
    sink.start()
    try:
        wait_for(lambda: sink.links_up()[0], 5.0, "the fake's heartbeat")
        for _ in range(20):
            sink.forward_poses({0: PoseSample(0, 1.0, 2.0, 0.0, 0.0, time.monotonic(), "mocap")})
            time.sleep(0.02)
        wait_for(lambda: fake.status()["vision"].get("fused", 0) >= 15, 3.0, "the poses fused")
        assert not {k for k in fake.status()["vision"] if k != "fused"}  # none refused
    finally:
        sink.close()
        fake.stop()
