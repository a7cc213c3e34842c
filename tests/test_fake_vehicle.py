"""The fake vehicles' own behaviour, seen from a raw pymavlink ground station on loopback: the exclusive
port (the cause of issue 20's lost setpoints), parameters, health, who caused each change, a pilot on a
second connection, failsafes on demand and from the battery, and mocap fused into the PX4 estimate."""

from __future__ import annotations

import math
import os
import socket
import struct
import subprocess
import sys
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from swarm_runtime.hardware.fake import FakeVehicle, PortInUseError  # noqa: E402
from swarm_runtime.hardware.fake.lag import VelocityLag  # noqa: E402
from swarm_runtime.hardware.fake.params import INT32, REAL32, ParamTable, px4_params  # noqa: E402
from swarm_runtime.hardware.fake.pilot import switch_mode  # noqa: E402

mavlink = mavutil.mavlink
ROOT = Path(__file__).resolve().parents[1]


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Gcs:
    """A bare ground station on one fake (system ``sysid``, component 190)."""

    def __init__(self, port: int, sysid: int = 255) -> None:
        self.conn = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{port}", source_system=sysid, source_component=190
        )
        self.sysid = sysid
        self.texts: list[str] = []
        self.history: deque[Any] = deque(maxlen=5000)
        self._beat = 0.0

    def close(self) -> None:
        self.conn.close()

    def poll(self, timeout: float = 0.05) -> Any:
        if time.monotonic() - self._beat > 0.5:
            self._beat = time.monotonic()
            self.conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        msg = self.conn.recv_match(blocking=True, timeout=timeout)
        if msg is not None:
            self.history.append(msg)
        if msg is not None and msg.get_type() == "STATUSTEXT":
            self.texts.append(msg.text)
        return msg

    def wait(
        self,
        kind: str,
        pred: Callable[[Any], bool] = lambda m: True,
        timeout: float = 3.0,
        each=None,
        seen: bool = False,
    ) -> Any:
        """The first ``kind`` message matching ``pred`` within ``timeout`` s; with ``seen``, one that already
        arrived counts too (a text that came while an earlier wait was polling)."""
        if seen:
            for msg in self.history:
                if msg.get_type() == kind and pred(msg):
                    return msg
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if each is not None:
                each()
            msg = self.poll()
            if msg is not None and msg.get_type() == kind and pred(msg):
                return msg
        raise AssertionError(f"no {kind} within {timeout} s")

    def seen(self, kind: str) -> list[Any]:
        return [m for m in self.history if m.get_type() == kind]

    def command(self, cmd: int, *params: float, each=None) -> int:
        p = [*params, *[0.0] * (7 - len(params))]
        self.conn.mav.command_long_send(1, 1, cmd, 0, *p)
        return self.wait("COMMAND_ACK", lambda m: m.command == cmd, each=each).result

    def setpoint(self, vx: float = 0.0, vy: float = 0.0, vz: float = 0.0) -> None:
        self.conn.mav.set_position_target_local_ned_send(0, 1, 1, 8, 1479, 0, 0, 0, vx, vy, vz, 0, 0, 0, 0, 0)

    def climb(self, fake: FakeVehicle, height: float = 0.8) -> None:
        """OFFBOARD, arm, climb on streamed setpoints (the project's sink's sequence)."""
        self.setpoint()
        assert self.command(176, 1, 6) == 0
        assert self.command(400, 1, each=self.setpoint) == 0
        self.wait("LOCAL_POSITION_NED", lambda m: -m.z > height, 8.0, each=lambda: self.setpoint(vz=-0.8))


def _fake(**kwargs: Any) -> tuple[FakeVehicle, Gcs, int]:
    port = _free_port()
    fake = FakeVehicle(1, f"udpin:127.0.0.1:{port}", (0.0, 0.0, 0.0), seed=4, **kwargs)
    fake.start()
    return fake, Gcs(port), port


