"""What the fake vehicle streams: each telemetry message built from its :class:`~.model.VehicleModel`.

Each ``send_*`` function takes the pymavlink ``MAVLink`` object to send on, the model and the time. The
encodings follow PX4's streams (``src/modules/mavlink/streams/*.hpp``) as MAVSDK reads them (the shared
notes' section 2): HEARTBEAT's base mode and system status, SYS_STATUS's sensor bits with
PREARM_CHECK, EXTENDED_SYS_STATE's landed state, BATTERY_STATUS's cells, HOME_POSITION.
"""

from __future__ import annotations

import math
from typing import Any

from swarm_runtime.hardware.autopilot_modes import copter_mode_number, px4_custom_mode

from .model import VehicleModel

__all__ = [
    "ORIGIN",
    "send_attitude",
    "send_autopilot_version",
    "send_battery_status",
    "send_extended_sys_state",
    "send_global_position",
    "send_heartbeat",
    "send_home_position",
    "send_local_position",
    "send_statustext",
    "send_sys_status",
]

#: The fake's geodetic origin (PX4 SITL's default, Zurich): lat, lon deg, AMSL m.
ORIGIN = (47.397742, 8.545594, 488.0)
_EARTH = 6378137.0
UINT16_MAX, INT16_MAX = 65535, 32767

_GYRO, _ACCEL, _MAG, _BARO, _GPS, _VISION = 1, 2, 4, 8, 32, 128
_RATE, _ATTITUDE, _YAW, _Z, _XY, _MOTORS = 1024, 2048, 4096, 8192, 16384, 32768
_BATTERY, _PREARM = 33554432, 268435456

_PX4_VERSION = (1 << 24) | (15 << 16) | (0 << 8) | 255  # v1.15.0 official
_COPTER_VERSION = (4 << 24) | (5 << 16) | (7 << 8) | 255  # 4.5.7 official
_CAP_PARAM_FLOAT, _CAP_COMMAND_INT, _CAP_BYTEWISE, _CAP_LOCAL_NED = 2, 8, 16, 128
_CAP_MAVLINK2, _CAP_C_CAST = 8192, 131072


def _centiamps(current: float) -> int:
    return max(-1, min(INT16_MAX, int(round(current * 100.0))))


def _t_ms(model: VehicleModel, now: float) -> int:
    return int((now - model.t0) * 1000.0) & 0xFFFFFFFF


def send_heartbeat(mav: Any, model: VehicleModel) -> None:
    """HEARTBEAT: custom mode enabled (+ armed; PX4 adds auto / guided / stabilize flags per mode);
    STANDBY disarmed, ACTIVE armed, CRITICAL armed in a failsafe."""
    base = 1 | (128 if model.armed else 0)
    mode = model.mode
    if model.px4:
        custom, autopilot = px4_custom_mode(mode), 12
        if mode.startswith("AUTO."):
            base |= 4 | 8 | 16
        elif mode in ("OFFBOARD", "POSCTL", "ALTCTL"):
            base |= 8 | 16 if mode == "OFFBOARD" else 16
        elif mode == "STABILIZED":
            base |= 16
    else:
        custom, autopilot = copter_mode_number(mode), 3
        base |= 8 if mode == "GUIDED" else 0
    state = (5 if model.in_failsafe else 4) if model.armed else 3
    mav.heartbeat_send(2, autopilot, base, custom, state)


def send_sys_status(mav: Any, model: VehicleModel, now: float) -> None:
    """SYS_STATUS: sensors present / enabled / healthy, PREARM_CHECK when it may arm, the battery."""
    gnss = model.estimator.aiding == "gnss"
    present = (
        _GYRO | _ACCEL | _MAG | _BARO | _RATE | _ATTITUDE | _YAW | _Z | _XY | _MOTORS | _BATTERY | _PREARM
    )
    if gnss:
        present |= _GPS
    elif not model.px4:
        present |= _VISION  # ArduPilot reports its visual odometry; PX4 sets no bit for it
    enabled = present & ~(0 if model.armed else _MOTORS)
    health = present & ~(_XY | _PREARM | _BATTERY)
    valid = model.position_valid(now)
    if valid:
        health |= _XY
    elif not gnss and not model.px4:
        health &= ~_VISION
    if model.prearm_problem(now) is None:
        health |= _PREARM
    if model.battery_level < 2:
        health |= _BATTERY
    b = model.battery
    mav.sys_status_send(
        present,
        enabled,
        health,
        200,
        int(b.voltage * 1000),
        _centiamps(b.current),
        int(round(b.remaining * 100)),
        0,
        0,
        0,
        0,
        0,
        0,
    )


