"""Flight-mode numbers of PX4 and ArduCopter as they appear in a HEARTBEAT's ``custom_mode``.

A fact of the autopilots, shared by the MAVLink sink (which names what a vehicle reports) and the fake
vehicles (which report it).

- PX4 (``px4_custom_mode.h``; MAVSDK ``px4_custom_mode.hpp``): bytes 0-1 reserved, byte 2 the main mode,
  byte 3 the sub mode (AUTO only): ``custom_mode = main << 16 | sub << 24``; e.g. POSCTL 196608, OFFBOARD
  393216, AUTO.LOITER (Hold) 50593792, AUTO.TAKEOFF 33816576, AUTO.RTL 84148224, AUTO.LAND 100925440.
- ArduCopter (``ArduCopter/mode.h``): the mode number itself (GUIDED 4, LAND 9...).
"""

from __future__ import annotations

__all__ = [
    "COPTER_MODES",
    "PX4_MODES",
    "copter_mode_name",
    "copter_mode_number",
    "px4_custom_mode",
    "px4_main_sub",
    "px4_mode_name",
]

#: PX4 main modes.
MAIN_MANUAL, MAIN_ALTCTL, MAIN_POSCTL, MAIN_AUTO, MAIN_ACRO, MAIN_OFFBOARD, MAIN_STABILIZED = range(1, 8)
#: PX4 AUTO sub modes.
SUB_AUTO_READY, SUB_AUTO_TAKEOFF, SUB_AUTO_LOITER, SUB_AUTO_MISSION, SUB_AUTO_RTL, SUB_AUTO_LAND = range(1, 7)

#: (main, sub) -> PX4's name (sub is 0 outside AUTO).
PX4_MODES: dict[tuple[int, int], str] = {
    (MAIN_MANUAL, 0): "MANUAL",
    (MAIN_ALTCTL, 0): "ALTCTL",
    (MAIN_POSCTL, 0): "POSCTL",
    (MAIN_AUTO, SUB_AUTO_READY): "AUTO.READY",
    (MAIN_AUTO, SUB_AUTO_TAKEOFF): "AUTO.TAKEOFF",
    (MAIN_AUTO, SUB_AUTO_LOITER): "AUTO.LOITER",
    (MAIN_AUTO, SUB_AUTO_MISSION): "AUTO.MISSION",
    (MAIN_AUTO, SUB_AUTO_RTL): "AUTO.RTL",
    (MAIN_AUTO, SUB_AUTO_LAND): "AUTO.LAND",
    (MAIN_ACRO, 0): "ACRO",
    (MAIN_OFFBOARD, 0): "OFFBOARD",
    (MAIN_STABILIZED, 0): "STABILIZED",
}
_PX4_BY_NAME = {name: key for key, name in PX4_MODES.items()}

#: ArduCopter mode number -> name.
COPTER_MODES: dict[int, str] = {
    0: "STABILIZE",
    1: "ACRO",
    2: "ALT_HOLD",
    3: "AUTO",
    4: "GUIDED",
    5: "LOITER",
    6: "RTL",
    7: "CIRCLE",
    9: "LAND",
    16: "POSHOLD",
    17: "BRAKE",
    21: "SMART_RTL",
}
_COPTER_BY_NAME = {name: number for number, name in COPTER_MODES.items()}


def px4_main_sub(custom_mode: int) -> tuple[int, int]:
    """(main, sub) of a PX4 ``custom_mode``; sub is 0 outside AUTO."""
    main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
    return main, sub if main == MAIN_AUTO else 0


def px4_mode_name(custom_mode: int) -> str:
    """The PX4 mode name of a HEARTBEAT's ``custom_mode`` (``main << 16 | sub << 24``)."""
    main, sub = px4_main_sub(custom_mode)
    return PX4_MODES.get((main, sub), f"main{main}.sub{sub}")


def px4_custom_mode(name: str) -> int:
    """The ``custom_mode`` of a PX4 mode name (``"OFFBOARD"`` -> 393216).

    Raises
    ------
    KeyError
        Not a PX4 mode name of :data:`PX4_MODES`.
    """
    main, sub = _PX4_BY_NAME[name]
    return (main << 16) | (sub << 24)


def copter_mode_name(custom_mode: int) -> str:
    """The ArduCopter mode name of a HEARTBEAT's ``custom_mode``."""
    return COPTER_MODES.get(custom_mode, f"mode{custom_mode}")


def copter_mode_number(name: str) -> int:
    """The ArduCopter mode number of a name (``"GUIDED"`` -> 4).

    Raises
    ------
    KeyError
        Not a name of :data:`COPTER_MODES`.
    """
    return _COPTER_BY_NAME[name]
