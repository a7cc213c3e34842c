"""MavlinkVehicles against the fake PX4 vehicle over loopback UDP (free ports): heartbeat, OFFBOARD refused
before setpoints stream then accepted, arming, the climb to altitude, each sign of a body velocity in the room
frame, land, estop, and the offboard-loss failsafe."""

from __future__ import annotations

import math
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from helpers import wait_for

from swarm_runtime.hardware.base import HardwareError
from swarm_runtime.hardware.config import build_sink, build_source, load_hardware
from swarm_runtime.hardware.conversions import NedOrigin
from swarm_runtime.hardware.fake import FakeVehicle, fake_endpoint
from swarm_runtime.hardware.mavlink import MavlinkVehicles, VehicleLink
from swarm_runtime.process import parse_status
from swarm_runtime.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def pair():
    """One fake vehicle (sysid 7) at room pose (1, 2, 90 deg) and the MavlinkVehicles that reach it."""
    port = _free_udp_port()
    world_side = f"udpout:127.0.0.1:{port}"
    fake = FakeVehicle(7, fake_endpoint(world_side), (1.0, 2.0, math.pi / 2), drone=0, seed=1)
    fake.start()
    vehicles = MavlinkVehicles([VehicleLink(0, 7, world_side)], link_timeout=1.0)
    vehicles.start()
    try:
        yield fake, vehicles
    finally:
        vehicles.close()
        fake.stop()


def _pose(vehicles: MavlinkVehicles):
    return vehicles.latest().get(0)


def _fly_up(fake: FakeVehicle, vehicles: MavlinkVehicles, altitude: float = 1.0) -> None:
    vehicles.arm_and_takeoff([0], altitude, 1.0)
    assert fake.armed and fake.mode == "OFFBOARD"

    def there():
        vehicles.hover(0)
        time.sleep(0.02)
        p = _pose(vehicles)
        return p is not None and abs(p.z - altitude) < 0.05

    wait_for(there, 10.0, f"the climb to {altitude} m")


def test_heartbeat_pose_and_link(pair) -> None:
    fake, vehicles = pair
    wait_for(lambda: vehicles.links_up() == {0: True}, 5.0, "the fake's heartbeat")
    pose = wait_for(lambda: _pose(vehicles), 5.0, "a pose")
    # NED origin at the room origin, north along room x: the fake reports where it stands
    assert (pose.x, pose.y, pose.theta) == pytest.approx((1.0, 2.0, math.pi / 2), abs=0.02)
    assert pose.z == pytest.approx(0.0, abs=0.02) and pose.source == "mavlink"
    assert time.monotonic() - pose.stamp < 1.0  # 50 Hz reports (bound loose: a loaded machine)
    state = vehicles.state(0)
    assert state.mode == "AUTO.LOITER" and not state.armed and state.heartbeat_age < 1.5


