"""The hardware file: built-ins load, every bad field is named, the mapping is checked against a scenario."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from swarm_runtime.errors import ScenarioError
from swarm_runtime.hardware.base import DryRunSink, SupervisorLimits
from swarm_runtime.hardware.config import (
    builtin_hardware_names,
    hardware_from_map,
    hardware_from_toml,
    load_hardware,
)
from swarm_runtime.hardware.registry import build_sink
from swarm_runtime.scenario import load_scenario


def _mavlink_map(**over):
    data = {
        "source": {"kind": "mavlink"},
        "sink": {"kind": "mavlink"},
        "drones": [
            {"id": 0, "system_id": 1, "endpoint": "udpout:127.0.0.1:14600"},
            {"id": 1, "system_id": 2, "endpoint": "udpout:127.0.0.1:14601"},
        ],
    }
    data.update(over)
    return data


def _mocap_map(**over):
    data = {
        "source": {"kind": "mocap", "system": "mock", "options": {"rigid_bodies": "cf1(0,0,0,1,0,0,0)"}},
        "sink": {"kind": "crazyflie"},
        "drones": [{"id": 0, "body": "cf1", "uri": "radio://0/80/2M/E7E7E7E7E7"}],
    }
    data.update(over)
    return data


def test_builtins_load() -> None:
    names = builtin_hardware_names()
    assert {"fake-mavlink", "crazyflie-optitrack", "px4-mocap"} <= set(names)
    for name in names:
        hw = load_hardware(name)
        assert hw.name == name and hw.drones
    fake = load_hardware("fake-mavlink")
    assert (fake.source.kind, fake.sink.kind) == ("mavlink", "mavlink")
    assert [(d.id, d.system_id, d.endpoint) for d in fake.drones] == [
        (i, i + 1, f"udpout:127.0.0.1:{14600 + i}") for i in range(3)
    ]
    assert fake.supervisor == SupervisorLimits(takeoff_altitude=1.0, takeoff_time=8.0)
    fake.check_against(load_scenario("paper-validation"))


def test_a_file_by_path_is_named_after_its_stem(tmp_path: Path) -> None:
    path = tmp_path / "lab.toml"
    path.write_text(
        '[source]\nkind = "mocap"\nsystem = "optitrack"\noptions = { hostname = "10.0.0.2" }\n'
        '[sink]\nkind = "crazyflie"\nextpos = false\n'
        '[mocap_to_room]\nyaw_deg = 90\ntranslation = [1, 2, 0]\naxes = "y-up"\n'
        "[supervisor]\npose_timeout = 0.5\nmax_speed = 0.4\n"
        '[[drones]]\nid = 0\nbody = "cf1"\nuri = "radio://0/80/2M/E7E7E7E7E7"\n'
    )
    hw = load_hardware(str(path))
    assert hw.name == "lab"
    assert hw.source.options_map == {"hostname": "10.0.0.2"} and hw.source.system == "optitrack"
    assert hw.sink.extpos is False
    assert hw.mocap_to_room.yaw == pytest.approx(math.pi / 2)
    assert hw.mocap_to_room.translation == (1.0, 2.0, 0.0) and hw.mocap_to_room.axes == "y-up"
    assert hw.supervisor.pose_timeout == 0.5 and hw.supervisor.max_speed == 0.4
    assert hw.supervisor.land_after == SupervisorLimits().land_after


def test_mavlink_origin_placement() -> None:
    data = _mavlink_map()
    data["drones"][1].update(origin=[2.0, -1.0], north_deg=90.0)
    hw = hardware_from_map(data, default_name="x")
    assert hw.drone(0).origin.x == 0.0 and hw.drone(0).origin.north == 0.0
    assert (hw.drone(1).origin.x, hw.drone(1).origin.y) == (2.0, -1.0)
    assert hw.drone(1).origin.north == pytest.approx(math.pi / 2)


def _drones_with(i: int, **entry):
    data = _mavlink_map()
    data["drones"][i] = {**data["drones"][i], **entry}
    return data


@pytest.mark.parametrize(
    ("data", "field"),
    [
        (_mavlink_map(colour="red"), "colour"),
        (_mavlink_map(source={"kind": "lidar"}), "source.kind"),
        (_mavlink_map(source={}), "source.kind"),
        (_mavlink_map(source={"kind": "mavlink", "system": "vicon"}), "source.system"),
        (_mocap_map(source={"kind": "mocap"}), "source.system"),
        (_mocap_map(source={"kind": "mocap", "system": "nokov"}), "source.system"),
        (
            _mocap_map(source={"kind": "mocap", "system": "vicon", "options": {"hostname": 1}}),
            "source.options.hostname",
        ),
        (_mavlink_map(sink={"kind": "ros"}), "sink.kind"),
        (_mavlink_map(sink={"kind": "mavlink", "extpos": True}), "sink.extpos"),
        (_mocap_map(sink={"kind": "crazyflie", "extpos": "yes"}), "sink.extpos"),
        (_mavlink_map(sink={"kind": "crazyflie"}), "sink.kind"),
        (_mavlink_map(mavlink={"autopilot": "inav"}), "mavlink.autopilot"),
        (_mavlink_map(mavlink={"gcs_system_id": 256}), "mavlink.gcs_system_id"),
        (_mavlink_map(mavlink={"frame": "body_offset_ned"}), "mavlink.frame"),
        (_mocap_map(mavlink={"autopilot": "px4"}), "mavlink"),
        (_mavlink_map(mocap_to_room={"yaw_deg": 3}), "mocap_to_room"),
        (_mocap_map(mocap_to_room={"yaw_deg": "north"}), "mocap_to_room.yaw_deg"),
        (_mocap_map(mocap_to_room={"translation": [1, 2]}), "mocap_to_room.translation"),
        (_mocap_map(mocap_to_room={"axes": "x-up"}), "mocap_to_room.axes"),
        (_mavlink_map(supervisor={"pose_timeout": 0}), "supervisor.pose_timeout"),
        (_mavlink_map(supervisor={"geofence_margin": -1}), "supervisor.geofence_margin"),
        (_mavlink_map(supervisor={"max_speed": -0.1}), "supervisor.max_speed"),
        (_mavlink_map(supervisor={"takeoff_altitude": 0.1}), "supervisor.altitude_tolerance"),
        (_mavlink_map(supervisor={"timeout": 1}), "supervisor.timeout"),
        (_mavlink_map(supervisor={"on_vehicle_lost": "panic"}), "supervisor.on_vehicle_lost"),
        (_mavlink_map(supervisor={"battery_land": 3.3}), "supervisor.battery_land"),
        (_mavlink_map(supervisor={"battery_land": {"volts": 3.3}}), "supervisor.battery_land.volts"),
        (
            _mavlink_map(supervisor={"battery_land": {"v_per_cell": 14.8}}),
            "supervisor.battery_land.v_per_cell",
        ),
        (_mavlink_map(supervisor={"battery_land": {"percent": 120}}), "supervisor.battery_land.percent"),
        (_mavlink_map(supervisor={"height_band": 0}), "supervisor.height_band"),
        (_mavlink_map(supervisor={"send_fail_limit": 0}), "supervisor.send_fail_limit"),
        (_mavlink_map(supervisor={"send_fail_limit": 2.5}), "supervisor.send_fail_limit"),
        (_mavlink_map(mavlink={"setpoint_rate": 1.0}), "mavlink.setpoint_rate"),
        (_mavlink_map(mavlink={"stall_timeout": 0}), "mavlink.stall_timeout"),
        (_mavlink_map(mavlink={"forward_mocap": "bridge"}), "mavlink.forward_mocap"),
        (_mavlink_map(mavlink={"forward_mocap": "odometry"}), "mavlink.forward_mocap"),  # no mocap source
        (_mavlink_map(mavlink={"battery_cells": -1}), "mavlink.battery_cells"),
        (_mavlink_map(drones=[]), "drones"),
        (_mavlink_map(drones={"id": 0}), "drones"),
        (_drones_with(0, id=-1), "drones[0].id"),
        (_drones_with(1, id=0), "drones[1].id"),
        (_drones_with(1, system_id=0), "drones[1].system_id"),
        (_drones_with(1, system_id=300), "drones[1].system_id"),
        (_drones_with(1, endpoint="udpout:127.0.0.1:14600", system_id=1), "drones[1].system_id"),
        (_drones_with(0, endpoint="udp://127.0.0.1:1"), "drones[0].endpoint"),
        (_drones_with(0, endpoint="udpin:127.0.0.1:70000"), "drones[0].endpoint"),
        (_drones_with(0, uri="radio://0/80/2M"), "drones[0].uri"),
        (_drones_with(0, body="cf1"), "drones[0].body"),
        (_drones_with(0, origin=[1, 2, 3]), "drones[0].origin"),
        (_drones_with(0, north_deg=math.inf), "drones[0].north_deg"),
        (_drones_with(0, speed=1), "drones[0].speed"),
        (_mavlink_map(drones=[{"id": 0, "system_id": 1}]), "drones[0].endpoint"),
        (_mocap_map(drones=[{"id": 0, "uri": "radio://0/80/2M/E7E7E7E7E7"}]), "drones[0].body"),
        (_mocap_map(drones=[{"id": 0, "body": "cf1"}]), "drones[0].uri"),
        (
            _mocap_map(drones=[{"id": 0, "body": "cf1", "uri": "usb://0", "origin": [0, 0]}]),
            "drones[0].origin",
        ),
        (
            _mocap_map(
                drones=[{"id": 0, "body": "a", "uri": "usb://0"}, {"id": 1, "body": "a", "uri": "usb://1"}]
            ),
            "drones[1].body",
        ),
        (
            _mocap_map(
                drones=[{"id": 0, "body": "a", "uri": "usb://0"}, {"id": 1, "body": "b", "uri": "usb://0"}]
            ),
            "drones[1].uri",
        ),
    ],
)
def test_a_bad_field_is_named(data, field: str) -> None:
    with pytest.raises(ScenarioError) as info:
        hardware_from_map(data, default_name="x")
    assert info.value.field == field, info.value


def test_missing_name_without_a_default_and_bad_toml() -> None:
    with pytest.raises(ScenarioError) as info:
        hardware_from_map(_mavlink_map())
    assert info.value.field == "name"
    with pytest.raises(ScenarioError) as info:
        hardware_from_toml("[source\nkind=1", "<s>")
    assert info.value.field == "<toml>"


def test_no_such_file_or_builtin(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError) as info:
        load_hardware("no-such-lab")
    assert info.value.field == "hardware" and "fake-mavlink" in info.value.reason
    with pytest.raises(ScenarioError) as info:
        load_hardware(str(tmp_path / "missing.toml"))
    assert info.value.field == "hardware"
    bad = tmp_path / "bad.toml"
    bad.write_text(
        '[source]\nkind = "mavlink"\n[sink]\nkind = "mavlink"\n[[drones]]\nid = 0\nsystem_id = 1\nendpoint = "x"\n'
    )
    with pytest.raises(ScenarioError) as info:
        load_hardware(str(bad))
    assert info.value.field == "drones[0].endpoint" and str(bad) in info.value.reason


def test_check_against_names_the_unmapped_drone_and_the_extra_entry() -> None:
    scenario = load_scenario("paper-validation")  # drones 0, 1, 2
    two = hardware_from_map(_mavlink_map(), default_name="two")
    with pytest.raises(ScenarioError) as info:
        two.check_against(scenario)
    assert info.value.field == "drones" and "drone 2" in info.value.reason
    data = _mavlink_map()
    data["drones"] += [
        {"id": 2, "system_id": 3, "endpoint": "udpout:127.0.0.1:14602"},
        {"id": 7, "system_id": 8, "endpoint": "udpout:127.0.0.1:14607"},
    ]
    extra = hardware_from_map(data, default_name="extra")
    with pytest.raises(ScenarioError) as info:
        extra.check_against(scenario)
    assert info.value.field == "drones[3].id"
    with pytest.raises(ScenarioError):
        build_sink(two, scenario)


def test_dry_run_sink_sends_nothing_and_counts() -> None:
    hw = load_hardware("fake-mavlink")
    sink = build_sink(hw, load_scenario("paper-validation"), None, dry_run=True)
    assert isinstance(sink, DryRunSink)
    sink.start()
    sink.arm_and_takeoff([0, 1, 2], 1.0, 5.0)
    sink.send_velocity(1, 0.2, 0.0, 0.1)
    sink.hover(0)
    assert sink.links_up() == {0: True, 1: True, 2: True}
    assert sink.calls["send_velocity"] == 1 and sink.calls["arm_and_takeoff"] == 1
    assert sink.last_velocity == {1: (0.2, 0.0, 0.1)}


def test_the_vehicle_watch_and_stream_fields() -> None:
    from swarm_runtime.hardware.base import BatteryLimit

    hw = hardware_from_map(
        _mavlink_map(
            supervisor={"on_vehicle_lost": "land-all", "battery_land": {"percent": 20}, "send_fail_limit": 4},
            mavlink={"setpoint_rate": 30.0, "stall_timeout": 0.4, "battery_cells": 3},
        ),
        default_name="t",
    )
    assert hw.supervisor.on_vehicle_lost == "land-all" and hw.supervisor.send_fail_limit == 4
    assert hw.supervisor.battery_land == BatteryLimit(v_per_cell=None, percent=20.0)
    assert (hw.mavlink.setpoint_rate, hw.mavlink.stall_timeout, hw.mavlink.battery_cells) == (30.0, 0.4, 3)
    off = hardware_from_map(_mavlink_map(supervisor={"battery_land": {}}), default_name="t")
    assert off.supervisor.battery_land.breached(2.0, 0.0) is None
    default = load_hardware("fake-mavlink").supervisor
    assert default.on_vehicle_lost == "hold" and default.battery_land.v_per_cell == 3.3
    assert load_hardware("px4-mocap").mavlink.forward_mocap == "odometry"


def test_the_registry_names_what_is_unknown_and_what_is_there() -> None:
    from swarm_runtime.hardware import registry
    from swarm_runtime.hardware.base import HardwareError
    from swarm_runtime.hardware.config import SINK_KINDS, SOURCE_KINDS

    assert set(registry.SOURCES) == set(SOURCE_KINDS) and set(registry.SINKS) == set(SINK_KINDS)
    with pytest.raises(HardwareError, match=r"sink 'ros': unknown or not installed: .*; available: mavlink"):
        registry.backend("sink", "ros")
    assert registry.backend("source", "mavlink").__name__ == "MavlinkVehicles"
    assert "mocap" in registry.available("source")


def test_the_hardware_file_imports_no_backend() -> None:
    import subprocess
    import sys

    code = (
        "import sys; import swarm_runtime.hardware.config as c; c.load_hardware('fake-mavlink');"
        "bad = [m for m in ('swarm_runtime.hardware.mavlink', 'swarm_runtime.hardware.mocap',"
        " 'swarm_runtime.hardware.crazyflie', 'swarm_runtime.hardware.registry', 'pymavlink') if m in sys.modules];"
        "print(bad); sys.exit(1 if bad else 0)"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stdout + done.stderr
