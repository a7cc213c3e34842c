"""The sink's reading of a HEARTBEAT's mode: its name and whether it is the mode the sink flies in. The mode
numbers themselves are the autopilots' facts, in :mod:`swarm_runtime.hardware.autopilot_modes` (shared
with the fake vehicles)."""

from __future__ import annotations

from ..autopilot_modes import MAIN_OFFBOARD, copter_mode_name, px4_main_sub, px4_mode_name

__all__ = ["COPTER_GUIDED", "copter_mode_name", "is_offboard", "mode_name", "px4_mode_name"]

#: ArduCopter's GUIDED: the mode the sink flies an ArduPilot vehicle in.
COPTER_GUIDED = 4
_AUTOPILOT_PX4 = 12
_AUTOPILOT_ARDUPILOTMEGA = 3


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
        return px4_main_sub(custom_mode)[0] == MAIN_OFFBOARD
    if autopilot == _AUTOPILOT_ARDUPILOTMEGA:
        return custom_mode == COPTER_GUIDED
    return None
