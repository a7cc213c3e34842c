"""The hardware wing's contracts: where measured poses come from, where commands go, and the supervisor's
limits.

A :class:`PoseSource` (motion capture, the vehicles' own estimators) hands the world the newest pose of each
drone it has seen, in the room frame; a :class:`CommandSink` (Crazyflie, MAVLink) turns the world's body-frame
velocity commands into what a vehicle understands. The world's safety supervisor is the only caller of a
sink. Every backend is one module of this package and imports its third-party library itself, so that an
optional extra (cflib) is imported only when its backend is chosen.

Conventions (the project's, DESIGN.md): room frame x, y in metres, z up; yaw ``theta`` counter-clockwise from
the room's x axis; body frame x forward, y left, omega counter-clockwise. Every conversion from a vendor frame
lives once, in :mod:`swarm_runtime.hardware.conversions`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

from swarm_runtime.errors import SwarmError


class HardwareError(SwarmError):
    """A hardware file is invalid, or a pose source / command sink could not be reached or failed."""


@dataclass(frozen=True)
class PoseSample:
    """One measured pose of one drone, already in the room frame.

    Attributes
    ----------
    drone : int
        The scenario's drone id.
    x, y, theta : float
        Planar pose in the room frame (m, m, rad counter-clockwise).
    z : float
        Height above the room's floor, m (``nan`` when the source does not know it).
    stamp : float
        ``time.monotonic()`` when the sample was received: its age is ``now - stamp``.
    source : str
        The source that produced it (``"mocap"``, ``"mavlink"``, ``"fake"``...).
    orientation : (w, x, y, z) or None
        The full 3-D orientation in the room frame (z up) as a unit quaternion, when the source measures
        it (motion capture does; a Crazyflie's external pose needs it), else None.
    """

    drone: int
    x: float
    y: float
    theta: float
    z: float
    stamp: float
    source: str
    orientation: tuple[float, float, float, float] | None = None


@runtime_checkable
class PoseSource(Protocol):
    """Where the world's poses come from. Thread-safe: ``latest`` may be called while a reader thread
    updates it."""

    name: str

    def start(self) -> None:
        """Connect and start reading (on a thread of its own); raise :class:`HardwareError` if it cannot."""

    def latest(self) -> dict[int, PoseSample]:
        """The newest sample of every drone seen so far (a drone never seen is absent; an occluded one
        keeps its last sample, which ages)."""

    def close(self) -> None:
        """Stop reading and release the connection (idempotent)."""


@runtime_checkable
class CommandSink(Protocol):
    """Where the world's commands go. Called from the world's tick loop only (through the supervisor)."""

    name: str

    def start(self) -> None:
        """Open every vehicle's link; raise :class:`HardwareError` if one cannot be opened."""

    def links_up(self) -> dict[int, bool]:
        """Per drone: is its link alive now (a heartbeat / link quality seen recently)."""

    def forward_poses(self, poses: Mapping[int, PoseSample]) -> None:
        """Hand measured poses to the vehicles that want them (a Crazyflie's external position); else
        nothing."""

    def arm_and_takeoff(self, drones: Iterable[int], altitude: float, duration: float) -> None:
        """Arm, switch to the offboard / guided mode and climb to ``altitude`` m over ``duration`` s."""

    def send_velocity(self, drone: int, vx: float, vy: float, omega: float) -> None:
        """Stream one body-frame velocity setpoint (m/s, m/s, rad/s counter-clockwise), height held."""

    def hover(self, drone: int) -> None:
        """Hold position and height (a zero-velocity setpoint, streamed like any other)."""

    def land(self, drone: int) -> None:
        """Land in place and disarm when down."""

    def estop(self, drone: int) -> None:
        """Stop the motors now."""

    def release(self, drone: int) -> None:
        """Send this drone nothing more (no setpoint stream, no command): its vehicle decided for itself
        (a pilot took over, a failsafe of its own) and the supervisor leaves it to that. Idempotent."""

    def vehicle_status(self) -> dict[int, VehicleStatus]:
        """Per drone: what its vehicle last reported about itself (see :class:`VehicleStatus`). A drone
        never heard from may be absent."""

    def send_stats(self) -> dict[int, SendStats]:
        """Per drone: what actually left for its vehicle (see :class:`SendStats`)."""

    def acks(self) -> dict[int, CommandAck]:
        """Per drone: the newest land or estop sent to it and how its vehicle answered (absent: none
        sent yet). See :class:`CommandAck`."""

    def close(self) -> None:
        """Close every link (idempotent). Does not land: the supervisor does that first."""


#: What a :class:`CommandAck` may say: still waiting (being re-sent), accepted, refused by the vehicle,
#: or never answered after every retry.
ACK_RESULTS = ("pending", "accepted", "refused", "unanswered")


@dataclass(frozen=True)
class CommandAck:
    """A vehicle's answer to the newest land / estop the sink sent it (MAVLink ``COMMAND_ACK``; what a
    Crazyflie link confirms).

    Attributes
    ----------
    drone : int
        The scenario's drone id.
    command : str
        ``"land"`` or ``"estop"``.
    result : str
        One of :data:`ACK_RESULTS`.
    tries : int
        How many times it was sent so far (the first send included).
    detail : str
        The vehicle's answer or the reason in words (``"MAV_RESULT_DENIED"``, ``"no COMMAND_ACK after 4
        sends over 2.0 s"``...).
    stamp : float or None
        ``time.monotonic()`` when the result became known (None while pending).
    """

    drone: int
    command: str
    result: str = "pending"
    tries: int = 0
    detail: str = ""
    stamp: float | None = None

    @property
    def done(self) -> bool:
        """True once the vehicle answered or the sink gave up."""
        return self.result != "pending"


#: ``[supervisor] on_vehicle_lost``: what the others do when a drone leaves the run.
ON_VEHICLE_LOST = ("hold", "land-all", "continue")


@dataclass(frozen=True)
class BatteryLimit:
    """``[supervisor] battery_land``: under either limit a drone lands (None: that limit is off).

    Attributes
    ----------
    v_per_cell : float or None
        Volts per cell (a backend that knows only the pack voltage needs its cell count, e.g.
        ``[mavlink] battery_cells``). Default 3.3 V: a LiPo cell under load near empty.
    percent : float or None
        Remaining charge, percent (0-100), as the vehicle estimates it.
    """

    v_per_cell: float | None = 3.3
    percent: float | None = None

    def breached(self, v_per_cell: float | None, percent: float | None) -> str | None:
        """Why a battery reading is under the limit, in words, or None when it is not (or unknown)."""
        if self.v_per_cell is not None and v_per_cell is not None and v_per_cell < self.v_per_cell:
            return f"battery {v_per_cell:.2f} V/cell < battery_land {self.v_per_cell:g} V/cell"
        if self.percent is not None and percent is not None and percent < self.percent:
            return f"battery {percent:.0f} % < battery_land {self.percent:g} %"
        return None


@dataclass(frozen=True)
class SupervisorLimits:
    """The safety supervisor's limits (the hardware file's ``[supervisor]`` table); the defaults are safe
    for a small indoor room.

    Attributes
    ----------
    pose_timeout : float
        A drone whose newest pose is older than this, s, is landed.
    land_after : float
        A drone whose agent has sent no command for this long, s, is landed (it hovers before that, after
        the scenario's ``stale_after``).
    geofence_margin : float
        A drone farther than this outside the scenario's room polygon, m, is landed.
    takeoff_altitude : float
        Flying height, m.
    takeoff_time : float
        Time allowed to reach it, s; takeoff fails (everyone lands) if a drone is not within
        ``altitude_tolerance`` of it by then.
    altitude_tolerance : float
        How close to ``takeoff_altitude`` counts as there, m.
    link_timeout : float
        A vehicle not heard from for this long, s, counts as link down: it is landed (or, in preflight,
        the flight does not start).
    max_speed : float or None
        Planar speed limit of a command, m/s (None: the scenario's ``cbf.v_max``). A command above it
        (or above ``cbf.omega_max`` in yaw rate) never reaches a sink: the drone hovers instead.
    on_vehicle_lost : str
        What the other drones do when one leaves the run (its vehicle did something the supervisor did
        not command, its battery is low, its sends fail, or any rule above landed it) during the run
        phase: ``"hold"`` (hover for the rest of the flight, the default: the swarm's guarantees assume
        every drone follows its controller), ``"land-all"`` (everyone lands) or ``"continue"`` (the
        others go on with their agents). During takeoff any loss lands everyone.
    battery_land : BatteryLimit
        A drone whose battery reports below it lands (``[supervisor] battery_land = { v_per_cell =
        3.3, percent = 10 }``; either may be left out; ``battery_land = {}`` switches it off).
    height_band : float
        In the run phase, a drone whose height is farther than this from ``takeoff_altitude``, m, for
        longer than ``height_band_time`` s has left its altitude by itself: a vehicle event.
    height_band_time : float
        See ``height_band``, s.
    send_fail_limit : int
        A run of this many failed setpoint sends in a row to one vehicle is a vehicle event (it is
        landed, the others follow ``on_vehicle_lost``).
    """

    pose_timeout: float = 0.3
    land_after: float = 1.0
    geofence_margin: float = 0.3
    takeoff_altitude: float = 1.0
    takeoff_time: float = 8.0
    altitude_tolerance: float = 0.15
    link_timeout: float = 1.0
    max_speed: float | None = None
    on_vehicle_lost: str = "hold"
    battery_land: BatteryLimit = BatteryLimit()
    height_band: float = 0.5
    height_band_time: float = 1.0
    send_fail_limit: int = 10


class DryRunSink:
    """A :class:`CommandSink` that sends nothing and counts what it was asked (``swarm fly --dry-run``).

    Every link counts as up (there is none to lose); every call is counted in :attr:`calls` by method
    name, and the newest velocity asked of each drone is kept in :attr:`last_velocity`.

    Parameters
    ----------
    drones : iterable of int
        The scenario's drone ids.
    """

    name = "dry-run"

    def __init__(self, drones: Iterable[int]) -> None:
        from collections import Counter

        self.drones = tuple(drones)
        self.calls: Counter[str] = Counter()
        self.last_velocity: dict[int, tuple[float, float, float]] = {}

    def start(self) -> None:
        self.calls["start"] += 1

    def links_up(self) -> dict[int, bool]:
        return dict.fromkeys(self.drones, True)

    def forward_poses(self, poses: Mapping[int, PoseSample]) -> None:
        self.calls["forward_poses"] += 1

    def arm_and_takeoff(self, drones: Iterable[int], altitude: float, duration: float) -> None:
        self.calls["arm_and_takeoff"] += 1

    def send_velocity(self, drone: int, vx: float, vy: float, omega: float) -> None:
        self.calls["send_velocity"] += 1
        self.last_velocity[drone] = (vx, vy, omega)

    def hover(self, drone: int) -> None:
        self.calls["hover"] += 1

    def land(self, drone: int) -> None:
        self.calls["land"] += 1

    def estop(self, drone: int) -> None:
        self.calls["estop"] += 1

    def release(self, drone: int) -> None:
        self.calls["release"] += 1

    def vehicle_status(self) -> dict[int, VehicleStatus]:
        return {}  # no vehicle is flown: nothing to watch

    def send_stats(self) -> dict[int, SendStats]:
        return {}  # nothing is sent

    def acks(self) -> dict[int, CommandAck]:
        return {}  # nothing to acknowledge: the supervisor's own decision is the whole of it

    def close(self) -> None:
        self.calls["close"] += 1


@dataclass(frozen=True)
class VehicleStatus:
    """What one vehicle last reported about itself, as its backend decoded it (the supervisor watches it).

    Every field is None when the backend has not heard it (yet) or the vehicle does not report it; the
    supervisor compares what is known with what it commanded.

    Attributes
    ----------
    drone : int
        The scenario's drone id.
    stamp : float
        ``time.monotonic()`` of the newest report this status holds (any field).
    mode : str or None
        The autopilot's flight mode by name (PX4 ``"OFFBOARD"``, ``"LAND"``, ``"POSCTL"``...; ArduCopter
        ``"GUIDED"``, ``"LAND"``...; a Crazyflie's ``"flying"`` / ``"locked"``... from its supervisor bits).
    offboard : bool or None
        True when ``mode`` is the one the sink flies in (PX4 OFFBOARD, ArduPilot GUIDED, a Crazyflie taking
        streamed setpoints).
    armed : bool or None
        Armed state (HEARTBEAT's SAFETY_ARMED flag; a Crazyflie's supervisor ``is_armed``).
    landed : str or None
        ``"on_ground"``, ``"in_air"``, ``"takeoff"``, ``"landing"`` (MAVLink ``EXTENDED_SYS_STATE``; a
        Crazyflie's ``is_flying``), None when undefined.
    battery_v_per_cell : float or None
        Battery voltage per cell, V.
    battery_pct : float or None
        Remaining battery, percent (0-100).
    failsafe : str or None
        The newest failsafe / warning text the vehicle sent (``STATUSTEXT`` of severity WARNING or worse;
        a Crazyflie's tumbled / crashed / locked bits), with no age limit: the supervisor keeps its own.
    failsafe_stamp : float or None
        ``time.monotonic()`` when ``failsafe`` arrived.
    link_ok : bool
        The link answers (heartbeat / link quality seen within the backend's timeout).
    battery_v : float or None
        Battery (pack) voltage, V.
    mode_stamp : float or None
        ``time.monotonic()`` of the newest report of ``mode`` / ``offboard`` / ``armed`` (a HEARTBEAT):
        the supervisor's 0.5 s to notice a change is counted from it.
    """

    drone: int
    stamp: float
    mode: str | None = None
    offboard: bool | None = None
    armed: bool | None = None
    landed: str | None = None
    battery_v_per_cell: float | None = None
    battery_pct: float | None = None
    failsafe: str | None = None
    failsafe_stamp: float | None = None
    link_ok: bool = True
    battery_v: float | None = None
    mode_stamp: float | None = None


@dataclass(frozen=True)
class SendStats:
    """A sink's count of what actually left for one vehicle (not what the supervisor decided).

    Attributes
    ----------
    drone : int
        The scenario's drone id.
    sent : int
        Setpoints that left the socket / radio whole.
    failed : int
        Sends that failed (any reason), counted in :attr:`failures` by reason.
    consecutive_failed : int
        Failed sends since the last good one (a run of them is a supervisor event).
    max_gap : float
        Largest time between two good setpoint sends, s (0 before the second).
    last_sent : float or None
        ``time.monotonic()`` of the newest good send.
    failures : Mapping[str, int]
        Failed sends by reason (``"EAGAIN"``, ``"ENOBUFS"``, ``"short write"``, ``"link closed"``...).
    """

    drone: int
    sent: int = 0
    failed: int = 0
    consecutive_failed: int = 0
    max_gap: float = 0.0
    last_sent: float | None = None
    failures: Mapping[str, int] = dataclasses.field(default_factory=dict)
