"""Flight modes as the autopilots put them in a HEARTBEAT's ``custom_mode``, by name. A leaf: no I/O.

PX4: ``custom_mode`` bytes 0-1 reserved, byte 2 the main mode, byte 3 the AUTO sub mode
(``px4_custom_mode.h``; MAVSDK ``px4_custom_mode.hpp``). ArduCopter: the mode number itself (``mode.h``).
"""

from __future__ import annotations

__all__ = [
    "COPTER_GUIDED",
    "COPTER_MODES",
    "PX4_MAIN_OFFBOARD",
    "PX4_MODES",
    "copter_mode_name",
    "is_offboard",
    "mode_name",
    "px4_mode_name",
]

PX4_MAIN_OFFBOARD = 6
COPTER_GUIDED = 4
#: PX4 (main, sub) -> name; sub is 0 outside AUTO.
PX4_MODES = {
    (1, 0): "MANUAL",
    (2, 0): "ALTCTL",
    (3, 0): "POSCTL",
    (4, 1): "AUTO.READY",
    (4, 2): "AUTO.TAKEOFF",
    (4, 3): "AUTO.LOITER",
    (4, 4): "AUTO.MISSION",
    (4, 5): "AUTO.RTL",
    (4, 6): "AUTO.LAND",
    (4, 8): "AUTO.FOLLOW_TARGET",
    (4, 9): "AUTO.PRECLAND",
    (5, 0): "ACRO",
    (6, 0): "OFFBOARD",
    (7, 0): "STABILIZED",
}
#: ArduCopter mode numbers -> names.
COPTER_MODES = {
    0: "STABILIZE",
    1: "ACRO",
    2: "ALT_HOLD",
    3: "AUTO",
    4: "GUIDED",
    5: "LOITER",
    6: "RTL",
    7: "CIRCLE",
    9: "LAND",
    11: "DRIFT",
    13: "SPORT",
    14: "FLIP",
    15: "AUTOTUNE",
    16: "POSHOLD",
    17: "BRAKE",
    18: "THROW",
    20: "GUIDED_NOGPS",
    21: "SMART_RTL",
}
_AUTOPILOT_PX4 = 12
_AUTOPILOT_ARDUPILOTMEGA = 3


def px4_mode_name(custom_mode: int) -> str:
    """The PX4 mode name of a HEARTBEAT's ``custom_mode`` (``main << 16 | sub << 24``)."""
    main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
    return PX4_MODES.get((main, sub if main == 4 else 0), f"main{main}.sub{sub}")


def copter_mode_name(custom_mode: int) -> str:
    """The ArduCopter mode name of a HEARTBEAT's ``custom_mode``."""
    return COPTER_MODES.get(custom_mode, f"mode{custom_mode}")


def mode_name(autopilot: int | None, custom_mode: int) -> str:
    """The mode name for a HEARTBEAT's ``autopilot`` (``MAV_AUTOPILOT_*``) and ``custom_mode``."""
    if autopilot == _AUTOPILOT_PX4:
        return px4_mode_name(custom_mode)
    if autopilot == _AUTOPILOT_ARDUPILOTMEGA:
        return copter_mode_name(custom_mode)
    return f"custom{custom_mode}"


def is_offboard(autopilot: int | None, custom_mode: int) -> bool | None:
    """True in the mode the sink flies in (PX4 OFFBOARD, ArduCopter GUIDED); None for another autopilot."""
    if autopilot == _AUTOPILOT_PX4:
        return (custom_mode >> 16) & 0xFF == PX4_MAIN_OFFBOARD
    if autopilot == _AUTOPILOT_ARDUPILOTMEGA:
        return custom_mode == COPTER_GUIDED
    return None