def test_offboard_is_accepted_as_px4_accepts_it(pair) -> None:
    """PX4's rule (Commander / UserModeIntention, offboardCheck): disarmed, any mode change is accepted, but
    arming in OFFBOARD needs the offboard signal; armed, OFFBOARD needs a setpoint younger than COM_OF_LOSS_T,
    and one is enough (no onset delay)."""
    fake, vehicles = pair
    wait_for(lambda: vehicles.links_up()[0], 5.0, "the fake's heartbeat")
    vehicles._command_blocking(0, 176, 1, 6, 0, keep_streaming=[], timeout=1.0)  # disarmed: accepted
    assert fake.mode == "OFFBOARD" and fake.setpoints == 0
    with pytest.raises(HardwareError, match="TEMPORARILY_REJECTED"):
        vehicles._command_blocking(0, 400, 1, 0, keep_streaming=[], timeout=1.0)  # no offboard signal
    assert not fake.armed
    vehicles._command_blocking(0, 176, 1, 4, 3, keep_streaming=[], timeout=1.0)  # AUTO.LOITER
    vehicles._command_blocking(0, 400, 1, 0, keep_streaming=[], timeout=1.0)  # armed in Hold, on the ground
    with pytest.raises(HardwareError, match="TEMPORARILY_REJECTED"):
        vehicles._command_blocking(0, 176, 1, 6, 0, keep_streaming=[], timeout=1.0)  # armed, no signal
    vehicles.hover(0)  # one setpoint
    vehicles._command_blocking(0, 176, 1, 6, 0, keep_streaming=[], timeout=1.0)
    assert fake.mode == "OFFBOARD" and fake.armed and fake.setpoints == 1
    vehicles._command_blocking(0, 400, 0, 0, keep_streaming=[], timeout=1.0)  # disarm on the ground
    assert not fake.armed
    causes = [c["cause"] for c in fake.status()["changes"]]
    assert all("from 255/" in c for c in causes[:4]), causes  # each change names the command's sender
    # arm_and_takeoff streams first: then OFFBOARD and arming are accepted
    vehicles.arm_and_takeoff([0], 1.0, 2.0)
    assert fake.mode == "OFFBOARD" and fake.armed
    assert fake.setpoints >= 10
    wait_for(lambda: vehicles.setpoints_sent(0) == fake.setpoints, 2.0, "every setpoint sent to arrive")
    wait_for(
        lambda: vehicles.state(0).armed and vehicles.state(0).mode == "OFFBOARD", 3.0, "the armed heartbeat"
    )


def _stream_until_moved(
    vehicles: MavlinkVehicles, u: tuple[float, float, float], timeout: float = 5.0
) -> dict:
    """Stream the body command ``u`` until the pose has moved 0.15 m or turned 0.15 rad (bounded: the
    machine may be loaded), then the change in x, y, theta and the height at the end."""
    before = _pose(vehicles)
    deadline = time.monotonic() + timeout
    while True:
        vehicles.send_velocity(0, *u)
        time.sleep(0.02)
        now = _pose(vehicles)
        delta = {
            "x": now.x - before.x,
            "y": now.y - before.y,
            "theta": math.remainder(now.theta - before.theta, 2 * math.pi),
            "z": now.z,
        }
        if max(abs(delta["x"]), abs(delta["y"]), abs(delta["theta"])) > 0.15:
            return delta
        assert time.monotonic() < deadline, f"{u} did not move the vehicle: {delta}"


def _settle(vehicles: MavlinkVehicles, seconds: float = 0.3) -> None:
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end:
        vehicles.hover(0)
        time.sleep(0.02)


def test_takeoff_then_each_sign_of_a_body_velocity_in_the_room(pair) -> None:
    fake, vehicles = pair
    wait_for(lambda: _pose(vehicles), 5.0, "a pose")
    _fly_up(fake, vehicles, 1.0)
    # heading +90 deg (room +y): body forward is room +y, body left is room -x, CCW turns the yaw up
    for u, axis, sign in [
        ((0.5, 0.0, 0.0), "y", +1),
        ((0.0, 0.5, 0.0), "x", -1),
        ((0.0, 0.0, 0.6), "theta", +1),
        ((0.0, 0.0, -0.6), "theta", -1),
    ]:
        delta = _stream_until_moved(vehicles, u)
        assert sign * delta[axis] > 0.15, (u, delta)
        for k in ("x", "y", "theta"):
            if k != axis:
                assert abs(delta[k]) < 0.6 * abs(delta[axis]), (u, delta)  # it went that way, not another
        assert delta["z"] == pytest.approx(1.0, abs=0.1)  # height held through it
        _settle(vehicles)


