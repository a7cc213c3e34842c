"""The fake vehicles against an independent client: MAVSDK (PX4's own SDK, the ``mavsdk`` 4.x ctypes
binding) flies each personality end to end as a ground station does.

Connect (``udpout://`` from MAVSDK's side), wait until healthy and armable, set the takeoff altitude (a
parameter write PX4 must answer), arm, take off (``in_air`` from EXTENDED_SYS_STATE), offboard body
velocity started right after the first setpoint (PX4's rule: one fresh setpoint is enough), the vehicle
moves along its body x, land, auto-disarm, and the telemetry MAVSDK reads (battery, position, flight mode,
landed state). The project's own sink flies the same fakes in ``tests/test_hardware_mavlink.py``.
"""

from __future__ import annotations

import socket
import time
from collections.abc import Callable, Iterator
from typing import TypeVar

import pytest

from swarm_runtime.hardware.fake import FakeVehicle

mavsdk = pytest.importorskip("mavsdk")
from mavsdk.plugins.action import Action  # noqa: E402
from mavsdk.plugins.offboard import Offboard, VelocityBodyYawspeed  # noqa: E402
from mavsdk.plugins.param import Param  # noqa: E402
from mavsdk.plugins.telemetry import FlightMode, LandedState, Telemetry  # noqa: E402

T = TypeVar("T")


def _wait(pred: Callable[[], T], timeout: float, what: str) -> T:
    deadline = time.monotonic() + timeout
    while True:
        value = pred()
        if value:
            return value
        assert time.monotonic() < deadline, f"timed out after {timeout} s waiting for {what}"
        time.sleep(0.05)


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Client:
    """MAVSDK as a ground station (system 245, component 190) on one fake."""

    def __init__(self, port: int) -> None:
        config = mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION)
        self.mavsdk = mavsdk.Mavsdk(config)
        assert self.mavsdk.add_any_connection(f"udpout://127.0.0.1:{port}") == mavsdk.ConnectionResult.SUCCESS
        self.system = self.mavsdk.first_autopilot(5.0)
        assert self.system is not None, "MAVSDK found no autopilot"
        self.telemetry = Telemetry(self.system)
        self.action = Action(self.system)
        self.param = Param(self.system)
        self.offboard = Offboard(self.system)

    def close(self) -> None:
        self.mavsdk.destroy()


def _fly(autopilot: str) -> Iterator[tuple[FakeVehicle, Client]]:
    port = _free_port()
    fake = FakeVehicle(1, f"udpin:127.0.0.1:{port}", (0.0, 0.0, 0.0), seed=5, autopilot=autopilot)
    fake.start()
    client = None
    try:
        client = Client(port)
        yield fake, client
    finally:
        if client is not None:
            client.close()
        fake.stop()


@pytest.fixture
def px4() -> Iterator[tuple[FakeVehicle, Client]]:
    yield from _fly("px4")


@pytest.fixture
def copter() -> Iterator[tuple[FakeVehicle, Client]]:
    yield from _fly("ardupilot")


def _healthy(c: Client) -> bool:
    h = c.telemetry.health()
    return all(
        (
            h.is_gyrometer_calibration_ok,
            h.is_accelerometer_calibration_ok,
            h.is_magnetometer_calibration_ok,
            h.is_local_position_ok,
            h.is_global_position_ok,
            h.is_home_position_ok,
            h.is_armable,
        )
    )


def _take_off_offboard_land(fake: FakeVehicle, c: Client, altitude: float) -> None:
    """The flight both personalities fly: arm, takeoff, offboard body velocity, land."""
    tel = c.telemetry
    c.action.arm()
    _wait(tel.armed, 5.0, "armed")
    c.action.takeoff()
    _wait(tel.in_air, 5.0, "in_air")
    _wait(lambda: -tel.position_velocity_ned().position.down_m > altitude - 0.1, 10.0, f"{altitude} m")
    assert tel.landed_state() in (LandedState.IN_AIR, LandedState.TAKING_OFF)
    north = tel.position_velocity_ned().position.north_m
    c.offboard.set_velocity_body(VelocityBodyYawspeed(0.5, 0.0, 0.0, 0.0))
    c.offboard.start()  # at once, after one setpoint: accepted
    _wait(lambda: tel.flight_mode() == FlightMode.OFFBOARD, 5.0, "OFFBOARD")
    # heading north (yaw 0): body x is north
    _wait(lambda: tel.position_velocity_ned().position.north_m - north > 0.4, 8.0, "0.4 m along body x")
    pv = tel.position_velocity_ned()
    assert abs(pv.position.east_m) < 0.1 and pv.velocity.north_m_s > 0.3
    c.offboard.stop()
    c.action.land()
    _wait(lambda: tel.landed_state() == LandedState.ON_GROUND, 10.0, "on the ground")
    _wait(lambda: not tel.armed(), 8.0, "disarmed after landing")
    assert not fake.armed and fake.landed and fake.failsafes == 0
    battery = tel.battery()
    assert 14.0 < battery.voltage_v < 16.3 and 0.0 < battery.remaining_percent <= 100.0
    causes = [ch["cause"] for ch in fake.status()["changes"]]
    assert any(cause.startswith("COMPONENT_ARM_DISARM from 245/190 at 127.0.0.1:") for cause in causes), (
        causes
    )


def test_mavsdk_flies_the_fake_px4(px4) -> None:
    fake, c = px4
    _wait(lambda: _healthy(c), 10.0, "healthy and armable")
    assert (
        c.telemetry.flight_mode() == FlightMode.HOLD and c.telemetry.landed_state() == LandedState.ON_GROUND
    )
    c.action.set_takeoff_altitude(1.2)  # PARAM_SET MIS_TAKEOFF_ALT, answered as PX4 answers it
    assert c.param.get_param_float("MIS_TAKEOFF_ALT") == pytest.approx(1.2)
    assert fake.params.get("MIS_TAKEOFF_ALT") == pytest.approx(1.2)
    c.param.set_param_int("COM_OBL_RC_ACT", 5)  # INT32, bytewise
    assert c.param.get_param_int("COM_OBL_RC_ACT") == 5 and fake.params.get("COM_OBL_RC_ACT") == 5
    _take_off_offboard_land(fake, c, 1.2)
    modes = [ch["new"] for ch in fake.status()["changes"] if ch["kind"] == "mode"]
    assert modes[0] == "AUTO.TAKEOFF" and "OFFBOARD" in modes and modes[-1] == "AUTO.LAND", modes


def test_mavsdk_flies_the_fake_arducopter(copter) -> None:
    fake, c = copter
    _wait(lambda: _healthy(c), 10.0, "healthy and armable")
    assert c.telemetry.flight_mode() == FlightMode.STABILIZED
    assert c.param.get_param_float("GUID_TIMEOUT") == pytest.approx(3.0)
    assert c.param.get_param_int("LAND_SPEED") == 50  # INT16, C-cast: MAVSDK reads the type first
    c.param.set_param_int("BATT_FS_LOW_ACT", 1)
    assert fake.params.get("BATT_FS_LOW_ACT") == 1
    c.action.set_takeoff_altitude(1.0)  # stored by MAVSDK, sent as NAV_TAKEOFF's param7
    _take_off_offboard_land(fake, c, 1.0)  # MAVSDK's offboard is ArduCopter's GUIDED
    modes = [ch["new"] for ch in fake.status()["changes"] if ch["kind"] == "mode"]
    assert modes[:2] == ["GUIDED", "GUIDED (takeoff)"] and modes[-1] == "LAND", modes