# ------------------------------------------------------------------------ issue 20: the lost setpoints


def test_a_second_pymavlink_udpin_on_the_port_silently_takes_every_datagram() -> None:
    """The mechanism (what the old fake did): pymavlink's ``udpin:`` sets SO_REUSEADDR, so a second process
    binding the same port is accepted and, the newer socket, gets every datagram; the first hears nothing."""
    port = _free_port()
    first = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=1)
    second = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=1)  # no error
    world = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255)
    try:
        for _ in range(20):
            world.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        time.sleep(0.2)

        def count(conn: Any) -> int:
            n = 0
            while conn.recv_match(blocking=False) is not None:
                n += 1
            return n

        assert (count(first), count(second)) == (0, 20)
    finally:
        for c in (first, second, world):
            c.close()


def test_a_second_fake_on_the_port_is_refused_and_the_process_exits_2(tmp_path: Path) -> None:
    fake, gcs, port = _fake()
    try:
        with pytest.raises(PortInUseError, match="already in use"):
            FakeVehicle(1, f"udpin:127.0.0.1:{port}").start()
        hw = tmp_path / "hw.toml"
        hw.write_text(f'[source]\nkind = "mavlink"\n[sink]\nkind = "mavlink"\n[[drones]]\nid = 0\nsystem_id = 1\n'
                      f'endpoint = "udpout:127.0.0.1:{port}"\n')  # fmt: skip
        scenario = tmp_path / "one.toml"
        scenario.write_text("[[drones]]\nid = 0\npose = [0.0, 0.0, 0.0]\n")
        proc = subprocess.run(
            [sys.executable, "-m", "swarm_runtime.hardware.fake", str(scenario), "--hardware", str(hw)],
            capture_output=True, text=True, timeout=30, cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)},
        )  # fmt: skip
        assert proc.returncode == 2 and f"port {port} is already in use" in proc.stderr, proc.stderr
        gcs.wait("HEARTBEAT")  # the first one is untouched
    finally:
        gcs.close()
        fake.stop()


# ------------------------------------------------------------------------------------- parameters


def test_param_encodings_px4_bytewise_and_arducopter_c_cast() -> None:
    px4 = ParamTable(px4_params(1, "gnss"), "bytewise")
    p = px4.find("COM_OBL_RC_ACT")
    assert p is not None and p.type == INT32
    assert struct.pack("<f", px4.encode(p)) == struct.pack("<i", 4)  # 4 travels as the bits of int 4
    assert px4.set("COM_OBL_RC_ACT", 1.0, REAL32) == (p, "type") and p.value == 4  # wrong type: ignored
    assert px4.set("COM_OBL_RC_ACT", struct.unpack("<f", struct.pack("<i", 5))[0], INT32)[1] == "ok"
    assert p.value == 5
    copter = ParamTable([type(p)("LAND_SPEED", 50, 4)], "c_cast")
    assert copter.encode(copter.find("LAND_SPEED")) == 50.0
    assert copter.set("LAND_SPEED", 60.4, REAL32)[1] == "ok" and copter.get("LAND_SPEED") == 60


