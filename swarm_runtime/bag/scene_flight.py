"""The flight in Foxglove: the supervisor's events and what each vehicle reports, as Foxglove messages.

Hardware mode only has them (a simulation's channels stay empty); the same topics in every run, so that
one layout serves them all:

* ``/world/events`` (JSON, :func:`event_schema`): every decision of the world's safety supervisor
  (``world/events``: phase changes, landings and why, estop, a ``vehicle`` event...), typed, with its
  Foxglove log level;
* ``/log`` (``foxglove.Log``): the same events as log lines (name ``supervisor``), which the layout's Log
  panel lists and filters by level: an ``estop`` or a ``vehicle`` event (a vehicle did what the
  supervisor did not command) is ERROR, a landing during the takeoff or the run, a hold or a rejected
  command WARNING, the rest (phases, the landings that end every flight) INFO;
* ``/drone/<id>/vehicle`` (JSON, :func:`vehicle_schema`): per drone, each ``world/vehicles`` row (mode,
  armed, landed state, battery, link, the setpoints that left): booleans as 0 / 1 and the mode and landed
  state also as numbered constants (``mode_code``, ``landed_code``), so that a Plot panel draws them.
"""

from __future__ import annotations

from typing import Any

from swarm_runtime.wire.messages import WorldEvent
from swarm_runtime.wire.vehicle_messages import LANDED_STATES, VehicleReport, VehicleRow

__all__ = [
    "EVENTS_TOPIC",
    "LOG_LEVELS",
    "LOG_TOPIC",
    "MODES",
    "event_level",
    "event_message",
    "event_schema",
    "log_text",
    "vehicle_message",
    "vehicle_schema",
    "vehicle_topic",
]

#: The supervisor's events, typed.
EVENTS_TOPIC = "/world/events"
#: The supervisor's events as ``foxglove.Log`` lines.
LOG_TOPIC = "/log"

#: Foxglove's log levels (``foxglove.LogLevel``), by name.
LOG_LEVELS = {"UNKNOWN": 0, "DEBUG": 1, "INFO": 2, "WARNING": 3, "ERROR": 4, "FATAL": 5}
_ERROR_KINDS = ("estop", "vehicle")
_WARNING_KINDS = ("land", "hold", "reject")
_INFO_KINDS = ("phase", "landed", "request", "preflight", "takeoff")

#: Every flight mode a backend names, numbered for a plot (``mode_code``; -1: a mode not listed): PX4's
#: (``px4_custom_mode.h``), ArduCopter's (``mode.h``), then a Crazyflie's supervisor states.
MODES: tuple[str, ...] = (
    "OFFBOARD", "POSCTL", "ALTCTL", "MANUAL", "STABILIZED", "ACRO",
    "AUTO.READY", "AUTO.TAKEOFF", "AUTO.LOITER", "AUTO.MISSION", "AUTO.RTL", "AUTO.LAND",
    "GUIDED", "STABILIZE", "ALT_HOLD", "AUTO", "LOITER", "RTL", "CIRCLE", "LAND", "DRIFT", "SPORT",
    "FLIP", "AUTOTUNE", "POSHOLD", "BRAKE", "THROW", "GUIDED_NOGPS", "SMART_RTL", "FLOWHOLD", "FOLLOW",
    "ZIGZAG", "AUTO_RTL",
    # a Crazyflie's supervisor states (swarm_runtime.hardware.crazyflie.status.CRAZYFLIE_MODES; a test
    # holds the two equal: the Foxglove view imports no backend)
    "crashed", "locked", "tumbled", "flying", "armed", "ready", "not ready",
)  # fmt: skip
_MODE_CODE = {name: k for k, name in enumerate(MODES)}

_NUM = {"type": "number"}
_INT = {"type": "integer"}
_STR = {"type": "string"}
_FLAG = {"type": "integer", "description": "1 yes, 0 no (absent: not known)"}


def _named(names: tuple[str, ...], unknown: str = "unknown") -> dict[str, Any]:
    """A numbered constant Foxglove shows by name (``oneOf`` of numeric ``const`` with a ``title``; the
    ``type`` for readers that do not know named constants)."""
    return {
        "type": "integer",
        "oneOf": [{"title": unknown, "const": -1}, *({"title": n, "const": k} for k, n in enumerate(names))],
    }


def _obj(title: str, description: str, props: dict[str, Any], required: list[str]) -> dict[str, Any]:
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": title,
        "description": description,
        "type": "object",
        "properties": {"tick": _INT, "t": {"type": "number", "description": "sim time, s"}, **props},
        "required": ["tick", "t", *required],
    }