def send_extended_sys_state(mav: Any, model: VehicleModel) -> None:
    """EXTENDED_SYS_STATE: VTOL undefined (0), the landed state."""
    mav.extended_sys_state_send(0, model.landed_state)


def send_local_position(mav: Any, model: VehicleModel, now: float, noise: tuple[float, float, float]) -> None:
    """LOCAL_POSITION_NED: its estimate (not the truth), with ``noise`` added."""
    pos, vel = model.estimate()
    mav.local_position_ned_send(_t_ms(model, now), *(p + n for p, n in zip(pos, noise, strict=True)), *vel)


def send_attitude(mav: Any, model: VehicleModel, now: float, yaw_noise: float) -> None:
    """ATTITUDE: level, its heading."""
    yaw = math.remainder(model.yaw + yaw_noise, 2.0 * math.pi)
    mav.attitude_send(_t_ms(model, now), 0.0, 0.0, yaw, 0.0, 0.0, model.yaw_rate)


def _geodetic(north: float, east: float, down: float) -> tuple[int, int, int]:
    lat0, lon0, alt0 = ORIGIN
    lat = lat0 + math.degrees(north / _EARTH)
    lon = lon0 + math.degrees(east / (_EARTH * math.cos(math.radians(lat0))))
    return int(round(lat * 1e7)), int(round(lon * 1e7)), int(round((alt0 - down) * 1000.0))


def send_global_position(mav: Any, model: VehicleModel, now: float) -> None:
    """GLOBAL_POSITION_INT from the estimate about :data:`ORIGIN` (only with GNSS)."""
    pos, vel = model.estimate()
    lat, lon, alt = _geodetic(*pos)
    hdg = int(round(math.degrees(model.yaw) % 360.0 * 100.0)) % 36000
    mav.global_position_int_send(
        _t_ms(model, now), lat, lon, alt, int(round(-pos[2] * 1000.0)),
        *(int(round(v * 100.0)) for v in vel), hdg,
    )  # fmt: skip


def send_home_position(mav: Any, model: VehicleModel) -> None:
    """HOME_POSITION: where it started, on the ground."""
    lat, lon, alt = _geodetic(*model.home)
    mav.home_position_send(lat, lon, alt, *model.home, (1.0, 0.0, 0.0, 0.0), 0.0, 0.0, 0.0)


def send_battery_status(mav: Any, model: VehicleModel) -> None:
    """BATTERY_STATUS: one pack, its cells, current, consumption, charge and charge state."""
    b = model.battery
    cell = int(round(b.cell_voltage * 1000.0))
    voltages = [cell] * min(b.cells, 10) + [UINT16_MAX] * (10 - min(b.cells, 10))
    state = {0: 1, 1: 2, 2: 3, 3: 4}[model.battery_level]
    mav.battery_status_send(
        0, 1, 1, INT16_MAX, voltages, _centiamps(b.current), int(b.consumed_mah), -1,
        int(round(b.remaining * 100)), 0, state,
    )  # fmt: skip


def send_autopilot_version(mav: Any, model: VehicleModel, system_id: int) -> None:
    """AUTOPILOT_VERSION: its capabilities, PX4's bytewise or ArduPilot's C-cast parameter encoding."""
    caps = _CAP_PARAM_FLOAT | _CAP_COMMAND_INT | _CAP_LOCAL_NED | _CAP_MAVLINK2
    caps |= _CAP_BYTEWISE if model.px4 else _CAP_C_CAST
    version = _PX4_VERSION if model.px4 else _COPTER_VERSION
    mav.autopilot_version_send(caps, version, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, system_id)


def send_statustext(mav: Any, severity: int, text: str, chunk_id: int) -> None:
    """STATUSTEXT, split into 50-byte chunks (``id``, ``chunk_seq``) when longer, as PX4 does."""
    data = text.encode("utf-8", "replace")
    if len(data) <= 50:
        mav.statustext_send(severity, data, 0, 0)
        return
    for seq, start in enumerate(range(0, len(data) + 1, 50)):
        mav.statustext_send(severity, data[start : start + 50], chunk_id, seq)
