"""MAVLink vehicles (PX4 OFFBOARD, ArduPilot GUIDED) through pymavlink: a pose source and a command sink in
one object, one connection per endpoint serving both.

Pose source: each vehicle's own estimate, LOCAL_POSITION_NED (position) with ATTITUDE (yaw), or ODOMETRY
(position and quaternion, ``frame_id`` LOCAL_NED / LOCAL_FRD), converted to the room frame through the
vehicle's NED-origin placement (:func:`~swarm_runtime.hardware.conversions.ned_to_room`). A sample's
``stamp`` is when the older of its position and yaw arrived.

Command sink: ``SET_POSITION_TARGET_LOCAL_NED`` with type mask 1479 (position, acceleration and yaw
ignored: velocity + yaw rate) in ``MAV_FRAME_BODY_NED`` (8), converted by
:func:`~swarm_runtime.hardware.conversions.body_to_mavlink_body_ned` (``vx, -vy, -omega``); ``vz`` holds
the height: ``vz = -clip(k (altitude - z))`` on the newest height (the vehicle's own estimate, or the mocap
pose handed to :meth:`MavlinkVehicles.forward_poses`).

What the autopilots do with the frames (read from their sources, December 2026):

- ArduPilot Copter (``GCS_MAVLink_Copter.cpp``, ``handle_message_set_position_target_local_ned``):
  accepts LOCAL_NED (1), LOCAL_OFFSET_NED (7), BODY_NED (8) and BODY_OFFSET_NED (9), only in GUIDED (or
  Auto-Guided); for 8 and 9 velocities (and positions) are rotated by the current heading
  (``rotate_body_frame_to_NE``: yaw only, not tilt), and positions in 7, 8 and 9 are offsets from the
  current position; a yaw in 8 / 9 is relative. Any other frame stops the vehicle.
- PX4 (``mavlink_receiver.cpp``, ``handle_message_set_position_target_local_ned``, as stored at commit
  d96ba2d): accepts LOCAL_NED (1) and BODY_NED (8) only; any other frame, 9 included, is logged
  "coordinate frame unsupported" and dropped (it does not even keep the offboard stream alive). For 8 it
  rotates the velocity by the full attitude (``R = Dcmf(vehicle_attitude.q)``: roll and pitch too), so
  while the vehicle tilts to accelerate a little of the forward velocity becomes vertical and the
  height-hold ``vz`` leaks into the horizontal (about sin(tilt): 3 % at 2 deg, 17 % at 10 deg).

So frame 8 means the same on both only for a level vehicle. ``[mavlink] frame = "local_ned"`` sends
LOCAL_NED (1) instead, rotated here by the vehicle's own newest ATTITUDE yaw (yaw only, the same on both
autopilots); the default stays ``"body_ned"`` (8).

Arming and modes: :meth:`MavlinkVehicles.arm_and_takeoff` streams zero setpoints for
:data:`PRESTREAM_TIME` s (PX4 accepts OFFBOARD only once setpoints stream, at > 2 Hz), switches mode
(PX4 OFFBOARD: ``MAV_CMD_DO_SET_MODE`` with custom main mode 6; ArduPilot GUIDED: custom mode 4) and arms
(``MAV_CMD_COMPONENT_ARM_DISARM``), waiting for each COMMAND_ACK. PX4 then climbs on the streamed
setpoints' ``vz`` (the caller streams :meth:`hover` / :meth:`send_velocity` every tick); ArduPilot is
sent ``MAV_CMD_NAV_TAKEOFF`` to the altitude (it does not lift off on velocity setpoints). :meth:`land`
sends ``MAV_CMD_NAV_LAND``; :meth:`estop` force-disarms (``MAV_CMD_COMPONENT_ARM_DISARM``, param1 = 0,
param2 = 21196: motors off, even in the air). Both are sent without blocking the tick and re-sent by the
reader thread until acknowledged. A land or estop while ``arm_and_takeoff`` runs on another thread is
never overtaken by it: no mode, arm or takeoff command goes to that drone afterwards.

When setpoints stop (the world died, or hangs):

- PX4: after ``COM_OF_LOSS_T`` (1.0 s by default in v1.16) without an offboard setpoint it runs
  ``COM_OBL_RC_ACT`` (default 0 = Position hold; set 4 = Land for a lab without an RC pilot);
- ArduPilot: after ``GUID_TIMEOUT`` (3 s by default, per the hardware notes; not re-read in its source)
  without a velocity setpoint GUIDED stops the vehicle (it holds position; it does not land).

Link state: a vehicle's link is up while its last HEARTBEAT is younger than ``link_timeout``. One reader
thread per connection parses everything and also sends our ground-station HEARTBEAT at 1 Hz (a vehicle on
a ``udpin`` endpoint, such as :mod:`~swarm_runtime.hardware.fake_vehicle`, learns our address from it).
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import threading
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

os.environ.setdefault("MAVLINK20", "1")  # ODOMETRY (id 331) is MAVLink 2 only

from pymavlink import mavutil  # noqa: E402

from .base import HardwareError, PoseSample  # noqa: E402
from .conversions import (  # noqa: E402
    NedOrigin,
    body_ned_to_local_ned,
    body_to_mavlink_body_ned,
    ned_to_room,
    quaternion_yaw,
)

if TYPE_CHECKING:
    from .config import HardwareConfig

mavlink = mavutil.mavlink
log = logging.getLogger("swarm.hardware.mavlink")

__all__ = ["PRESTREAM_TIME", "TYPE_MASK_VELOCITY_YAW_RATE", "MavlinkVehicles", "VehicleLink", "VehicleState"]

#: SET_POSITION_TARGET_LOCAL_NED type mask: position, acceleration and yaw ignored (0b0000_0101_1100_0111).
TYPE_MASK_VELOCITY_YAW_RATE = 1479
#: s of zero setpoints streamed before the OFFBOARD switch.
PRESTREAM_TIME = 1.2
FORCE_DISARM = 21196
PX4_OFFBOARD = 6
ARDUPILOT_GUIDED = 4
HEIGHT_GAIN = 1.5  # 1/s, the height hold's proportional gain
_ACK_RETRY = 0.3  # s before a non-blocking command is sent again
_ACK_TRIES = 6


class _TakeoffAbortedError(Exception):
    """A drone was landed or stopped while :meth:`MavlinkVehicles.arm_and_takeoff` worked on it."""


@dataclass(frozen=True)
class VehicleLink:
    """One vehicle: the drone it is, its system id, the endpoint that reaches it, its NED origin."""

    drone: int
    system_id: int
    endpoint: str
    origin: NedOrigin = NedOrigin()


@dataclass(frozen=True)
class VehicleState:
    """What a vehicle's heartbeats and estimates say now.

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


