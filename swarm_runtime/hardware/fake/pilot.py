"""A pilot on a second MAVLink connection: switch a vehicle's mode behind the world's back (for tests).

``switch_mode("udpout:127.0.0.1:14600", 1, "LAND")`` opens its own connection to the vehicle (any
MAVLink vehicle; the fakes answer every client), waits for its HEARTBEAT to learn the autopilot, sends
``MAV_CMD_DO_SET_MODE`` and returns the COMMAND_ACK's result. A real ground station (QGroundControl as
system 255, component 190) does the same.

It needs a fake that listens: a world-side ``udpout:`` endpoint (as in ``fake-mavlink``). A fake of a
``udpin:`` world endpoint (``px4-mocap``) only sends to the world's port and has no port to reach.
"""

from __future__ import annotations

import os
import time

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402

from swarm_runtime.hardware.autopilot_modes import copter_mode_number, px4_custom_mode, px4_main_sub  # noqa: E402
from swarm_runtime.hardware.base import HardwareError  # noqa: E402

__all__ = ["PX4_ALIASES", "switch_mode"]

mavlink = mavutil.mavlink

#: Short names a pilot says for PX4's modes.
PX4_ALIASES = {"LAND": "AUTO.LAND", "HOLD": "AUTO.LOITER", "LOITER": "AUTO.LOITER", "RTL": "AUTO.RTL",
               "TAKEOFF": "AUTO.TAKEOFF", "POSITION": "POSCTL", "ALTITUDE": "ALTCTL"}  # fmt: skip


def switch_mode(
    endpoint: str,
    system_id: int,
    mode: str,
    *,
    timeout: float = 3.0,
    source_system: int = 250,
    source_component: int = 190,
) -> int:
    """Switch vehicle ``system_id`` at ``endpoint`` (a hardware file's world-side endpoint, e.g.
    ``udpout:127.0.0.1:PORT``) to ``mode`` (PX4: ``"POSCTL"``, ``"AUTO.LAND"`` or an alias of
    :data:`PX4_ALIASES`; ArduCopter: ``"LAND"``, ``"LOITER"``...).

    Returns
    -------
    int
        The ``MAV_RESULT`` of the vehicle's COMMAND_ACK (0 accepted).

    Raises
    ------
    HardwareError
        No heartbeat or no ACK within ``timeout`` s, or a mode name the autopilot does not have.
    """
    conn = mavutil.mavlink_connection(
        endpoint, source_system=source_system, source_component=source_component
    )
    try:
        deadline = time.monotonic() + timeout
        autopilot = None
        while autopilot is None:
            conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            msg = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.2)
            if msg is not None and msg.get_srcSystem() == system_id and msg.get_srcComponent() == 1:
                autopilot = msg.autopilot
            elif time.monotonic() > deadline:
                raise HardwareError(f"pilot: no heartbeat from system {system_id} at {endpoint}")
        try:
            if autopilot == mavlink.MAV_AUTOPILOT_PX4:
                main, sub = px4_main_sub(px4_custom_mode(PX4_ALIASES.get(mode, mode)))
                params = (float(main), float(sub))
            else:
                params = (float(copter_mode_number(mode)), 0.0)
        except KeyError:
            raise HardwareError(f"pilot: autopilot {autopilot} has no mode {mode!r}") from None
        for confirmation in range(3):
            conn.mav.command_long_send(system_id, 1, mavlink.MAV_CMD_DO_SET_MODE, confirmation,
                                       mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, *params, 0, 0, 0, 0)  # fmt: skip
            resend = time.monotonic() + 0.5
            while time.monotonic() < min(resend, deadline):
                ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.1)
                if (
                    ack is not None
                    and ack.get_srcSystem() == system_id
                    and ack.command == mavlink.MAV_CMD_DO_SET_MODE
                    and ack.target_system in (0, source_system)
                ):
                    return int(ack.result)
            if time.monotonic() >= deadline:
                break
        raise HardwareError(f"pilot: no COMMAND_ACK from system {system_id} for {mode}")
    finally:
        conn.close()