def test_param_protocol_list_read_set_as_px4_answers() -> None:
    fake, gcs, _ = _fake()
    try:
        gcs.conn.mav.param_request_list_send(1, 1)
        first = gcs.wait("PARAM_VALUE")
        assert first.param_id == "_HASH_CHECK" and first.param_index == 65535  # -1 on the wire
        seen = {first.param_id}
        while len(seen) < first.param_count + 1:
            seen.add(gcs.wait("PARAM_VALUE").param_id)
        assert {"MIS_TAKEOFF_ALT", "COM_OF_LOSS_T", "COM_OBL_RC_ACT", "MPC_XY_CRUISE", "RTL_RETURN_ALT",
                "BAT_LOW_THR", "EKF2_EV_CTRL"} <= seen  # fmt: skip
        gcs.conn.mav.param_request_read_send(1, 1, b"", 3)  # by index
        by_index = gcs.wait("PARAM_VALUE", lambda m: m.param_index == 3)
        assert by_index.param_id == fake.params.names()[3] and by_index.param_count == len(fake.params)
        gcs.conn.mav.param_request_read_send(1, 1, b"NO_SUCH_PARAM", -1)
        error = gcs.wait("PARAM_ERROR")
        assert error.param_id == "NO_SUCH_PARAM" and error.error == 1 and error.target_system == 255
        gcs.conn.mav.param_set_send(1, 1, b"MIS_TAKEOFF_ALT", 1.5, REAL32)
        echo = gcs.wait("PARAM_VALUE", lambda m: m.param_id == "MIS_TAKEOFF_ALT")
        assert echo.param_value == pytest.approx(1.5) and echo.param_type == REAL32
        # NAV_TAKEOFF with param7 NaN (as MAVSDK sends it): to MIS_TAKEOFF_ALT
        assert gcs.command(400, 1) == 0 and gcs.command(400, 1) == 0  # a re-sent arm is ACCEPTED too
        assert gcs.command(22, 0, 0, 0, math.nan, math.nan, math.nan, math.nan) == 0
        gcs.wait("EXTENDED_SYS_STATE", lambda m: m.landed_state == mavlink.MAV_LANDED_STATE_TAKEOFF)
        gcs.wait("LOCAL_POSITION_NED", lambda m: -m.z > 1.45, 6.0)
        gcs.wait("EXTENDED_SYS_STATE", lambda m: m.landed_state == mavlink.MAV_LANDED_STATE_IN_AIR)
        assert fake.mode == "AUTO.LOITER"
    finally:
        gcs.close()
        fake.stop()


def test_health_home_version_and_message_requests() -> None:
    fake, gcs, _ = _fake()
    try:
        status = gcs.wait("SYS_STATUS")
        for bit in (1, 2, 4, 32, mavlink.MAV_SYS_STATUS_PREARM_CHECK):
            assert (
                status.onboard_control_sensors_present & bit and status.onboard_control_sensors_health & bit
            )
        assert 16000 < status.voltage_battery < 16300 and status.battery_remaining == 100
        assert gcs.command(512, 242) == 0 and gcs.seen("HOME_POSITION")[-1].altitude == 488000
        assert gcs.command(520, 1) == 0  # its answer comes before the ACK
        (version,) = gcs.seen("AUTOPILOT_VERSION")
        assert version.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
        assert gcs.command(511, 147, 200_000) == 0  # BATTERY_STATUS at 5 Hz
        t0 = time.monotonic()
        for _ in range(5):
            gcs.wait("BATTERY_STATUS")
        assert time.monotonic() - t0 < 2.0
        assert gcs.command(511, 9999, 1e6) == mavlink.MAV_RESULT_DENIED
        ack = gcs.conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.2)
        assert ack is None or ack.target_system == 255
    finally:
        gcs.close()
        fake.stop()


# ----------------------------------------------------------------------------- causes and failsafes


def test_a_pilot_on_a_second_connection_switches_the_mode_and_is_named() -> None:
    fake, gcs, port = _fake()
    try:
        gcs.climb(fake)
        result = switch_mode(f"udpout:127.0.0.1:{port}", 1, "POSCTL")
        assert result == 0
        gcs.wait("HEARTBEAT", lambda m: m.custom_mode == 3 << 16, each=gcs.setpoint)  # the world sees it
        last = fake.status()["changes"][-1]
        assert (last["old"], last["new"]) == ("OFFBOARD", "POSCTL")
        assert last["cause"].startswith("DO_SET_MODE from 250/190 at 127.0.0.1:"), last
        assert switch_mode(f"udpout:127.0.0.1:{port}", 1, "LAND") == 0 and fake.mode == "AUTO.LAND"
    finally:
        gcs.close()
        fake.stop()