class _Vehicle:
    """The mutable state of one vehicle (guarded by the owner's lock)."""

    def __init__(self, link: VehicleLink) -> None:
        self.link = link
        self.heartbeat_t = -math.inf
        self.base_mode = 0
        self.custom_mode = 0
        self.autopilot: int | None = None
        self.position: tuple[float, float, float] | None = None  # NED
        self.position_t = -math.inf
        self.yaw: float | None = None  # NED, rad clockwise
        self.yaw_t = -math.inf
        self.acks: dict[int, tuple[int, float]] = {}  # command -> (result, time)
        self.pending: dict[int, tuple[tuple[float, ...], float, int]] = {}  # command -> (params, sent, tries)
        self.height_source: float = math.nan  # a forwarded (mocap) height
        self.altitude: float | None = None  # the height to hold; None before takeoff
        self.climb_rate = 0.5
        self.landing = False
        self.setpoints_sent = 0


class MavlinkVehicles:
    """MAVLink vehicles as a :class:`~swarm_runtime.hardware.base.PoseSource` and a
    :class:`~swarm_runtime.hardware.base.CommandSink` at once.

    Parameters
    ----------
    links : iterable of VehicleLink
        One per drone; drones sharing an endpoint share one connection (told apart by system id).
    autopilot : str
        ``"px4"`` or ``"ardupilot"``.
    gcs_system_id : int
        Our system id.
    link_timeout : float
        s without a HEARTBEAT after which a link counts as down.
    max_climb_rate : float
        m/s, bound of the height hold's ``vz``.
    frame : str
        ``"body_ned"`` (MAV_FRAME_BODY_NED, 8) or ``"local_ned"`` (MAV_FRAME_LOCAL_NED, 1, rotated here by
        the vehicle's own yaw).
    """

    name = "mavlink"

    def __init__(
        self,
        links: Iterable[VehicleLink],
        *,
        autopilot: str = "px4",
        gcs_system_id: int = 255,
        link_timeout: float = 1.0,
        max_climb_rate: float = 0.5,
        frame: str = "body_ned",
    ) -> None:
        if frame not in ("body_ned", "local_ned"):
            raise ValueError(f"frame must be 'body_ned' or 'local_ned', got {frame!r}")
        self.frame = frame
        self.links = tuple(links)
        self.autopilot = autopilot
        self.gcs_system_id = gcs_system_id
        self.link_timeout = link_timeout
        self.max_climb_rate = max_climb_rate
        self._vehicles = {link.drone: _Vehicle(link) for link in self.links}
        self._by_endpoint: dict[str, dict[int, int]] = {}  # endpoint -> system id -> drone
        for link in self.links:
            self._by_endpoint.setdefault(link.endpoint, {})[link.system_id] = link.drone
        self._conns: dict[str, Any] = {}
        self._send_locks: dict[str, threading.Lock] = {}
        self._lock = threading.Lock()
        self._acked = threading.Condition(self._lock)
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._started = False
        self._t0 = time.monotonic()

    @classmethod
    def from_config(cls, hw: HardwareConfig) -> MavlinkVehicles:
        """The vehicles of a hardware file (every drone it maps)."""
        links = []
        for d in hw.drones:
            assert d.system_id is not None and d.endpoint is not None  # the validator saw to it
            links.append(VehicleLink(d.id, d.system_id, d.endpoint, d.origin))
        return cls(
            links,
            autopilot=hw.mavlink.autopilot,
            gcs_system_id=hw.mavlink.gcs_system_id,
            link_timeout=hw.supervisor.link_timeout,
            max_climb_rate=max(
                0.2, hw.supervisor.takeoff_altitude / max(hw.supervisor.takeoff_time / 2, 0.5)
            ),
        )

    # -------------------------------------------------------------------------------------- lifecycle

    def start(self) -> None:
        """Open every endpoint and start its reader thread (idempotent)."""
        if self._started:
            return
        for endpoint in self._by_endpoint:
            try:
                conn = mavutil.mavlink_connection(
                    endpoint,
                    source_system=self.gcs_system_id,
                    source_component=mavlink.MAV_COMP_ID_MISSIONPLANNER,
                )
            except (OSError, ValueError) as exc:
                self.close()
                raise HardwareError(f"mavlink: cannot open {endpoint}: {exc}") from None
            self._conns[endpoint] = conn
            self._send_locks[endpoint] = threading.Lock()
        self._started = True
        for endpoint, conn in self._conns.items():
            thread = threading.Thread(
                target=self._read, args=(endpoint, conn), name=f"mavlink-{endpoint}", daemon=True
            )
            thread.start()
            self._threads.append(thread)

    def close(self) -> None:
        """Stop the readers and close the connections (idempotent). Does not land anyone."""
        self._stop.set()
        for thread in self._threads:
            thread.join(timeout=2.0)
        self._threads.clear()
        for conn in self._conns.values():
            with contextlib.suppress(OSError):
                conn.close()
        self._conns.clear()

    # ------------------------------------------------------------------------------------ pose source

    def latest(self) -> dict[int, PoseSample]:
        """The newest room-frame pose of every vehicle that has sent both a position and a yaw."""
        out: dict[int, PoseSample] = {}
        with self._lock:
            for drone, v in self._vehicles.items():
                if v.position is None or v.yaw is None:
                    continue
                x, y, theta, z = ned_to_room(v.link.origin, *v.position, v.yaw)
                out[drone] = PoseSample(drone, x, y, theta, z, min(v.position_t, v.yaw_t), "mavlink")
        return out

    def state(self, drone: int) -> VehicleState:
        """What drone ``drone``'s vehicle says about itself now."""
        with self._lock:
            v = self._vehicles[drone]
            return VehicleState(
                heartbeat_age=time.monotonic() - v.heartbeat_t,
                armed=bool(v.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED),
                mode=self._mode_name(v),
                height=self._height(v),
                autopilot=v.autopilot,
            )

    # ------------------------------------------------------------------------------------ command sink

    def links_up(self) -> dict[int, bool]:
        now = time.monotonic()
        with self._lock:
            return {d: now - v.heartbeat_t < self.link_timeout for d, v in self._vehicles.items()}

    def forward_poses(self, poses: Mapping[int, PoseSample]) -> None:
        """Keep the mocap heights for the height hold (the vehicles get mocap through the lab's own
        bridge into their estimators)."""
        with self._lock:
            for drone, pose in poses.items():
                v = self._vehicles.get(drone)
                if v is not None and pose.source != "mavlink" and math.isfinite(pose.z):
                    v.height_source = pose.z

    def arm_and_takeoff(self, drones: Iterable[int], altitude: float, duration: float) -> None:
        """Stream zero setpoints, switch to OFFBOARD / GUIDED, arm, and start the climb to ``altitude``.

        Blocks for :data:`PRESTREAM_TIME` s plus the acknowledgements; the climb itself goes on through the
        setpoints the caller streams (their ``vz`` ramps the height to ``altitude`` at about
        ``altitude / duration`` m/s). Raises :class:`HardwareError` naming the vehicle that refused.

        A drone :meth:`land` -ed or :meth:`estop` -ped while this runs (the caller may run it on a thread
        of its own) is left alone from then on: no arm or takeoff command is sent to it after that.
        """
        drones = list(drones)
        rate = max(altitude / max(duration, 0.1) * 1.5, 0.2)
        with self._lock:
            for d in drones:
                v = self._vehicles[d]
                v.landing = False
                v.altitude = None  # hold the ground while the mode switches
        deadline = time.monotonic() + PRESTREAM_TIME
        while time.monotonic() < deadline:
            for d in drones:
                self.send_velocity(d, 0.0, 0.0, 0.0)  # nothing to a drone landed meanwhile
            time.sleep(0.05)
        if self.autopilot == "px4":
            mode = (mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, PX4_OFFBOARD, 0)
        else:
            mode = (mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, ARDUPILOT_GUIDED)
        steps: list[tuple[float, ...]] = [mode, (mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)]
        if self.autopilot == "ardupilot":
            steps.append((mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, altitude))
        for d in drones:
            v = self._vehicles[d]
            try:
                for command, *params in steps:
                    self._command_blocking(d, int(command), *params, keep_streaming=drones)
            except _TakeoffAbortedError:
                log.warning("drone %d was landed or stopped during its takeoff: no more takeoff commands", d)
                continue
            with self._lock:
                v.altitude = altitude
                v.climb_rate = min(rate, self.max_climb_rate * 2)

    def send_velocity(self, drone: int, vx: float, vy: float, omega: float) -> None:
        """One BODY_NED velocity + yaw-rate setpoint; ``vz`` holds the takeoff altitude. Dropped once
        the drone is landing (its autopilot flies the landing)."""
        fwd, right, yaw_rate = body_to_mavlink_body_ned(vx, vy, omega)
        with self._lock:
            v = self._vehicles[drone]
            if v.landing:
                return
            height = self._height(v)
            if v.altitude is None or not math.isfinite(height):
                vz = 0.0
            else:
                limit = v.climb_rate
                vz = -max(-limit, min(limit, HEIGHT_GAIN * (v.altitude - height)))
        self._setpoint(drone, fwd, right, vz, yaw_rate)

    def hover(self, drone: int) -> None:
        self.send_velocity(drone, 0.0, 0.0, 0.0)

    def land(self, drone: int) -> None:
        """``MAV_CMD_NAV_LAND`` (re-sent by the reader until acknowledged); setpoints stop."""
        with self._lock:
            self._vehicles[drone].landing = True
        self._command_async(drone, mavlink.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)

    def estop(self, drone: int) -> None:
        """Force disarm: motors off now, in the air too."""
        with self._lock:
            self._vehicles[drone].landing = True
        self._command_async(drone, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, FORCE_DISARM)

    def setpoints_sent(self, drone: int) -> int:
        """How many setpoints have been sent to drone ``drone``."""
        with self._lock:
            return self._vehicles[drone].setpoints_sent

    # -------------------------------------------------------------------------------------- internals

    def _height(self, v: _Vehicle) -> float:
        if math.isfinite(v.height_source):
            return v.height_source
        return -v.position[2] if v.position is not None else math.nan

    def _mode_name(self, v: _Vehicle) -> str:
        from .fake_vehicle import copter_mode_name, px4_mode_name

        if v.autopilot == mavlink.MAV_AUTOPILOT_PX4:
            return px4_mode_name(v.custom_mode)
        if v.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA:
            return copter_mode_name(v.custom_mode)
        return f"custom{v.custom_mode}"

    def _conn_of(self, drone: int) -> tuple[Any, threading.Lock, VehicleLink]:
        link = self._vehicles[drone].link
        conn = self._conns.get(link.endpoint)
        if conn is None:
            raise HardwareError(f"mavlink: drone {drone}'s link {link.endpoint} is not open")
        return conn, self._send_locks[link.endpoint], link

    def _setpoint(self, drone: int, fwd: float, right: float, down: float, yaw_rate: float) -> None:
        conn, lock, link = self._conn_of(drone)
        t_ms = int((time.monotonic() - self._t0) * 1000.0) & 0xFFFFFFFF
        frame, vx, vy = mavlink.MAV_FRAME_BODY_NED, fwd, right
        if self.frame == "local_ned":
            with self._lock:
                yaw = self._vehicles[drone].yaw
            if yaw is None:
                if fwd or right:
                    log.warning(
                        "drone %d: no ATTITUDE yet, a LOCAL_NED setpoint cannot be rotated: hovering", drone
                    )
                vx = vy = 0.0
            else:
                vx, vy = body_ned_to_local_ned(yaw, fwd, right)
            frame = mavlink.MAV_FRAME_LOCAL_NED
        with lock:
            try:
                conn.mav.set_position_target_local_ned_send(
                    t_ms, link.system_id, 1, frame, TYPE_MASK_VELOCITY_YAW_RATE,
                    0.0, 0.0, 0.0, vx, vy, down, 0.0, 0.0, 0.0, 0.0, yaw_rate,
                )  # fmt: skip
            except OSError as exc:
                log.debug("setpoint to drone %d not sent: %s", drone, exc)
                return
        with self._lock:
            self._vehicles[drone].setpoints_sent += 1

    def _send_command(self, drone: int, command: int, params: tuple[float, ...], confirmation: int) -> None:
        conn, lock, link = self._conn_of(drone)
        p = (list(params) + [0.0] * 7)[:7]
        with lock:
            try:
                conn.mav.command_long_send(link.system_id, 1, command, confirmation, *p)
            except OSError as exc:
                log.debug("command %d to drone %d not sent: %s", command, drone, exc)

    def _command_async(self, drone: int, command: int, *params: float) -> None:
        with self._lock:
            v = self._vehicles[drone]
            v.acks.pop(command, None)
            v.pending[command] = (params, time.monotonic(), 1)
        self._send_command(drone, command, params, 0)

    def _command_blocking(
        self, drone: int, command: int, *params: float, keep_streaming: list[int], timeout: float = 3.0
    ) -> None:
        """Send a command and wait for its ACK (re-sent every 0.3 s, hover setpoints kept streaming).

        Raises :class:`_TakeoffAbortedError` (before each send) once the drone is landing or stopped."""
        with self._lock:
            self._vehicles[drone].acks.pop(command, None)
        deadline = time.monotonic() + timeout
        tries = 0
        while time.monotonic() < deadline:
            with self._lock:
                if self._vehicles[drone].landing:
                    raise _TakeoffAbortedError(drone)
            self._send_command(drone, command, params, min(tries, 255))
            tries += 1
            resend = time.monotonic() + _ACK_RETRY
            while time.monotonic() < resend:
                for d in keep_streaming:
                    self.send_velocity(d, 0.0, 0.0, 0.0)  # the height hold of a drone already armed
                with self._acked:
                    ack = self._vehicles[drone].acks.get(command)
                    if ack is None:
                        self._acked.wait(0.05)
                        ack = self._vehicles[drone].acks.get(command)
                if ack is not None:
                    result = ack[0]
                    if result == mavlink.MAV_RESULT_ACCEPTED:
                        return
                    if result != mavlink.MAV_RESULT_IN_PROGRESS:
                        name = (
                            mavlink.enums["MAV_RESULT"][result].name
                            if result in mavlink.enums["MAV_RESULT"]
                            else result
                        )
                        raise HardwareError(f"mavlink: drone {drone} refused command {command}: {name}")
        raise HardwareError(
            f"mavlink: drone {drone} did not acknowledge command {command} within {timeout} s"
        )

    def _read(self, endpoint: str, conn: Any) -> None:
        sysids = self._by_endpoint[endpoint]
        next_heartbeat = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            if now >= next_heartbeat:
                next_heartbeat = now + 1.0
                with self._send_locks[endpoint], contextlib.suppress(OSError):
                    conn.mav.heartbeat_send(
                        mavlink.MAV_TYPE_GCS,
                        mavlink.MAV_AUTOPILOT_INVALID,
                        0,
                        0,
                        mavlink.MAV_STATE_ACTIVE,
                    )
                self._resend_pending(sysids.values(), now)
            try:
                msg = conn.recv_match(blocking=True, timeout=0.05)
            except (OSError, ValueError) as exc:
                if self._stop.is_set():
                    return
                log.debug("mavlink %s: %s", endpoint, exc)
                time.sleep(0.05)
                continue
            if msg is None:
                self._resend_pending(sysids.values(), time.monotonic())
                continue
            drone = sysids.get(msg.get_srcSystem())
            if drone is None:
                continue
            self._handle(drone, msg, time.monotonic())

    def _resend_pending(self, drones: Iterable[int], now: float) -> None:
        due = []
        with self._lock:
            for d in drones:
                v = self._vehicles[d]
                for command, (params, sent, tries) in list(v.pending.items()):
                    if now - sent < _ACK_RETRY:
                        continue
                    if tries >= _ACK_TRIES:
                        log.warning("drone %d never acknowledged command %d", d, command)
                        del v.pending[command]
                        continue
                    v.pending[command] = (params, now, tries + 1)
                    due.append((d, command, params, tries))
        for d, command, params, tries in due:
            self._send_command(d, command, params, min(tries, 255))

    def _handle(self, drone: int, msg: Any, now: float) -> None:
        kind = msg.get_type()
        with self._lock:
            v = self._vehicles[drone]
            if kind == "HEARTBEAT":
                if msg.type == mavlink.MAV_TYPE_GCS or msg.get_srcComponent() != 1:
                    return
                v.heartbeat_t, v.base_mode, v.custom_mode = now, msg.base_mode, msg.custom_mode
                v.autopilot = msg.autopilot
            elif kind == "LOCAL_POSITION_NED":
                v.position, v.position_t = (msg.x, msg.y, msg.z), now
            elif kind == "ATTITUDE":
                v.yaw, v.yaw_t = msg.yaw, now
            elif kind == "ODOMETRY" and msg.frame_id in (
                mavlink.MAV_FRAME_LOCAL_NED,
                mavlink.MAV_FRAME_LOCAL_FRD,
            ):
                w, x, y, z = msg.q
                # q rotates FRD body into the NED frame: quaternion_yaw reads its heading the same way
                v.position, v.position_t = (msg.x, msg.y, msg.z), now
                v.yaw, v.yaw_t = quaternion_yaw(w, x, y, z), now
            elif kind == "COMMAND_ACK":
                v.acks[msg.command] = (msg.result, now)
                if msg.result != mavlink.MAV_RESULT_IN_PROGRESS:
                    v.pending.pop(msg.command, None)
                    if msg.result != mavlink.MAV_RESULT_ACCEPTED:
                        log.warning("drone %d: command %d result %d", drone, msg.command, msg.result)
                self._acked.notify_all()
            elif kind == "STATUSTEXT":
                log.info("drone %d: %s", drone, msg.text)