def test_ardupilot_guided_takeoff_velocity_guid_timeout_and_land() -> None:
    """The ArduPilot sequence against the fake in its ArduCopter personality: GUIDED, arm, NAV_TAKEOFF; a body
    velocity moves it; GUID_TIMEOUT stops it in the air (no landing); land lands and disarms."""
    port = _free_udp_port()
    # GUID_TIMEOUT shortened to 1 s (ArduPilot's default, and the fake's, is 3 s) to keep the test short
    fake = FakeVehicle(
        4, f"udpin:127.0.0.1:{port}", (0.0, 0.0, 0.0), seed=3, autopilot="ardupilot", guided_timeout=1.0
    )
    fake.start()
    vehicles = MavlinkVehicles([VehicleLink(0, 4, f"udpout:127.0.0.1:{port}")], autopilot="ardupilot")
    vehicles.start()
    try:
        wait_for(
            lambda: _pose(vehicles) and vehicles.state(0).mode == "STABILIZE", 5.0, "an ArduCopter heartbeat"
        )
        vehicles.arm_and_takeoff([0], 0.5, 1.0)
        assert fake.armed and fake.commands[22] == 1  # MAV_CMD_NAV_TAKEOFF
        # it climbs on its own takeoff command: nothing needs streaming meanwhile
        wait_for(
            lambda: abs(_pose(vehicles).z - 0.5) < 0.06 and fake.mode == "GUIDED", 6.0, "the guided takeoff"
        )
        delta = _stream_until_moved(vehicles, (0.4, 0.0, 0.0))  # facing room +x
        assert delta["x"] > 0.15 and abs(delta["y"]) < 0.05
        stopped = time.monotonic()
        wait_for(lambda: fake.failsafes == 1, 5.0, "GUID_TIMEOUT")
        assert time.monotonic() - stopped >= 0.9
        assert fake.mode == "GUIDED" and not fake.landed and fake.armed  # it holds; it does not land
        vehicles.land(0)
        wait_for(lambda: vehicles.state(0).mode == "LAND", 3.0, "LAND")
        wait_for(lambda: not vehicles.state(0).armed and fake.landed, 6.0, "landed and disarmed")
    finally:
        vehicles.close()
        fake.stop()


def test_local_ned_frame_is_rotated_by_the_vehicles_yaw() -> None:
    port = _free_udp_port()
    fake = FakeVehicle(2, f"udpin:127.0.0.1:{port}", (0.0, 0.0, math.pi / 2), seed=2)
    fake.start()
    vehicles = MavlinkVehicles([VehicleLink(0, 2, f"udpout:127.0.0.1:{port}")], frame="local_ned")
    vehicles.start()
    try:
        wait_for(lambda: _pose(vehicles), 5.0, "a pose")
        _fly_up(fake, vehicles, 0.6)
        delta = _stream_until_moved(vehicles, (0.4, 0.0, 0.0))  # forward, facing room +y
        assert delta["y"] > 0.15 and abs(delta["x"]) < 0.05
    finally:
        vehicles.close()
        fake.stop()


def test_an_unsupported_frame_does_not_keep_the_offboard_stream(pair) -> None:
    """PX4 drops frame 9 (BODY_OFFSET_NED) before it counts as an offboard setpoint; so does the fake: armed,
    OFFBOARD stays refused while only frame-9 setpoints stream."""
    fake, vehicles = pair
    wait_for(lambda: vehicles.links_up()[0], 5.0, "the fake's heartbeat")
    vehicles._command_blocking(0, 400, 1, 0, keep_streaming=[], timeout=1.0)  # armed in Hold, on the ground
    conn, lock, link = vehicles._conn_of(0)
    t_end = time.monotonic() + 1.0
    while time.monotonic() < t_end:
        with lock:
            conn.mav.set_position_target_local_ned_send(0, 7, 1, 9, 1479, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)
        time.sleep(0.05)
    with pytest.raises(HardwareError, match="TEMPORARILY_REJECTED"):
        vehicles._command_blocking(0, 176, 1, 6, 0, keep_streaming=[], timeout=1.0)
    assert fake.setpoints >= 15 and fake.mode == "AUTO.LOITER"