def test_offboard_loss_failsafe_text_and_cause() -> None:
    fake, gcs, _ = _fake()
    try:
        gcs.climb(fake)
        gcs.wait("HEARTBEAT", lambda m: m.custom_mode == 100925440 and m.system_status == 5, 3.0)  # AUTO.LAND
        assert "Failsafe activated: no offboard signal" in gcs.texts
        cause = fake.status()["changes"][-1]["cause"]
        assert cause == "failsafe: no offboard signal (COM_OF_LOSS_T 1 s, COM_OBL_RC_ACT 4)"
        gcs.wait("EXTENDED_SYS_STATE", lambda m: m.landed_state == mavlink.MAV_LANDED_STATE_LANDING)
    finally:
        gcs.close()
        fake.stop()


def test_failsafe_at_and_a_battery_that_runs_down() -> None:
    fake, gcs, _ = _fake(failsafe_at=1.5)
    try:
        gcs.climb(fake, 0.5)
        gcs.wait(
            "STATUSTEXT", lambda m: m.text == "Failsafe activated: triggered", 8.0, gcs.setpoint, seen=True
        )
        assert fake.mode == "AUTO.LAND" and "--failsafe-at" in fake.status()["changes"][-1]["cause"]
    finally:
        gcs.close()
        fake.stop()
    fake, gcs, _ = _fake(battery_time=10.0, battery_start=0.2, params={"COM_LOW_BAT_ACT": 2})
    try:
        gcs.climb(fake, 0.3)
        low = gcs.wait("STATUSTEXT", lambda m: m.text.startswith("Low battery"), 8.0, gcs.setpoint, seen=True)
        assert low.severity == mavlink.MAV_SEVERITY_WARNING
        gcs.wait(
            "STATUSTEXT",
            lambda m: m.text == "Failsafe activated: battery critical",
            8.0,
            gcs.setpoint,
            seen=True,
        )
        assert fake.mode == "AUTO.LAND"
        battery = gcs.wait(
            "BATTERY_STATUS", lambda m: m.charge_state >= mavlink.MAV_BATTERY_CHARGE_STATE_CRITICAL
        )
        assert battery.battery_remaining < 7 and battery.voltages[4] == 65535
    finally:
        gcs.close()
        fake.stop()


def test_a_deaf_vehicle_keeps_talking_and_fails_safe() -> None:
    """``deaf_at``: issue 20 on purpose, without a second process on the port."""
    fake, gcs, _ = _fake(deaf_at=0.5)
    try:
        gcs.climb(fake, 0.5)
        gcs.wait("HEARTBEAT", lambda m: m.custom_mode == 100925440, 4.0, each=gcs.setpoint)  # AUTO.LAND
        assert fake.status()["deaf_dropped"] > 10 and fake.failsafes == 1
        gcs.wait("LOCAL_POSITION_NED")  # it still talks
    finally:
        gcs.close()
        fake.stop()


# --------------------------------------------------------------------------------- mocap into EKF2


