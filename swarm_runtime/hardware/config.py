"""The hardware file: where a flight's poses come from, where its commands go, and which vehicle each
scenario drone is.

A hardware file is TOML, validated like a scenario: the first bad field raises
:class:`~swarm_runtime.errors.ScenarioError` naming its dotted path (``sink.kind``, ``drones[1].endpoint``,
``supervisor.pose_timeout``...); the CLI exits 2 on it. Built-in files ship as package data
(``swarm_runtime/hardware/files/*.toml``) and are named without a path (``fake-mavlink``).

File format::

    name = "my-lab"                 # defaults to the file stem
    description = "one line"

    [source]                        # where poses come from
    kind = "mocap"                  # "mocap" | "mavlink" (the vehicles' own estimates)
    system = "optitrack"            # mocap: a motioncapture backend: vicon | optitrack | qualisys | vrpn | mock,
    #                               # or "fake": the fake vehicles' own stream (options port, host)
    options = { hostname = "192.168.1.10" }   # mocap: strings, passed to motioncapture.connect

    [sink]                          # where commands go
    kind = "crazyflie"              # "crazyflie" | "mavlink"
    extpos = true                   # crazyflie: forward each mocap pose to the drone (extpos.send_extpose)

    [mavlink]                       # a mavlink source or sink (one connection per endpoint serves both)
    autopilot = "px4"               # "px4" (OFFBOARD) | "ardupilot" (GUIDED)
    gcs_system_id = 255             # our own MAVLink system id
    frame = "body_ned"              # or "local_ned" (rotated here by the vehicle's yaw; see hardware.mavlink)
    setpoint_rate = 50.0            # Hz of the setpoint stream (its own thread, whatever the tick's jitter)
    stall_timeout = 0.5             # s without a command from the world: the stream stops (the autopilot's
                                    # own failsafe takes over)
    forward_mocap = "off"           # "odometry" | "vision": each mocap pose into PX4's estimator (EKF2)
    battery_cells = 0               # cells per battery (0: unknown; for battery_land's V/cell from a pack)

    [mocap_to_room]                 # mocap source: p_room = Rz(yaw) A p_mocap + translation
    yaw_deg = 0.0                   # room angle of the mocap x axis, deg counter-clockwise
    translation = [0.0, 0.0, 0.0]   # room position of the mocap origin, m
    axes = "z-up"                   # or "y-up" (OptiTrack Motive's default)

    [supervisor]                    # SupervisorLimits; every field optional
    pose_timeout = 0.3
    on_vehicle_lost = "hold"        # "hold" | "land-all" | "continue": the others, when one leaves the run
    battery_land = { v_per_cell = 3.3 }   # and/or percent = 10; {} switches it off
    height_band = 0.5               # m about takeoff_altitude ...
    height_band_time = 1.0          # ... for longer than this, s: a vehicle event
    send_fail_limit = 10            # failed setpoint sends in a row: a vehicle event

    [[drones]]                      # one per scenario drone, every one of them
    id = 0                          # the scenario's drone id
    body = "cf1"                    # mocap source: the rigid body's name
    uri = "radio://0/80/2M/E7E7E7E7E7"   # crazyflie sink: the link URI
    system_id = 1                   # mavlink: the vehicle's MAVLink system id
    endpoint = "udpout:127.0.0.1:14600"  # mavlink: the pymavlink connection string we open
    origin = [0.0, 0.0]             # mavlink source: room position of the vehicle's NED origin, m
    north_deg = 0.0                 # mavlink source: room angle of north, deg counter-clockwise

A field a drone's backends do not use (a ``uri`` with a mavlink sink) is an error: a file says only what
is flown.

This module is the reader and validator of the file; the types it builds are :mod:`.config_types`'s
(re-exported here). Neither imports a backend. Which backend a ``kind`` names is
:mod:`swarm_runtime.hardware.registry`'s business (:func:`~swarm_runtime.hardware.registry.build_source`,
:func:`~swarm_runtime.hardware.registry.build_sink`).
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Mapping
from importlib import resources
from typing import Any

from swarm_runtime.errors import ScenarioError
from swarm_runtime.scenario import fields
from swarm_runtime.scenario.toml_io import loads_toml, naming_source, read_named_or_file

from .base import ON_VEHICLE_LOST, BatteryLimit, SupervisorLimits
from .config_types import (
    AUTOPILOTS,
    ENDPOINT_KINDS,
    FORWARD_MOCAP,
    MAVLINK_FRAMES,
    MOCAP_SYSTEMS,
    SINK_KINDS,
    SOURCE_KINDS,
    DroneHardware,
    HardwareConfig,
    MavlinkConfig,
    SinkConfig,
    SourceConfig,
)
from .conversions import AXES, NedOrigin, RoomTransform

__all__ = [
    "AUTOPILOTS",
    "FORWARD_MOCAP",
    "MAVLINK_FRAMES",
    "MOCAP_SYSTEMS",
    "SINK_KINDS",
    "SOURCE_KINDS",
    "DroneHardware",
    "HardwareConfig",
    "MavlinkConfig",
    "SinkConfig",
    "SourceConfig",
    "builtin_hardware_names",
    "hardware_from_map",
    "hardware_from_toml",
    "load_hardware",
]


_MAX_FILE_BYTES = 1024 * 1024
_TOP_FIELDS = ("name", "description", "source", "sink", "mavlink", "mocap_to_room", "supervisor", "drones")
_SOURCE_FIELDS = ("kind", "system", "options")
_SINK_FIELDS = ("kind", "extpos")
_MAVLINK_FIELDS = (
    "autopilot", "gcs_system_id", "frame", "setpoint_rate", "stall_timeout", "forward_mocap", "battery_cells"
)  # fmt: skip
_TRANSFORM_FIELDS = ("yaw_deg", "translation", "axes")
_SUPERVISOR_FIELDS = tuple(f.name for f in dataclasses.fields(SupervisorLimits))
_DRONE_FIELDS = ("id", "body", "uri", "system_id", "endpoint", "origin", "north_deg")


# ---------------------------------------------------------------------------------------------- loading


def builtin_hardware_names() -> list[str]:
    """Names of the built-in hardware files, sorted."""
    directory = resources.files("swarm_runtime.hardware").joinpath("files")
    if not directory.is_dir():
        return []
    return sorted(p.name[: -len(".toml")] for p in directory.iterdir() if p.name.endswith(".toml"))


def load_hardware(name_or_path: str) -> HardwareConfig:
    """Load a built-in hardware file by name or a hardware file by path.

    A string without a path separator that does not end in ``.toml`` and names a built-in is that
    built-in; anything else is a path. A file without ``name`` is named after its stem.

    Raises
    ------
    ScenarioError
        ``field="hardware"`` if no such built-in or file exists or it cannot be read; else naming the
        first bad field.
    """
    content, source, default_name = read_named_or_file(
        name_or_path,
        field="hardware",
        noun="hardware file",
        file_noun="hardware file",
        names=builtin_hardware_names(),
        builtin=lambda name: resources.files("swarm_runtime.hardware").joinpath("files", f"{name}.toml"),
        max_bytes=_MAX_FILE_BYTES,
    )
    return hardware_from_toml(content, source, default_name=default_name)


def hardware_from_toml(
    text: str, source: str = "<string>", *, default_name: str | None = None
) -> HardwareConfig:
    """Parse and validate a hardware file's TOML text (see :func:`hardware_from_map`)."""
    return hardware_from_map(loads_toml(text, source), source, default_name=default_name)