def test_an_estop_during_the_arming_is_not_overtaken_by_it(pair) -> None:
    """arm_and_takeoff on a thread of its own (as the world runs it); an estop in its pre-stream: no arm
    command ever follows, the vehicle stays disarmed."""
    import threading

    fake, vehicles = pair
    wait_for(lambda: vehicles.links_up()[0], 5.0, "the fake's heartbeat")
    takeoff = threading.Thread(target=vehicles.arm_and_takeoff, args=([0], 1.0, 1.0))
    takeoff.start()
    time.sleep(0.3)
    vehicles.estop(0)
    takeoff.join(timeout=10)
    time.sleep(0.3)
    assert not fake.armed and fake.commands[400] >= 1  # the forced disarm only
    assert fake.commands.get(176, 0) == 0  # not even the mode switch


def test_land_descends_and_disarms(pair) -> None:
    fake, vehicles = pair
    wait_for(lambda: _pose(vehicles), 5.0, "a pose")
    _fly_up(fake, vehicles, 0.5)
    vehicles.land(0)
    sent = vehicles.setpoints_sent(0)
    vehicles.hover(0)  # dropped: the autopilot flies the landing
    assert vehicles.setpoints_sent(0) == sent
    wait_for(lambda: fake.mode == "AUTO.LAND", 2.0, "AUTO.LAND")
    wait_for(lambda: not vehicles.state(0).armed and _pose(vehicles).z < 0.03, 6.0, "landed and disarmed")
    assert fake.failsafes == 0 and fake.landed


def test_estop_stops_the_motors_in_the_air(pair) -> None:
    fake, vehicles = pair
    wait_for(lambda: _pose(vehicles), 5.0, "a pose")
    _fly_up(fake, vehicles, 0.6)
    vehicles.estop(0)
    wait_for(lambda: not fake.armed, 2.0, "the force disarm")
    assert fake.commands[400] >= 2  # the arm, then the forced disarm
    wait_for(lambda: fake.landed, 2.0, "the fall")  # motors off: it falls (0.45 s from 1 m)
    assert fake.mode != "AUTO.LAND"


def test_offboard_loss_failsafe_lands(pair) -> None:
    fake, vehicles = pair
    wait_for(lambda: _pose(vehicles), 5.0, "a pose")
    _fly_up(fake, vehicles, 0.5)
    stopped = time.monotonic()  # the world "dies": no more setpoints
    wait_for(lambda: fake.mode == "AUTO.LAND", 3.0, "the offboard-loss failsafe")
    assert time.monotonic() - stopped >= 0.9  # COM_OF_LOSS_T = 1 s
    assert fake.failsafes == 1
    wait_for(lambda: fake.landed and not fake.armed, 6.0, "landed and disarmed by the failsafe")


def test_a_link_goes_down_when_the_vehicle_stops_answering(pair) -> None:
    fake, vehicles = pair
    wait_for(lambda: vehicles.links_up()[0], 5.0, "the fake's heartbeat")
    fake.stop()
    wait_for(lambda: not vehicles.links_up()[0], 3.0, "the link to go down")


def test_odometry_is_read_too() -> None:
    from pymavlink import mavutil

    port = _free_udp_port()
    vehicles = MavlinkVehicles(
        [VehicleLink(3, 9, f"udpout:127.0.0.1:{port}", NedOrigin(x=1.0, north=math.pi))]
    )
    fake = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=9, source_component=1)
    vehicles.start()
    try:
        wait_for(lambda: fake.recv_match(type="HEARTBEAT", blocking=True, timeout=0.2), 5.0, "our heartbeat")
        yaw = 0.5  # NED, clockwise
        q = [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]

        def sent():
            fake.mav.odometry_send(
                0, 1, 12, 2.0, 1.0, -1.5, q, 0, 0, 0, 0, 0, 0, [math.nan] * 21, [math.nan] * 21
            )
            return vehicles.latest().get(3)

        pose = wait_for(sent, 5.0, "an ODOMETRY pose")
        # north along room -x from (1, 0): 2 m north -> x = -1; 1 m east -> room +y; yaw: pi - 0.5
        assert (pose.x, pose.y, pose.z) == pytest.approx((-1.0, 1.0, 1.5), abs=1e-5)
        assert pose.theta == pytest.approx(math.pi - 0.5, abs=1e-5)
    finally:
        vehicles.close()
        fake.close()


