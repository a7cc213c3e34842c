"""The hardware file's types: plain data, what a validated hardware file is (:class:`HardwareConfig` and its
tables) and the names its fields may take. A leaf: it imports no backend and nothing that builds one;
:mod:`.config` reads and validates a file into these, :mod:`.registry` builds the backends a file names.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from swarm_runtime.errors import ScenarioError

from .base import SupervisorLimits
from .conversions import NedOrigin, RoomTransform

if TYPE_CHECKING:
    from swarm_runtime.scenario import Scenario

__all__ = [
    "AUTOPILOTS",
    "ENDPOINT_KINDS",
    "FORWARD_MOCAP",
    "MAVLINK_FRAMES",
    "MOCAP_SYSTEMS",
    "SINK_KINDS",
    "SOURCE_KINDS",
    "DroneHardware",
    "HardwareConfig",
    "MavlinkConfig",
    "SinkConfig",
    "SourceConfig",
]

SOURCE_KINDS = ("mocap", "mavlink")
SINK_KINDS = ("mavlink", "crazyflie")
AUTOPILOTS = ("px4", "ardupilot")
#: The motioncapture backends built into its wheel, and ``"fake"``: the fake vehicles' own stream of their
#: true poses (:mod:`swarm_runtime.hardware.fake_mocap`, for rehearsals on loopback).
MOCAP_SYSTEMS = ("vicon", "optitrack", "qualisys", "vrpn", "mock", "fake")
#: pymavlink connection strings accepted as an endpoint: ``udpin:HOST:PORT`` and the like, or a serial
#: device ``/dev/ttyACM0`` with an optional ``,BAUD``.
ENDPOINT_KINDS = ("udpin", "udpout", "udp", "udpbcast", "tcp", "tcpin")

#: ``[mavlink] frame``: how velocity setpoints are framed (see :mod:`swarm_runtime.hardware.mavlink`).
MAVLINK_FRAMES = ("body_ned", "local_ned")
#: ``[mavlink] forward_mocap``: how a mocap pose goes into the vehicle's estimator, or not at all.
FORWARD_MOCAP = ("off", "odometry", "vision")


@dataclass(frozen=True)
class SourceConfig:
    """The ``[source]`` table.

    Attributes
    ----------
    kind : str
        ``"mocap"`` or ``"mavlink"``.
    system : str or None
        mocap: the motioncapture backend (``"optitrack"``...).
    options : tuple of (str, str)
        mocap: the options passed to ``motioncapture.connect``, as sorted pairs (see :attr:`options_map`).
    """

    kind: str
    system: str | None = None
    options: tuple[tuple[str, str], ...] = ()

    @property
    def options_map(self) -> dict[str, str]:
        """:attr:`options` as a dict."""
        return dict(self.options)


@dataclass(frozen=True)
class SinkConfig:
    """The ``[sink]`` table.

    Attributes
    ----------
    kind : str
        ``"mavlink"`` or ``"crazyflie"``.
    extpos : bool
        crazyflie: forward each drone's mocap pose to its estimator.
    """

    kind: str
    extpos: bool = True


@dataclass(frozen=True)
class MavlinkConfig:
    """The ``[mavlink]`` table.

    Attributes
    ----------
    autopilot : str
        ``"px4"`` (OFFBOARD) or ``"ardupilot"`` (GUIDED).
    gcs_system_id : int
        Our MAVLink system id (1-255).
    frame : str
        ``"body_ned"`` (MAV_FRAME_BODY_NED, 8) or ``"local_ned"`` (MAV_FRAME_LOCAL_NED, 1, rotated by the
        vehicle's own yaw here).
    setpoint_rate : float
        Hz of the setpoint stream.
    stall_timeout : float
        s without a command from the world after which a vehicle's stream stops (less than PX4's
        ``COM_OF_LOSS_T`` of 1 s and ArduPilot's ``GUID_TIMEOUT`` of 3 s: the world's stall shows as a gap).
    forward_mocap : str
        ``"off"``, ``"odometry"`` (ODOMETRY) or ``"vision"`` (VISION_POSITION_ESTIMATE): each fresh mocap
        pose into the vehicle's estimator (a mocap source only).
    battery_cells : int
        Cells of each vehicle's battery; 0: unknown (a pack voltage then gives no voltage per cell).
    """

    autopilot: str = "px4"
    gcs_system_id: int = 255
    frame: str = "body_ned"
    setpoint_rate: float = 50.0
    stall_timeout: float = 0.5
    forward_mocap: str = "off"
    battery_cells: int = 0


@dataclass(frozen=True)
class DroneHardware:
    """One ``[[drones]]`` entry: which vehicle a scenario drone is.

    Attributes
    ----------
    id : int
        The scenario's drone id.
    body : str or None
        mocap source: the rigid body's name.
    uri : str or None
        crazyflie sink: the link URI.
    system_id : int or None
        mavlink: the vehicle's system id.
    endpoint : str or None
        mavlink: the pymavlink connection string opened to reach it.
    origin : NedOrigin
        mavlink source: where its local NED origin sits in the room.
    """

    id: int
    body: str | None = None
    uri: str | None = None
    system_id: int | None = None
    endpoint: str | None = None
    origin: NedOrigin = NedOrigin()


@dataclass(frozen=True)
class HardwareConfig:
    """A validated hardware file. Build one with :func:`load_hardware` or :func:`hardware_from_map`.

    Attributes
    ----------
    name, description : str
    source : SourceConfig
    sink : SinkConfig
    mavlink : MavlinkConfig
    mocap_to_room : RoomTransform
    drones : tuple of DroneHardware
        In file order.
    supervisor : SupervisorLimits
    """

    name: str
    source: SourceConfig
    sink: SinkConfig
    drones: tuple[DroneHardware, ...]
    mavlink: MavlinkConfig = MavlinkConfig()
    mocap_to_room: RoomTransform = RoomTransform()
    supervisor: SupervisorLimits = SupervisorLimits()
    description: str = ""

    @property
    def drone_ids(self) -> tuple[int, ...]:
        """The mapped drone ids, in file order."""
        return tuple(d.id for d in self.drones)

    def drone(self, drone_id: int) -> DroneHardware:
        """The mapping of drone ``drone_id``; KeyError if it has none."""
        for d in self.drones:
            if d.id == drone_id:
                return d
        raise KeyError(drone_id)

    def check_against(self, scenario: Scenario) -> None:
        """Check that this file maps exactly the scenario's drones.

        Raises
        ------
        ScenarioError
            ``field="drones"`` naming the first scenario drone without a mapping, or
            ``field="drones[i].id"`` for an entry that is not a drone of the scenario.
        """
        mapped = set(self.drone_ids)
        for drone_id in scenario.drone_ids:
            if drone_id not in mapped:
                raise ScenarioError(
                    "drones",
                    f"scenario {scenario.name!r} has drone {drone_id} but hardware file {self.name!r} maps "
                    f"no vehicle to it (mapped: {sorted(mapped)})",
                )
        wanted = set(scenario.drone_ids)
        for i, d in enumerate(self.drones):
            if d.id not in wanted:
                raise ScenarioError(
                    f"drones[{i}].id",
                    f"drone {d.id} is not in scenario {scenario.name!r} (its drones: {sorted(wanted)})",
                )