def hardware_from_map(
    data: Mapping[str, Any], source: str = "<map>", *, default_name: str | None = None
) -> HardwareConfig:
    """Validate a hardware map (the TOML structure) and build the :class:`HardwareConfig`.

    Raises
    ------
    ScenarioError
        On the first invalid, unknown or missing field, naming it (a real file's name is appended to
        the reason).
    """
    with naming_source(source):
        return _parse(data, default_name)


def _parse(data: Mapping[str, Any], default_name: str | None) -> HardwareConfig:
    fields.table(data, "", _TOP_FIELDS)
    if "name" in data:
        name = fields.string(data["name"], "name")
        if not name.strip():
            raise ScenarioError("name", "must not be empty")
    elif default_name is not None:
        name = default_name
    else:
        raise ScenarioError("name", "missing")
    description = fields.string(data.get("description", ""), "description")
    for required in ("source", "sink"):
        if required not in data:
            raise ScenarioError(required, "missing")
    source = _source(data["source"])
    sink = _sink(data["sink"])
    if "drones" not in data:
        raise ScenarioError("drones", "missing")
    if sink.kind == "crazyflie" and source.kind != "mocap":
        raise ScenarioError("sink.kind", 'a "crazyflie" sink needs source.kind = "mocap"')
    uses_mavlink = "mavlink" in (source.kind, sink.kind)
    if "mavlink" in data and not uses_mavlink:
        raise ScenarioError("mavlink", "only used with a mavlink source or sink")
    mavlink = _mavlink(data.get("mavlink", {}))
    if mavlink.forward_mocap != "off" and (source.kind != "mocap" or sink.kind != "mavlink"):
        raise ScenarioError(
            "mavlink.forward_mocap", 'only used with source.kind = "mocap" and sink.kind = "mavlink"'
        )
    if "mocap_to_room" in data and source.kind != "mocap":
        raise ScenarioError("mocap_to_room", 'only used with source.kind = "mocap"')
    transform = _transform(data.get("mocap_to_room", {}))
    supervisor = _supervisor(data.get("supervisor", {}))
    drones = _drones(data["drones"], source, sink)
    return HardwareConfig(
        name=name,
        description=description,
        source=source,
        sink=sink,
        mavlink=mavlink,
        mocap_to_room=transform,
        supervisor=supervisor,
        drones=drones,
    )


