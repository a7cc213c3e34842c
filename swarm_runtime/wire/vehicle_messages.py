"""The ``world/vehicles`` message (hardware mode): what each vehicle reports about itself and what actually
left for it, as of a tick. The world publishes it at the tick rate; the recorder records it; Foxglove plots
it (mode, armed, battery, the setpoint stream).

A map ``{"tick", "t", "vehicles": [{"id": int, ...}, ...]}``; a vehicle row holds only what is known (a
field the vehicle has not reported, or its backend does not read, is absent, never null). Decoding is as
strict as :mod:`swarm_runtime.wire.messages`: a wrong type, a non-finite number or an unknown ``landed``
value raises :class:`~swarm_runtime.errors.DecodeError` naming the field.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

import msgpack

from swarm_runtime.errors import DecodeError

__all__ = [
    "KIND",
    "LANDED_STATES",
    "SCHEMA",
    "VehicleReport",
    "VehicleRow",
    "decode_vehicle_report",
    "encode_vehicle_report",
    "vehicle_report_from_map",
]

#: The message kind (``keys.message_kind`` of ``swarm/<run>/world/vehicles``).
KIND = "world_vehicles"
#: ``landed`` values (MAVLink ``EXTENDED_SYS_STATE``'s landed state; a Crazyflie's flying bit).
LANDED_STATES = ("on_ground", "in_air", "takeoff", "landing")
_MAX_ROWS = 4096
_MAX_PAYLOAD = 4 * 1024 * 1024


@dataclass(frozen=True)
class VehicleRow:
    """One vehicle as of a tick; None = not known (absent on the wire).

    Attributes
    ----------
    id : int
        The scenario's drone id.
    state : str or None
        The supervisor's state of the drone (``flying``, ``hovering``, ``landing``, ``lost``...).
    mode : str or None
        The autopilot's flight mode by name.
    offboard : bool or None
        The vehicle is in the mode the sink flies it in (PX4 OFFBOARD, ArduPilot GUIDED...).
    armed : bool or None
    landed : str or None
        One of :data:`LANDED_STATES`.
    battery_v, battery_v_cell : float or None
        Pack voltage and voltage per cell, V.
    battery_pct : float or None
        Remaining charge, percent.
    failsafe : str or None
        The newest failsafe / warning text the vehicle sent.
    link_ok : bool or None
        Its link answers.
    sent, failed : int or None
        Setpoints that left whole for it so far, and sends that failed.
    max_gap : float or None
        Largest time between two of its setpoints that left, s.
    """

    id: int
    state: str | None = None
    mode: str | None = None
    offboard: bool | None = None
    armed: bool | None = None
    landed: str | None = None
    battery_v: float | None = None
    battery_v_cell: float | None = None
    battery_pct: float | None = None
    failsafe: str | None = None
    link_ok: bool | None = None
    sent: int | None = None
    failed: int | None = None
    max_gap: float | None = None


@dataclass(frozen=True)
class VehicleReport:
    """``world/vehicles`` of tick ``tick`` (sim time ``t``): one row per drone."""

    tick: int
    t: float
    vehicles: tuple[VehicleRow, ...]


_STR_FIELDS = ("state", "mode", "landed", "failsafe")
_BOOL_FIELDS = ("offboard", "armed", "link_ok")
_INT_FIELDS = ("sent", "failed")
_FLOAT_FIELDS = ("battery_v", "battery_v_cell", "battery_pct", "max_gap")
_ROW_FIELDS = tuple(f.name for f in fields(VehicleRow))


def encode_vehicle_report(msg: VehicleReport) -> bytes:
    """Encode a ``world/vehicles`` message (None fields left out; a non-finite float left out too)."""
    rows = []
    for row in msg.vehicles:
        out: dict[str, Any] = {"id": int(row.id)}
        for name in _ROW_FIELDS[1:]:
            value = getattr(row, name)
            if value is None:
                continue
            if name in _FLOAT_FIELDS:
                value = float(value)
                if not math.isfinite(value):
                    continue
            elif name in _INT_FIELDS:
                value = int(value)
            elif name in _BOOL_FIELDS:
                value = bool(value)
            else:
                value = str(value)
            out[name] = value
        rows.append(out)
    return msgpack.packb({"tick": int(msg.tick), "t": float(msg.t), "vehicles": rows}, use_bin_type=True)


def _fail(what: str, name: str) -> DecodeError:
    return DecodeError(KIND, what, name)


def _number(value: Any, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise _fail(f"expected a number, got {type(value).__name__}", name)
    out = float(value)
    if not math.isfinite(out):
        raise _fail(f"non-finite number {out}", name)
    return out


def _integer(value: Any, name: str, minimum: int = 0) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise _fail(f"expected int, got {type(value).__name__}", name)
    if value < minimum or value > 2**62:
        raise _fail(f"out of range: {value}", name)
    return value


def _row(obj: Any, n: int) -> VehicleRow:
    where = f"vehicles[{n}]"
    if not isinstance(obj, dict):
        raise _fail(f"expected a map, got {type(obj).__name__}", where)
    if "id" not in obj:
        raise _fail("missing field", f"{where}.id")
    values: dict[str, Any] = {"id": _integer(obj["id"], f"{where}.id")}
    for name, value in obj.items():
        field = f"{where}.{name}"
        if name == "id":
            continue
        if name in _STR_FIELDS:
            if not isinstance(value, str) or len(value) > 1024:
                raise _fail("expected a string of at most 1024 characters", field)
            if name == "landed" and value not in LANDED_STATES:
                raise _fail(f"unknown landed state {value!r}; one of {', '.join(LANDED_STATES)}", field)
        elif name in _BOOL_FIELDS:
            if not isinstance(value, bool):
                raise _fail(f"expected a bool, got {type(value).__name__}", field)
        elif name in _INT_FIELDS:
            value = _integer(value, field)
        elif name in _FLOAT_FIELDS:
            value = _number(value, field)
        else:
            continue  # a newer writer's field: ignored, as a decoder of an older message would
        values[name] = value
    return VehicleRow(**values)


def vehicle_report_from_map(obj: dict[str, Any]) -> VehicleReport:
    """Validate a decoded ``world/vehicles`` map."""
    for name in ("tick", "t", "vehicles"):
        if name not in obj:
            raise _fail("missing field", name)
    tick = _integer(obj["tick"], "tick")
    t = _number(obj["t"], "t")
    if t < 0:
        raise _fail(f"must be >= 0, got {t}", "t")
    rows = obj["vehicles"]
    if not isinstance(rows, list | tuple):
        raise _fail(f"expected a list, got {type(rows).__name__}", "vehicles")
    if len(rows) > _MAX_ROWS:
        raise _fail(f"{len(rows)} items exceed {_MAX_ROWS}", "vehicles")
    return VehicleReport(tick, t, tuple(_row(r, n) for n, r in enumerate(rows)))


def decode_vehicle_report(payload: bytes | bytearray | memoryview) -> VehicleReport:
    """Decode and validate a ``world/vehicles`` payload; raise :class:`DecodeError` on any defect."""
    data = bytes(payload)
    if len(data) > _MAX_PAYLOAD:
        raise DecodeError(KIND, f"payload of {len(data)} bytes exceeds {_MAX_PAYLOAD}")
    try:
        obj = msgpack.unpackb(data, raw=False, strict_map_key=False, max_array_len=_MAX_ROWS * 4)
    except Exception as exc:  # msgpack raises several unrelated types on garbage
        raise DecodeError(KIND, f"not msgpack ({type(exc).__name__}: {exc})") from None
    if not isinstance(obj, dict):
        raise DecodeError(KIND, f"expected a map, got {type(obj).__name__}")
    return vehicle_report_from_map(obj)


_STR = {"type": "string"}
_BOOL = {"type": "boolean"}
_COUNT = {"type": "integer", "minimum": 0}
_NUM = {"type": "number"}

#: The JSON Schema of the map (the recording's schema of ``world/vehicles``), every property typed.
SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "swarm.VehicleReport",
    "description": "Hardware mode: what each vehicle reports about itself (mode, armed and landed state, "
    "battery, link) and what actually left for it (setpoints sent, failed sends, the largest gap), as of "
    "a tick. A field not known is absent.",
    "type": "object",
    "required": ["tick", "t", "vehicles"],
    "properties": {
        "tick": {"type": "integer", "minimum": 0},
        "t": {"type": "number", "minimum": 0},
        "vehicles": {
            "type": "array",
            "items": {
                "type": "object",
                "required": ["id"],
                "properties": {
                    "id": {"type": "integer", "minimum": 0, "description": "the scenario's drone id"},
                    "state": {**_STR, "description": "the supervisor's state of the drone"},
                    "mode": {**_STR, "description": "the autopilot's flight mode"},
                    "offboard": {**_BOOL, "description": "in the mode the sink flies it in"},
                    "armed": _BOOL,
                    "landed": {"type": "string", "enum": list(LANDED_STATES)},
                    "battery_v": {**_NUM, "description": "pack voltage, V"},
                    "battery_v_cell": {**_NUM, "description": "voltage per cell, V"},
                    "battery_pct": {**_NUM, "description": "remaining charge, %"},
                    "failsafe": {**_STR, "description": "the newest failsafe / warning text"},
                    "link_ok": _BOOL,
                    "sent": {**_COUNT, "description": "setpoints that left whole"},
                    "failed": {**_COUNT, "description": "sends that failed"},
                    "max_gap": {**_NUM, "minimum": 0, "description": "largest gap between setpoints, s"},
                },
            },
        },
    },
}