def test_vision_fused_holds_the_estimate_and_without_it_the_vehicle_cannot_fly() -> None:
    fake, gcs, _ = _fake(estimator="vision", params={"EKF2_NOAID_TOUT": 1_500_000})
    try:
        status = gcs.wait("SYS_STATUS")
        assert not status.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_PREARM_CHECK
        gcs.setpoint()
        assert gcs.command(176, 1, 6) == 0  # disarmed: any mode
        assert (
            gcs.command(400, 1, each=gcs.setpoint) == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
        )  # no position

        def forward(vz: float = 0.0) -> None:  # what the world's mocap would see: the true pose
            m = fake.model
            gcs.conn.mav.vision_position_estimate_send(0, m.pos[0], m.pos[1], m.pos[2], 0.0, 0.0, m.yaw)
            gcs.setpoint(vz=vz)

        t_end = time.monotonic() + 0.3
        while time.monotonic() < t_end:
            forward()
            gcs.poll(0.02)
        assert gcs.command(400, 1, each=forward) == 0
        gcs.wait("LOCAL_POSITION_NED", lambda m: -m.z > 0.6, 6.0, each=lambda: forward(-0.8))
        t_end = time.monotonic() + 1.0
        while time.monotonic() < t_end:
            forward()
            gcs.poll(0.02)
        est, _ = fake.model.estimate()
        assert math.dist(est, fake.model.pos) < 0.02  # fused: the estimate is the truth
        stopped = time.monotonic()  # the mocap stops: it drifts, then its position is invalid
        gcs.wait("LOCAL_POSITION_NED", lambda m: math.dist((m.x, m.y), fake.model.pos[:2]) > 0.02, 3.0,
                 each=gcs.setpoint)  # fmt: skip
        gcs.wait(
            "STATUSTEXT", lambda m: m.text == "Failsafe activated: no offboard signal", 4.0, each=gcs.setpoint
        )
        assert time.monotonic() - stopped > 1.4 and fake.mode == "AUTO.LAND"
        assert fake.status()["vision"]["fused"] > 20
    finally:
        gcs.close()
        fake.stop()


def test_odometry_is_fused_only_in_the_frames_and_types_px4_routes_to_ekf2() -> None:
    fake, gcs, _ = _fake(estimator="vision")
    try:
        q, cov = (1.0, 0.0, 0.0, 0.0), [math.nan] * 21
        for frame, estimator in ((1, 2), (20, 3), (14, 2), (1, 6)):
            gcs.conn.mav.odometry_send(0, frame, 12, 0, 0, 0, q, 0, 0, 0, 0, 0, 0, cov, cov, 0, estimator)
        gcs.wait(
            "SYS_STATUS", lambda m: m.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_PREARM_CHECK
        )
        assert fake.status()["vision"] == {"fused": 2, "odometry_bad_frame": 1, "odometry_not_vision": 1}
    finally:
        gcs.close()
        fake.stop()


def test_velocity_lag_is_first_order_with_an_acceleration_limit() -> None:
    lag = VelocityLag(tau=0.2, accel_limit=1.0)
    assert lag.step((0.0,), (1.0,), 0.2)[0] == pytest.approx(0.2)  # limited: 1 m/s^2 * 0.2 s
    free = VelocityLag(tau=0.2)
    assert free.step((0.0,), (1.0,), 0.2)[0] == pytest.approx(1.0 - math.exp(-1.0))


def test_estimator_drifts_a_few_cm_per_s_unaided_and_holds_when_fused() -> None:
    from swarm_runtime.hardware.fake.estimator import Estimator

    est = Estimator("vision", seed=3)
    true = (1.0, 2.0, -1.0)
    est.fuse(true, true, 0.0)
    t = 0.0
    while t < 10.0:  # 10 s in the air without vision
        t += 0.02
        est.step(0.02, t, airborne=True)
    drift = math.hypot(est.bias[0], est.bias[1])
    assert 0.1 < drift < 1.0 and not est.valid(t)  # ~3 cm/s, invalid after EKF2_NOAID_TOUT
    for _ in range(20):  # vision again: the estimate comes back to the measurement
        t += 0.02
        est.fuse(true, true, t)
        est.step(0.02, t, airborne=True)
    assert math.hypot(*est.bias) < 1e-4 and est.valid(t)


def test_battery_drains_with_flight_time() -> None:
    from swarm_runtime.hardware.fake.battery import Battery

    b = Battery(flight_time=20.0)
    for _ in range(500):  # 10 s of flight
        b.step(0.02, armed=True, flying=True)
    assert b.remaining == pytest.approx(0.5, abs=1e-6) and b.consumed_mah == pytest.approx(2500.0)
    assert 4 * 3.6 < b.voltage < 4 * 4.05