def test_two_vehicles_behind_one_endpoint_are_told_apart_by_system_id() -> None:
    """A MAVLink router in front of several vehicles: one connection, the reader dispatches by sysid."""
    from pymavlink import mavutil

    port = _free_udp_port()
    endpoint = f"udpout:127.0.0.1:{port}"
    vehicles = MavlinkVehicles([VehicleLink(0, 5, endpoint), VehicleLink(1, 6, endpoint)])
    router = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=5, source_component=1)
    vehicles.start()
    try:
        wait_for(
            lambda: router.recv_match(type="HEARTBEAT", blocking=True, timeout=0.2), 5.0, "our heartbeat"
        )
        assert len(vehicles._conns) == 1

        def both():
            for sysid, north in ((5, 1.0), (6, 2.0)):
                router.mav.srcSystem = sysid
                router.mav.heartbeat_send(2, 12, 0, 0, 3)
                router.mav.local_position_ned_send(0, north, 0.0, 0.0, 0.0, 0.0, 0.0)
                router.mav.attitude_send(0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
            poses = vehicles.latest()
            return len(poses) == 2 and all(vehicles.links_up().values()) and poses

        poses = wait_for(both, 5.0, "both vehicles")
        assert (poses[0].x, poses[1].x) == pytest.approx((1.0, 2.0))
    finally:
        vehicles.close()
        router.close()


def test_mavlink_source_and_sink_share_one_object() -> None:
    hw = load_hardware("fake-mavlink")
    scenario = load_scenario("paper-validation")
    source = build_source(hw, scenario)
    try:
        assert isinstance(source, MavlinkVehicles) and build_sink(hw, scenario, source) is source
    finally:
        source.close()


def test_fake_vehicle_process_reports_and_stops_on_sigterm(tmp_path: Path) -> None:
    """``python -m swarm_runtime.hardware.fake`` as its own process, one drone of the scenario."""
    port = _free_udp_port()
    hw_file = tmp_path / "hw.toml"
    hw_file.write_text(
        '[source]\nkind = "mavlink"\n[sink]\nkind = "mavlink"\n'
        + "".join(
            f'[[drones]]\nid = {i}\nsystem_id = {i + 1}\nendpoint = "udpout:127.0.0.1:{port + i if i else port}"\n'
            for i in range(1)
        )
    )
    scenario_file = tmp_path / "one.toml"
    scenario_file.write_text("[[drones]]\nid = 0\npose = [2.0, 3.0, 0.0]\n")
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "swarm_runtime.hardware.fake",
            str(scenario_file),
            "--hardware",
            str(hw_file),
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )
    vehicles = MavlinkVehicles([VehicleLink(0, 1, f"udpout:127.0.0.1:{port}")])
    try:
        ready = parse_status(proc.stdout.readline())
        assert ready and ready["event"] == "fake_ready"
        vehicles.start()
        pose = wait_for(lambda: vehicles.latest().get(0), 5.0, "the fake process's pose")
        assert (pose.x, pose.y) == pytest.approx((2.0, 3.0), abs=0.02)
        for _ in range(5):
            vehicles.hover(0)
        time.sleep(0.2)
        proc.send_signal(signal.SIGUSR1)
        asked = parse_status(proc.stdout.readline())
        assert asked["event"] == "fake_status" and asked["vehicles"][0]["setpoints"] == 5
        proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=10)
        final = parse_status(out.strip().splitlines()[-1])
        assert final["event"] == "fake_status" and final["final"] is True
        (status,) = final["vehicles"]
        assert status["drone"] == 0 and status["setpoints"] == 5 and status["moved"] == 0.0
        assert proc.returncode == 0
    finally:
        vehicles.close()
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=5)
