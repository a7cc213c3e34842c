"""What each MAVLink vehicle says about itself, decoded: its pose estimate, and the reports the supervisor
watches (:class:`~swarm_runtime.hardware.base.VehicleStatus`). Pure decoding: the caller hands it each
message with its receipt time and holds the lock.

- HEARTBEAT (component 1, not a GCS): mode (:mod:`.modes`), armed (``MAV_MODE_FLAG_SAFETY_ARMED``), the
  link's liveness;
- EXTENDED_SYS_STATE: the landed state (UNDEFINED keeps the previous one, as MAVSDK does);
- SYS_STATUS: pack voltage (mV; UINT16_MAX = none) and remaining % (-1 = unknown), used until a
  BATTERY_STATUS arrives (then that one, as MAVSDK does): its cell voltages (mV, UINT16_MAX = unused; one
  entry is the pack voltage when PX4 does not know the cell count), remaining %;
- STATUSTEXT: a failsafe text is one of severity CRITICAL or worse, or WARNING when it says "failsafe"
  (PX4 sends "Failsafe activated..." as critical); anything else is only logged;
- LOCAL_POSITION_NED + ATTITUDE, or ODOMETRY (``frame_id`` LOCAL_NED / LOCAL_FRD): the pose estimate.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Any

from ..base import VehicleStatus
from ..conversions import quaternion_yaw
from .link import VehicleLink, mavlink
from .modes import is_offboard, mode_name

log = logging.getLogger("swarm.hardware.mavlink")

__all__ = ["LANDED_STATES", "VehicleState", "VehicleTelemetry"]

#: EXTENDED_SYS_STATE ``landed_state`` -> the name in VehicleStatus (0, UNDEFINED, is left out).
LANDED_STATES = {1: "on_ground", 2: "in_air", 3: "takeoff", 4: "landing"}
_NO_VOLTAGE = 0xFFFF


@dataclass(frozen=True)
class VehicleState:
    """What a vehicle's heartbeats and estimates say now (``swarm hardware check``).

    Attributes
    ----------
    heartbeat_age : float
        s since its last HEARTBEAT (``inf`` if none yet).
    armed : bool
    mode : str
        PX4 mode name (``"OFFBOARD"``...), ArduCopter mode name (``"GUIDED"``...), or ``"custom<N>"`` for
        another autopilot.
    height : float
        m above the room floor (``nan`` if unknown).
    autopilot : int or None
        ``MAV_AUTOPILOT_*`` of its heartbeat.
    """

    heartbeat_age: float
    armed: bool
    mode: str
    height: float
    autopilot: int | None


class VehicleTelemetry:
    """The decoded reports of one vehicle (guarded by its owner's lock).

    Parameters
    ----------
    link : VehicleLink
    battery_cells : int
        Cells of its battery (0: unknown; then a pack voltage gives no voltage per cell).
    """

    def __init__(self, link: VehicleLink, battery_cells: int = 0) -> None:
        self.link = link
        self.battery_cells = battery_cells
        self.heartbeat_t = -math.inf
        self.base_mode = 0
        self.custom_mode = 0
        self.autopilot: int | None = None
        self.position: tuple[float, float, float] | None = None  # NED
        self.position_t = -math.inf
        self.yaw: float | None = None  # NED, rad clockwise
        self.yaw_t = -math.inf
        self.landed: str | None = None
        self.battery_v: float | None = None
        self.battery_pct: float | None = None
        self.battery_cell_v: float | None = None
        self.battery_from_status = False  # a BATTERY_STATUS arrived: SYS_STATUS no longer used for it
        self.failsafe: str | None = None
        self.failsafe_t: float | None = None
        self.stamp = -math.inf

    @property
    def armed(self) -> bool:
        return bool(self.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)

    @property
    def mode(self) -> str:
        return mode_name(self.autopilot, self.custom_mode)

    def handle(self, msg: Any, now: float) -> bool:
        """Decode one message from this vehicle; True if it was one of the reports kept here."""
        kind = msg.get_type()
        if kind == "HEARTBEAT":
            if msg.type == mavlink.MAV_TYPE_GCS or msg.get_srcComponent() != 1:
                return False
            self.heartbeat_t, self.base_mode, self.custom_mode = now, msg.base_mode, msg.custom_mode
            self.autopilot = msg.autopilot
        elif kind == "LOCAL_POSITION_NED":
            self.position, self.position_t = (msg.x, msg.y, msg.z), now
        elif kind == "ATTITUDE":
            self.yaw, self.yaw_t = msg.yaw, now
        elif kind == "ODOMETRY" and msg.frame_id in (
            mavlink.MAV_FRAME_LOCAL_NED,
            mavlink.MAV_FRAME_LOCAL_FRD,
        ):
            w, x, y, z = msg.q
            # q rotates FRD body into the NED frame: quaternion_yaw reads its heading the same way
            self.position, self.position_t = (msg.x, msg.y, msg.z), now
            self.yaw, self.yaw_t = quaternion_yaw(w, x, y, z), now
        elif kind == "EXTENDED_SYS_STATE":
            if msg.landed_state in LANDED_STATES:
                self.landed = LANDED_STATES[msg.landed_state]
        elif kind == "SYS_STATUS":
            if not self.battery_from_status:
                self._battery(
                    None if msg.voltage_battery == _NO_VOLTAGE else msg.voltage_battery / 1000.0,
                    None,
                    msg.battery_remaining,
                )
        elif kind == "BATTERY_STATUS":
            self.battery_from_status = True
            cells = [v / 1000.0 for v in msg.voltages if v != _NO_VOLTAGE]
            cells += [v / 1000.0 for v in getattr(msg, "voltages_ext", ()) or () if v not in (0, _NO_VOLTAGE)]
            if len(cells) > 1:
                self._battery(sum(cells), sum(cells) / len(cells), msg.battery_remaining)
            else:
                self._battery(cells[0] if cells else None, None, msg.battery_remaining)
        elif kind == "STATUSTEXT":
            text = str(msg.text).rstrip("\x00").strip()
            failsafe = msg.severity <= mavlink.MAV_SEVERITY_CRITICAL or (
                msg.severity <= mavlink.MAV_SEVERITY_WARNING and "failsafe" in text.lower()
            )
            log.log(logging.WARNING if failsafe else logging.INFO, "drone %d: %s", self.link.drone, text)
            if failsafe:
                self.failsafe, self.failsafe_t = text, now
        else:
            return False
        self.stamp = now
        return True

    def _battery(self, pack: float | None, per_cell: float | None, remaining: int) -> None:
        self.battery_v = pack
        if per_cell is None and pack is not None and self.battery_cells > 0:
            per_cell = pack / self.battery_cells
        self.battery_cell_v = per_cell
        self.battery_pct = float(remaining) if 0 <= remaining <= 100 else None

    def height(self, forwarded: float) -> float:
        """The height to hold against: a forwarded (mocap) one if known, else the vehicle's own."""
        if math.isfinite(forwarded):
            return forwarded
        return -self.position[2] if self.position is not None else math.nan

    def status(self, now: float, link_timeout: float) -> VehicleStatus:
        """What the supervisor watches (None for what has not been heard)."""
        heard = math.isfinite(self.heartbeat_t)
        return VehicleStatus(
            drone=self.link.drone,
            stamp=self.stamp if math.isfinite(self.stamp) else now,
            mode=self.mode if heard else None,
            offboard=is_offboard(self.autopilot, self.custom_mode) if heard else None,
            armed=self.armed if heard else None,
            landed=self.landed,
            battery_v_per_cell=self.battery_cell_v,
            battery_pct=self.battery_pct,
            failsafe=self.failsafe,
            failsafe_stamp=self.failsafe_t,
            link_ok=now - self.heartbeat_t < link_timeout,
            battery_v=self.battery_v,
            mode_stamp=self.heartbeat_t if heard else None,
        )

    def state(self, now: float, forwarded_height: float) -> VehicleState:
        return VehicleState(
            heartbeat_age=now - self.heartbeat_t,
            armed=self.armed,
            mode=self.mode,
            height=self.height(forwarded_height),
            autopilot=self.autopilot,
        )