def _fake_mocap_options(options: dict[str, str]) -> None:
    """``system = "fake"``: ``port`` (a loopback UDP port, as a string) and optionally ``host``."""
    for key in options:
        if key not in ("port", "host"):
            raise ScenarioError(f"source.options.{key}", 'unknown for system = "fake"; known: port, host')
    port = options.get("port")
    if port is None:
        raise ScenarioError(
            "source.options.port", 'missing: system = "fake" needs the UDP port the fakes send to'
        )
    if not port.isdigit() or not 1 <= int(port) <= 65535:
        raise ScenarioError("source.options.port", f"must be a port number 1..65535 (a string), got {port!r}")
    if options.get("host", "127.0.0.1") not in ("127.0.0.1", "localhost"):
        raise ScenarioError(
            "source.options.host", f"a fake mocap stream is loopback only, got {options['host']!r}"
        )


def _source(value: Any) -> SourceConfig:
    fields.table(value, "source", _SOURCE_FIELDS)
    if "kind" not in value:
        raise ScenarioError("source.kind", "missing")
    kind = fields.choice(value["kind"], "source.kind", SOURCE_KINDS)
    if kind != "mocap":
        for key in ("system", "options"):
            if key in value:
                raise ScenarioError(f"source.{key}", 'only used with source.kind = "mocap"')
        return SourceConfig(kind=kind)
    if "system" not in value:
        raise ScenarioError("source.system", f"missing; one of {', '.join(MOCAP_SYSTEMS)}")
    system = fields.choice(value["system"], "source.system", MOCAP_SYSTEMS)
    options = fields.mapping(value.get("options", {}), "source.options")
    pairs = []
    for key, option in options.items():
        pairs.append((key, fields.string(option, fields.join("source.options", key))))
    if system == "fake":
        _fake_mocap_options(dict(pairs))
    return SourceConfig(kind=kind, system=system, options=tuple(sorted(pairs)))


def _sink(value: Any) -> SinkConfig:
    fields.table(value, "sink", _SINK_FIELDS)
    if "kind" not in value:
        raise ScenarioError("sink.kind", "missing")
    kind = fields.choice(value["kind"], "sink.kind", SINK_KINDS)
    if "extpos" in value and kind != "crazyflie":
        raise ScenarioError("sink.extpos", 'only used with sink.kind = "crazyflie"')
    extpos = fields.boolean(value.get("extpos", True), "sink.extpos")
    return SinkConfig(kind=kind, extpos=extpos)


