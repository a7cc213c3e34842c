"""MAVLink vehicles as a pose source and a command sink in one object (:class:`MavlinkVehicles`): one
connection per endpoint (:mod:`.link`) serving both, a reader thread per connection decoding what the
vehicles say (:mod:`.telemetry`) and keeping commands until acknowledged (:mod:`.acks`), and one thread
streaming every vehicle's latest setpoint at a fixed rate (:mod:`.streamer`). See the package docstring
for the frames, modes and failsafes.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from typing import TYPE_CHECKING, Any

from ..base import CommandAck, HardwareError, PoseSample, SendStats, VehicleStatus
from ..config_types import FORWARD_MOCAP
from ..conversions import (
    body_ned_to_local_ned,
    body_to_mavlink_body_ned,
    ned_to_room,
)
from .acks import CommandTracker, result_name
from .forward import send_pose
from .link import Link, SendCounter, VehicleLink, mavlink, open_link
from .streamer import SetpointStreamer
from .telemetry import VehicleState, VehicleTelemetry

if TYPE_CHECKING:
    from ..config_types import HardwareConfig

log = logging.getLogger("swarm.hardware.mavlink")

__all__ = [
    "FORWARD_MOCAP",
    "PRESTREAM_TIME",
    "TYPE_MASK_VELOCITY_YAW_RATE",
    "MavlinkVehicles",
]

#: SET_POSITION_TARGET_LOCAL_NED type mask: position, acceleration and yaw ignored (0b0000_0101_1100_0111).
TYPE_MASK_VELOCITY_YAW_RATE = 1479
#: s of zero setpoints streamed before the OFFBOARD switch.
PRESTREAM_TIME = 1.2
FORCE_DISARM = 21196
PX4_OFFBOARD = 6
ARDUPILOT_GUIDED = 4
HEIGHT_GAIN = 1.5  # 1/s, the height hold's proportional gain
_BLOCKING_RETRY = 0.3  # s before a blocking (takeoff) command is sent again


class _TakeoffAbortedError(Exception):
    """A drone was landed or stopped while :meth:`MavlinkVehicles.arm_and_takeoff` worked on it."""


class _Vehicle:
    """One vehicle's mutable state (guarded by the owner's lock)."""

    def __init__(self, link: VehicleLink, battery_cells: int) -> None:
        self.link = link
        self.telemetry = VehicleTelemetry(link, battery_cells)
        self.height_source: float = math.nan  # a forwarded (mocap) height
        self.altitude: float | None = None  # the height to hold; None before takeoff
        self.climb_rate = 0.5
        self.landing = False  # landed, stopped or released: no more setpoints
        self.released = False
        self.target: tuple[float, float, float] | None = None  # body (vx, vy, omega), the newest command
        self.sends = SendCounter()
        self.forwarded_stamp = -math.inf
        self.forward_failed = 0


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
    setpoint_rate : float
        Hz of the setpoint stream.
    stall_timeout : float
        s without a command from the world after which a vehicle's stream stops.
    forward_mocap : str
        ``"off"``, ``"odometry"`` (ODOMETRY) or ``"vision"`` (VISION_POSITION_ESTIMATE): each fresh mocap
        pose handed to :meth:`forward_poses` goes into the vehicle's estimator.
    battery_cells : int
        Cells of each vehicle's battery (0: unknown; a pack voltage then gives no voltage per cell).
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
        setpoint_rate: float = 50.0,
        stall_timeout: float = 0.5,
        forward_mocap: str = "off",
        battery_cells: int = 0,
    ) -> None:
        if frame not in ("body_ned", "local_ned"):
            raise ValueError(f"frame must be 'body_ned' or 'local_ned', got {frame!r}")
        if forward_mocap not in FORWARD_MOCAP:
            raise ValueError(f"forward_mocap must be one of {FORWARD_MOCAP}, got {forward_mocap!r}")
        self.frame = frame
        self.links = tuple(links)
        self.autopilot = autopilot
        self.gcs_system_id = gcs_system_id
        self.link_timeout = link_timeout
        self.max_climb_rate = max_climb_rate
        self.forward_mocap = forward_mocap
        self._vehicles = {link.drone: _Vehicle(link, battery_cells) for link in self.links}
        self._by_endpoint: dict[str, dict[int, int]] = {}  # endpoint -> system id -> drone
        for link in self.links:
            self._by_endpoint.setdefault(link.endpoint, {})[link.system_id] = link.drone
        self._conns: dict[str, Link] = {}
        self._lock = threading.Lock()
        self._acked = threading.Condition(self._lock)
        self._commands = CommandTracker()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._streamer = SetpointStreamer(
            self._vehicles, self._make_setpoint, rate=setpoint_rate, stall_timeout=stall_timeout
        )
        self._started = False
        self._t0 = time.monotonic()

    @classmethod
    def from_config(cls, hw: HardwareConfig) -> MavlinkVehicles:
        """The vehicles of a hardware file (every drone it maps)."""
        links = []
        for d in hw.drones:
            assert d.system_id is not None and d.endpoint is not None  # the validator saw to it
            links.append(VehicleLink(d.id, d.system_id, d.endpoint, d.origin))
        m = hw.mavlink
        return cls(
            links,
            autopilot=m.autopilot,
            gcs_system_id=m.gcs_system_id,
            link_timeout=hw.supervisor.link_timeout,
            max_climb_rate=max(
                0.2, hw.supervisor.takeoff_altitude / max(hw.supervisor.takeoff_time / 2, 0.5)
            ),
            frame=m.frame,
            setpoint_rate=m.setpoint_rate,
            stall_timeout=m.stall_timeout,
            forward_mocap=m.forward_mocap,
            battery_cells=m.battery_cells,
        )

    # -------------------------------------------------------------------------------------- lifecycle

    def start(self) -> None:
        """Open every endpoint, start its reader thread and the setpoint stream (idempotent)."""
        if self._started:
            return
        for endpoint in self._by_endpoint:
            try:
                self._conns[endpoint] = open_link(endpoint, self.gcs_system_id)
            except HardwareError:
                self.close()
                raise
        self._started = True
        for endpoint, link in self._conns.items():
            thread = threading.Thread(
                target=self._read, args=(endpoint, link), name=f"mavlink-{endpoint}", daemon=True
            )
            thread.start()
            self._threads.append(thread)
        self._streamer.start()

    def close(self) -> None:
        """Stop the stream and the readers and close the connections (idempotent). Does not land anyone."""
        self._stop.set()
        self._streamer.close()
        for thread in self._threads:
            thread.join(timeout=2.0)
        self._threads.clear()
        for link in self._conns.values():
            link.close()
        self._conns.clear()

    # ------------------------------------------------------------------------------------ pose source

    def latest(self) -> dict[int, PoseSample]:
        """The newest room-frame pose of every vehicle that has sent both a position and a yaw."""
        out: dict[int, PoseSample] = {}
        with self._lock:
            for drone, v in self._vehicles.items():
                tm = v.telemetry
                if tm.position is None or tm.yaw is None:
                    continue
                x, y, theta, z = ned_to_room(v.link.origin, *tm.position, tm.yaw)
                out[drone] = PoseSample(drone, x, y, theta, z, min(tm.position_t, tm.yaw_t), "mavlink")
        return out

    def state(self, drone: int) -> VehicleState:
        """What drone ``drone``'s vehicle says about itself now."""
        with self._lock:
            v = self._vehicles[drone]
            return v.telemetry.state(time.monotonic(), v.height_source)

    # ------------------------------------------------------------------------------ what is reported

    def vehicle_status(self) -> dict[int, VehicleStatus]:
        """What each vehicle heard from so far last reported (mode, armed, landed, battery, failsafe)."""
        now = time.monotonic()
        with self._lock:
            return {
                d: v.telemetry.status(now, self.link_timeout)
                for d, v in self._vehicles.items()
                if math.isfinite(v.telemetry.stamp)
            }

    def send_stats(self) -> dict[int, SendStats]:
        with self._lock:
            return {d: v.sends.snapshot(d) for d, v in self._vehicles.items()}

    def acks(self) -> dict[int, CommandAck]:
        with self._lock:
            return self._commands.acks()

    def setpoints_sent(self, drone: int) -> int:
        """How many setpoints have left for drone ``drone`` (whole, by the socket's own count)."""
        with self._lock:
            return self._vehicles[drone].sends.sent

    # ------------------------------------------------------------------------------------ command sink

    def links_up(self) -> dict[int, bool]:
        now = time.monotonic()
        with self._lock:
            return {d: now - v.telemetry.heartbeat_t < self.link_timeout for d, v in self._vehicles.items()}

    def forward_poses(self, poses: Mapping[int, PoseSample]) -> None:
        """Keep the mocap heights for the height hold, and (``forward_mocap``) send each fresh mocap pose
        into the vehicle's estimator. Safe from any thread (a mocap reader calls it per frame: see
        :attr:`~swarm_runtime.hardware.mocap.MocapSource.on_frame`)."""
        out = []
        with self._lock:
            for drone, pose in poses.items():
                v = self._vehicles.get(drone)
                if v is None or pose.source == "mavlink" or not math.isfinite(pose.z):
                    continue
                v.height_source = pose.z
                if self.forward_mocap != "off" and pose.stamp > v.forwarded_stamp:
                    v.forwarded_stamp = pose.stamp
                    out.append((v, pose))
        for v, pose in out:
            self._forward(v, pose)

    def _forward(self, v: _Vehicle, pose: PoseSample) -> None:
        link = self._conns.get(v.link.endpoint)
        if link is None:
            return
        outcome = send_pose(link, self.forward_mocap, v.link.origin, pose)
        if outcome != "ok":
            with self._lock:
                v.forward_failed += 1
            log.debug("drone %d: mocap pose not forwarded: %s", v.link.drone, outcome)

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
                v.landing = v.released = False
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
        """The drone's newest body-frame command (streamed at the setpoint rate, ``vz`` holding the takeoff
        altitude). Ignored once the drone is landing, stopped or released."""
        with self._lock:
            v = self._vehicles[drone]
            if v.landing:
                return
            v.target = (vx, vy, omega)
        self._streamer.update(drone)

    def hover(self, drone: int) -> None:
        self.send_velocity(drone, 0.0, 0.0, 0.0)

    def _stop_stream(self, drone: int, *, released: bool = False) -> None:
        with self._lock:
            v = self._vehicles[drone]
            v.landing, v.target = True, None
            v.released = v.released or released
            v.sends.last = None  # the gap from here on is intended, not a loss
        with self._streamer.round_lock:  # a round in flight finishes before this returns
            pass

    def land(self, drone: int) -> None:
        """``MAV_CMD_NAV_LAND`` (re-sent until acknowledged); setpoints stop."""
        self._stop_stream(drone)
        self._command_async(drone, mavlink.MAV_CMD_NAV_LAND, "land", 0, 0, 0, math.nan, math.nan, math.nan,
                            math.nan)  # fmt: skip

    def estop(self, drone: int) -> None:
        """Force disarm: motors off now, in the air too (re-sent until acknowledged)."""
        self._stop_stream(drone)
        with self._lock:
            self._commands.cancel(drone, mavlink.MAV_CMD_NAV_LAND)  # the estop overtakes a landing
        self._command_async(drone, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, "estop", 0, FORCE_DISARM)

    def release(self, drone: int) -> None:
        """Send drone ``drone`` nothing more: its vehicle (a pilot, its own failsafe) has it."""
        self._stop_stream(drone, released=True)
        log.warning("drone %d released: no more setpoints or commands from this ground station", drone)

    # -------------------------------------------------------------------------------------- internals

    def _conn_of(self, drone: int) -> tuple[Any, threading.Lock, VehicleLink]:
        link = self._vehicles[drone].link
        conn = self._conns.get(link.endpoint)
        if conn is None:
            raise HardwareError(f"mavlink: drone {drone}'s link {link.endpoint} is not open")
        return conn.conn, conn.lock, link

    def _make_setpoint(self, drone: int, now: float) -> Callable[[], None] | None:
        """The streamer's setpoint of drone ``drone`` now (None: nothing to send it)."""
        with self._lock:
            v = self._vehicles[drone]
            if v.landing or v.target is None:
                return None
            vx, vy, omega = v.target
            height = v.telemetry.height(v.height_source)
            if v.altitude is None or not math.isfinite(height):
                vz = 0.0
            else:
                limit = v.climb_rate
                vz = -max(-limit, min(limit, HEIGHT_GAIN * (v.altitude - height)))
            yaw = v.telemetry.yaw
        fwd, right, yaw_rate = body_to_mavlink_body_ned(vx, vy, omega)
        frame, nx, ny = mavlink.MAV_FRAME_BODY_NED, fwd, right
        if self.frame == "local_ned":
            if yaw is None:
                if fwd or right:
                    log.warning("drone %d: no ATTITUDE yet, a LOCAL_NED setpoint cannot be rotated: hovering",
                                drone)  # fmt: skip
                nx = ny = 0.0
            else:
                nx, ny = body_ned_to_local_ned(yaw, fwd, right)
            frame = mavlink.MAV_FRAME_LOCAL_NED
        return lambda: self._setpoint(drone, frame, nx, ny, vz, yaw_rate)

    def _setpoint(self, drone: int, frame: int, vx: float, vy: float, down: float, yaw_rate: float) -> None:
        v = self._vehicles[drone]
        link = self._conns.get(v.link.endpoint)
        t_ms = int((time.monotonic() - self._t0) * 1000.0) & 0xFFFFFFFF
        if link is None:
            outcome = "link closed"
        else:
            outcome = link.send(
                "set_position_target_local_ned_send",
                t_ms, v.link.system_id, 1, frame, TYPE_MASK_VELOCITY_YAW_RATE,
                0.0, 0.0, 0.0, vx, vy, down, 0.0, 0.0, 0.0, 0.0, yaw_rate,
            )  # fmt: skip
        now = time.monotonic()
        with self._lock:
            first_failure = outcome != "ok" and v.sends.consecutive == 0
            v.sends.record(outcome, now)
        if first_failure:
            log.warning("drone %d: setpoint not sent: %s", drone, outcome)

    def _send_command(self, drone: int, command: int, params: tuple[float, ...], confirmation: int) -> str:
        v = self._vehicles[drone]
        link = self._conns.get(v.link.endpoint)
        if link is None:
            return "link closed"
        p = (list(params) + [0.0] * 7)[:7]
        outcome = link.send("command_long_send", v.link.system_id, 1, command, confirmation, *p)
        if outcome != "ok":
            log.warning("command %d to drone %d not sent: %s", command, drone, outcome)
        return outcome

    def _command_async(self, drone: int, command: int, name: str, *params: float) -> None:
        """Send a command without waiting; the reader re-sends it until acknowledged (or gives up). A
        command already in flight keeps its own re-sends."""
        with self._lock:
            fresh = self._commands.start(drone, command, params, time.monotonic(), name)
        if fresh:
            self._send_command(drone, command, params, 0)

    def _command_blocking(
        self, drone: int, command: int, *params: float, keep_streaming: list[int], timeout: float = 3.0
    ) -> None:
        """Send a command and wait for its ACK (re-sent every 0.3 s with ``confirmation`` counting up,
        hover targets kept fresh meanwhile).

        Raises :class:`_TakeoffAbortedError` (before each send) once the drone is landing or stopped."""
        with self._lock:
            self._commands.clear(drone, command)
        deadline = time.monotonic() + timeout
        tries = 0
        while time.monotonic() < deadline:
            with self._lock:
                if self._vehicles[drone].landing:
                    raise _TakeoffAbortedError(drone)
            self._send_command(drone, command, params, min(tries, 255))
            tries += 1
            resend = time.monotonic() + _BLOCKING_RETRY
            while time.monotonic() < resend:
                for d in keep_streaming:
                    self.send_velocity(d, 0.0, 0.0, 0.0)  # the height hold of a drone already armed
                with self._acked:
                    result = self._commands.result(drone, command)
                    if result is None:
                        self._acked.wait(0.05)
                        result = self._commands.result(drone, command)
                if result is not None:
                    if result == mavlink.MAV_RESULT_ACCEPTED:
                        return
                    if result != mavlink.MAV_RESULT_IN_PROGRESS:
                        raise HardwareError(
                            f"mavlink: drone {drone} refused command {command}: {result_name(result)}"
                        )
        raise HardwareError(
            f"mavlink: drone {drone} did not acknowledge command {command} within {timeout} s"
        )

    def _read(self, endpoint: str, link: Link) -> None:
        sysids = self._by_endpoint[endpoint]
        conn = link.conn
        next_heartbeat = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            if now >= next_heartbeat:
                next_heartbeat = now + 1.0
                link.send("heartbeat_send", mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                          mavlink.MAV_STATE_ACTIVE)  # fmt: skip
            self._resend_due(set(sysids.values()), now)
            try:
                msg = conn.recv_match(blocking=True, timeout=0.05)
            except (OSError, ValueError) as exc:
                if self._stop.is_set():
                    return
                log.debug("mavlink %s: %s", endpoint, exc)
                time.sleep(0.05)
                continue
            if msg is None:
                continue
            if msg.get_type() == "TIMESYNC" and msg.tc1 == 0:
                # answer the vehicle's time sync (PX4 maps a forwarded pose's time_usec through it)
                link.send("timesync_send", time.monotonic_ns(), msg.ts1)
                continue
            drone = sysids.get(msg.get_srcSystem())
            if drone is None:
                continue
            self._handle(drone, msg, time.monotonic())

    def _resend_due(self, drones: set[int], now: float) -> None:
        with self._lock:
            due = self._commands.due(now, drones)
        for d, command, params, confirmation in due:
            self._send_command(d, command, params, confirmation)

    def _handle(self, drone: int, msg: Any, now: float) -> None:
        with self._lock:
            v = self._vehicles[drone]
            if msg.get_type() == "COMMAND_ACK":
                self._commands.on_ack(drone, msg.command, msg.result, now)
                self._acked.notify_all()
                return
            v.telemetry.handle(msg, now)