def event_schema() -> dict[str, Any]:
    """The JSON Schema of ``/world/events``."""
    return _obj(
        "swarm.foxglove.SupervisorEvent",
        "A decision of the world's safety supervisor (world/events): kind (phase, land, hold, landed, "
        "estop, reject, request, preflight, vehicle...), the flight's phase after it, the drones it "
        "concerns (empty: the whole flight; drone: the first, -1 for none), why; level: its Foxglove log level.",
        {
            "kind": _STR,
            "phase": _STR,
            "drones": {"type": "array", "items": _INT},
            "drone": _INT,
            "reason": _STR,
            "level": _STR,
            "level_code": {
                "type": "integer",
                "oneOf": [{"title": n, "const": v} for n, v in LOG_LEVELS.items()],
            },
        },
        ["kind", "phase", "drones", "drone", "reason", "level", "level_code"],
    )


def vehicle_schema() -> dict[str, Any]:
    """The JSON Schema of ``/drone/<id>/vehicle``."""
    return _obj(
        "swarm.foxglove.Vehicle",
        "What one vehicle reports (world/vehicles) and what left for it, as of a tick. A field not known "
        "is absent. Booleans are 1 / 0 (plottable); mode_code numbers the mode (-1: not a listed mode).",
        {
            "id": _INT,
            "state": {**_STR, "description": "the supervisor's state of the drone"},
            "mode": {**_STR, "description": "the autopilot's flight mode"},
            "mode_code": _named(MODES),
            "offboard": {**_FLAG, "description": "1: in the mode the sink flies it in"},
            "armed": {**_FLAG, "description": "1 armed, 0 disarmed"},
            "landed": {"type": "string", "enum": list(LANDED_STATES)},
            "landed_code": _named(LANDED_STATES),
            "battery_v": {**_NUM, "description": "pack voltage, V"},
            "battery_v_cell": {**_NUM, "description": "voltage per cell, V"},
            "battery_pct": {**_NUM, "description": "remaining charge, %"},
            "failsafe": {**_STR, "description": "the newest failsafe / warning text"},
            "link_ok": {**_FLAG, "description": "1: its link answers"},
            "sent": {**_INT, "description": "setpoints that left whole so far"},
            "failed": {**_INT, "description": "sends that failed so far"},
            "max_gap": {**_NUM, "description": "largest gap between setpoints that left, s"},
        },
        ["id"],
    )


def event_level(kind: str, phase: str = "run") -> str:
    """The Foxglove log level of a supervisor event of ``kind`` (the flight's ``phase`` after it): ERROR
    for an estop or a ``vehicle`` event; WARNING for a landing during the takeoff or the run (a drone's
    flight cut short), a hold, a rejected command, and any kind not known here; INFO for the rest, the
    landings of the landing phase among them (the end of every flight)."""
    if kind in _ERROR_KINDS:
        return "ERROR"
    if kind in _INFO_KINDS or (kind == "land" and phase in ("land", "done")):
        return "INFO"
    return "WARNING"  # _WARNING_KINDS, and a newer kind: better seen than filtered out


def log_text(ev: WorldEvent) -> str:
    """The event as one log line: ``[phase] kind drones [..]: reason``."""
    who = f" drones {list(ev.drones)}" if ev.drones else ""
    return f"[{ev.phase}] {ev.kind}{who}: {ev.reason}"


def event_message(ev: WorldEvent) -> dict[str, Any]:
    """The ``/world/events`` message of ``ev``."""
    level = event_level(ev.kind, ev.phase)
    return {
        "tick": ev.tick,
        "t": ev.t,
        "kind": ev.kind,
        "phase": ev.phase,
        "drones": [int(d) for d in ev.drones],
        "drone": int(ev.drones[0]) if ev.drones else -1,
        "reason": ev.reason,
        "level": level,
        "level_code": LOG_LEVELS[level],
    }


def vehicle_topic(drone: int) -> str:
    return f"/drone/{drone}/vehicle"


def vehicle_message(report: VehicleReport, row: VehicleRow) -> dict[str, Any]:
    """The ``/drone/<id>/vehicle`` message of one row of a ``world/vehicles`` report (absent fields stay
    absent)."""
    out: dict[str, Any] = {"tick": report.tick, "t": report.t, "id": row.id}
    for name in ("state", "mode", "landed", "failsafe", "battery_v", "battery_v_cell", "battery_pct", "sent",
                 "failed", "max_gap"):  # fmt: skip
        value = getattr(row, name)
        if value is not None:
            out[name] = value
    for name in ("offboard", "armed", "link_ok"):
        value = getattr(row, name)
        if value is not None:
            out[name] = int(bool(value))
    if row.mode is not None:
        out["mode_code"] = _MODE_CODE.get(row.mode, -1)
    if row.landed is not None:
        out["landed_code"] = LANDED_STATES.index(row.landed) if row.landed in LANDED_STATES else -1
    return out