def _mavlink(value: Any) -> MavlinkConfig:
    fields.table(value, "mavlink", _MAVLINK_FIELDS)
    autopilot = fields.choice(value.get("autopilot", "px4"), "mavlink.autopilot", AUTOPILOTS)
    gcs = fields.integer(value.get("gcs_system_id", 255), "mavlink.gcs_system_id", 1)
    if gcs > 255:
        raise ScenarioError("mavlink.gcs_system_id", f"must be <= 255, got {gcs}")
    frame = fields.choice(value.get("frame", "body_ned"), "mavlink.frame", MAVLINK_FRAMES)
    rate = fields.positive(value.get("setpoint_rate", 50.0), "mavlink.setpoint_rate", " Hz")
    if not 2.0 < rate <= 500.0:
        raise ScenarioError(
            "mavlink.setpoint_rate", f"must be > 2 Hz (PX4's minimum) and <= 500, got {rate:g}"
        )
    stall = fields.positive(value.get("stall_timeout", 0.5), "mavlink.stall_timeout", " s")
    forward = fields.choice(value.get("forward_mocap", "off"), "mavlink.forward_mocap", FORWARD_MOCAP)
    cells = fields.integer(value.get("battery_cells", 0), "mavlink.battery_cells", 0)
    return MavlinkConfig(
        autopilot=autopilot,
        gcs_system_id=gcs,
        frame=frame,
        setpoint_rate=rate,
        stall_timeout=stall,
        forward_mocap=forward,
        battery_cells=cells,
    )


def _transform(value: Any) -> RoomTransform:
    fields.table(value, "mocap_to_room", _TRANSFORM_FIELDS)
    yaw = math.radians(fields.number(value.get("yaw_deg", 0.0), "mocap_to_room.yaw_deg"))
    translation = fields.vector(
        value.get("translation", [0.0, 0.0, 0.0]), "mocap_to_room.translation", 3, "a vector [x, y, z]"
    )
    axes = fields.choice(value.get("axes", "z-up"), "mocap_to_room.axes", AXES)
    return RoomTransform(yaw=yaw, translation=(translation[0], translation[1], translation[2]), axes=axes)


def _supervisor(value: Any) -> SupervisorLimits:
    fields.table(value, "supervisor", _SUPERVISOR_FIELDS)
    values: dict[str, Any] = {}
    for key in _SUPERVISOR_FIELDS:
        if key not in value:
            continue
        name = f"supervisor.{key}"
        if key == "geofence_margin":
            values[key] = fields.non_negative(value[key], name, " m")
        elif key == "on_vehicle_lost":
            values[key] = fields.choice(value[key], name, ON_VEHICLE_LOST)
        elif key == "battery_land":
            values[key] = _battery_land(value[key], name)
        elif key == "send_fail_limit":
            values[key] = fields.integer(value[key], name, 1)
        else:
            values[key] = fields.positive(value[key], name, " m/s" if key == "max_speed" else "")
    limits = SupervisorLimits(**values)
    if limits.altitude_tolerance >= limits.takeoff_altitude:
        raise ScenarioError(
            "supervisor.altitude_tolerance",
            f"must be < takeoff_altitude ({limits.takeoff_altitude}), got {limits.altitude_tolerance}",
        )
    return limits


def _battery_land(value: Any, name: str) -> BatteryLimit:
    fields.table(value, name, ("v_per_cell", "percent"))
    v = value.get("v_per_cell")
    pct = value.get("percent")
    if v is not None:
        v = fields.positive(v, f"{name}.v_per_cell", " V")
        if v > 5.0:
            raise ScenarioError(f"{name}.v_per_cell", f"a cell's voltage, at most 5 V, got {v:g}")
    if pct is not None:
        pct = fields.non_negative(pct, f"{name}.percent", " %")
        if pct > 100.0:
            raise ScenarioError(f"{name}.percent", f"must be <= 100, got {pct:g}")
    return BatteryLimit(v_per_cell=v, percent=pct)


def _endpoint(value: Any, name: str) -> str:
    text = fields.string(value, name)
    if text.startswith("/dev/"):
        device, _, baud = text.partition(",")
        if baud and not baud.isdigit():
            raise ScenarioError(name, f"serial baud rate must be an integer, got {baud!r}")
        return text
    kind, _, rest = text.partition(":")
    host, _, port = rest.rpartition(":")
    host_ok = re.fullmatch(r"[A-Za-z0-9_.-]+", host) is not None
    if kind not in ENDPOINT_KINDS or not host_ok or not port.isdigit() or not 1 <= int(port) <= 65535:
        raise ScenarioError(
            name,
            f"expected a pymavlink connection string KIND:HOST:PORT (KIND one of {', '.join(ENDPOINT_KINDS)})"
            f" or a serial device /dev/...[,BAUD]; got {text!r}",
        )
    return text


def _drones(value: Any, source: SourceConfig, sink: SinkConfig) -> tuple[DroneHardware, ...]:
    if not isinstance(value, list) or not value:
        raise ScenarioError("drones", f"expected a non-empty array of tables, got {fields.show(value)}")
    uses_mavlink = "mavlink" in (source.kind, sink.kind)
    used = {
        "body": source.kind == "mocap",
        "uri": sink.kind == "crazyflie",
        "system_id": uses_mavlink,
        "endpoint": uses_mavlink,
        "origin": source.kind == "mavlink",
        "north_deg": source.kind == "mavlink",
    }
    why = {
        "body": 'source.kind = "mocap"',
        "uri": 'sink.kind = "crazyflie"',
        "system_id": "a mavlink source or sink",
        "endpoint": "a mavlink source or sink",
        "origin": 'source.kind = "mavlink"',
        "north_deg": 'source.kind = "mavlink"',
    }
    required = ("body", "uri", "system_id", "endpoint")
    out: list[DroneHardware] = []
    seen: dict[str, dict[Any, int]] = {"id": {}, "body": {}, "uri": {}, "vehicle": {}}
    for i, entry in enumerate(value):
        prefix = f"drones[{i}]"
        fields.table(entry, prefix, _DRONE_FIELDS)
        for key in entry:
            if key != "id" and not used[key]:
                raise ScenarioError(f"{prefix}.{key}", f"only used with {why[key]}")
        if "id" not in entry:
            raise ScenarioError(f"{prefix}.id", "missing")
        for key in required:
            if used[key] and key not in entry:
                raise ScenarioError(f"{prefix}.{key}", f"missing (needed with {why[key]})")
        drone_id = fields.integer(entry["id"], f"{prefix}.id", 0)
        body = fields.string(entry["body"], f"{prefix}.body") if "body" in entry else None
        if body is not None and not body:
            raise ScenarioError(f"{prefix}.body", "must not be empty")
        uri = fields.string(entry["uri"], f"{prefix}.uri") if "uri" in entry else None
        if uri is not None and not re.fullmatch(r"(radio|usb|udp|debug)://\S+", uri):
            raise ScenarioError(
                f"{prefix}.uri",
                f"expected a Crazyflie link URI (radio://..., usb://..., udp://...), got {uri!r}",
            )
        system_id = None
        if "system_id" in entry:
            system_id = fields.integer(entry["system_id"], f"{prefix}.system_id", 1)
            if system_id > 255:
                raise ScenarioError(f"{prefix}.system_id", f"must be <= 255, got {system_id}")
        endpoint = _endpoint(entry["endpoint"], f"{prefix}.endpoint") if "endpoint" in entry else None
        origin_xy = fields.point(entry.get("origin", [0.0, 0.0]), f"{prefix}.origin")
        north = math.radians(fields.number(entry.get("north_deg", 0.0), f"{prefix}.north_deg"))
        for group, key, name in (
            ("id", drone_id, "id"),
            ("body", body, "body"),
            ("uri", uri, "uri"),
            ("vehicle", (endpoint, system_id) if endpoint else None, "system_id"),
        ):
            if key is None:
                continue
            if key in seen[group]:
                what = "endpoint and system_id" if group == "vehicle" else name
                raise ScenarioError(f"{prefix}.{name}", f"same {what} as drones[{seen[group][key]}]")
            seen[group][key] = i
        out.append(
            DroneHardware(
                id=drone_id,
                body=body,
                uri=uri,
                system_id=system_id,
                endpoint=endpoint,
                origin=NedOrigin(x=origin_xy[0], y=origin_xy[1], north=north),
            )
        )
    return tuple(out)
