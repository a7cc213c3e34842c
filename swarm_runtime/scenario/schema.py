"""What a validated scenario is: the config dataclasses, their defaults, and their plain-map form.

Build them with :func:`~swarm_runtime.scenario.scenario_from_map` (or a loader), which checks every field.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from swarm_runtime.control.cbf import CbfParams
from swarm_runtime.control.controller import DroneController
from swarm_runtime.control.tracking import TrackingParams

from .plant import PlantConfig
from .sensing import SensorConfig
from .toml_io import dumps_toml, plain

#: The [cbf] fields of the range row (DESIGN.md), left out of ``to_map`` while it is off and they are default.
_RANGE_ROW_FIELDS = ("range_row", "gamma_r")
#: The lag model's fields: written when cbf.dynamics = "lag" or they were set (a kinematic scenario resolves
#: to the TOML it always did).
_LAG_FIELDS = ("dynamics", "tau_v", "accel_max", "lag_gain")

__all__ = [
    "DENSITY_KINDS",
    "MODES",
    "TASK_KINDS",
    "DensityConfig",
    "DroneConfig",
    "Scenario",
    "TaskConfig",
    "WorldConfig",
]

#: Clock modes of the world server.
MODES = ("lockstep", "realtime")
#: Task controllers a drone can run.
TASK_KINDS = ("coverage", "waypoint", "hold")
#: Density functions phi of the coverage task.
DENSITY_KINDS = ("uniform", "gaussian")

#: Defaults of the top-level fields.
DEFAULT_DT = 0.02
DEFAULT_DURATION = 120.0
DEFAULT_SEED = 0
DEFAULT_MODE = "lockstep"


@dataclass(frozen=True)
class DensityConfig:
    """The density phi of the coverage task (eqs. 12-13).

    Parameters
    ----------
    kind : str
        ``"uniform"`` or ``"gaussian"``.
    mean : tuple of 2 floats or None
        Centre of the gaussian, world frame, m (gaussian only).
    sigma : float or None
        Standard deviation of the gaussian, m (gaussian only, > 0).
    """

    kind: str = "uniform"
    mean: tuple[float, float] | None = None
    sigma: float | None = None

    def to_map(self) -> dict[str, Any]:
        """The density as a plain map, as :func:`swarm_runtime.control.coverage.voronoi_centroid` takes it.

        Returns
        -------
        dict
            ``{"kind": "uniform"}`` or ``{"kind": "gaussian", "mean": [x, y], "sigma": s}``.
        """
        if self.kind == "gaussian":
            mean = [float(v) for v in self.mean] if self.mean is not None else None
            return {"kind": "gaussian", "mean": mean, "sigma": self.sigma}
        return {"kind": self.kind}


@dataclass(frozen=True)
class TaskConfig:
    """The task controller of a drone, producing u*.

    Parameters
    ----------
    kind : str
        ``"coverage"``, ``"waypoint"`` or ``"hold"``.
    k_prop : float
        Proportional gain (eq. 14 for coverage, towards ``goal`` for waypoint), >= 0.
    sensing_radius : float
        Sensing radius r of the range-limited Voronoi cell (eq. 12), m, > 0.
    density : DensityConfig
        The density phi of the coverage task.
    goal : tuple of 2 floats or None
        World-frame goal of the waypoint task, m; required (after merging) for every waypoint drone.
    """

    kind: str = "coverage"
    k_prop: float = 0.5
    sensing_radius: float = 3.0
    density: DensityConfig = DensityConfig()
    goal: tuple[float, float] | None = None

    def to_map(self) -> dict[str, Any]:
        """The task as a plain map (``goal`` only when set).

        Returns
        -------
        dict
            ``{"kind", "k_prop", "sensing_radius", "density"[, "goal"]}``.
        """
        out: dict[str, Any] = {
            "kind": self.kind,
            "k_prop": self.k_prop,
            "sensing_radius": self.sensing_radius,
            "density": self.density.to_map(),
        }
        if self.goal is not None:
            out["goal"] = [float(v) for v in self.goal]
        return out


@dataclass(frozen=True)
class WorldConfig:
    """The room and the world server's timing limits.

    Parameters
    ----------
    bounds : tuple of (x, y)
        Convex polygon Q, world frame, m, counter-clockwise.
    detection_range : float
        Range of the neighbour detection, m, > 0.
    stale_after : float
        Realtime mode: a command older than this (s) is replaced by hover.
    agent_timeout : float
        Lockstep mode: an agent silent this long (s) is treated as dead and its drone hovers.
    proximity_range : float
        Range of the all-round proximity sensor, m (>= 0): every other drone this close, in any direction,
        is in the detections' ``proximity``. 0 means no such sensor (the paper).
    """

    bounds: tuple[tuple[float, float], ...] = ((0.0, 0.0), (10.0, 0.0), (10.0, 6.0), (0.0, 6.0))
    detection_range: float = 6.0
    stale_after: float = 0.2
    agent_timeout: float = 2.0
    proximity_range: float = 0.0

    def to_map(self) -> dict[str, Any]:
        """The world as a plain map.

        Returns
        -------
        dict
            ``{"bounds": [[x, y], ...], "detection_range", "stale_after", "agent_timeout",
            "proximity_range"}``.
        """
        return {
            "bounds": [[float(x), float(y)] for x, y in self.bounds],
            "detection_range": self.detection_range,
            "stale_after": self.stale_after,
            "agent_timeout": self.agent_timeout,
            "proximity_range": self.proximity_range,
        }


@dataclass(frozen=True)
class DroneConfig:
    """One drone of a scenario.

    Parameters
    ----------
    id : int
        Drone id (>= 0, unique in the scenario).
    pose : tuple of 3 floats
        Initial pose ``(x, y, theta)``, world frame; theta in (-pi, pi].
    task : TaskConfig
        The resolved task: the global task with this drone's override keys merged in.
    """

    id: int
    pose: tuple[float, float, float]
    task: TaskConfig


@dataclass(frozen=True)
class Scenario:
    """A validated scenario. Build one with :func:`load_scenario` or :func:`scenario_from_map`.

    Parameters
    ----------
    name : str
        Scenario name (used in recording file names).
    dt : float
        World step, s.
    duration : float
        Sim time to run, s.
    seed : int
        Seed of every random choice of the run.
    mode : str
        ``"lockstep"`` or ``"realtime"``.
    world : WorldConfig
        Room and timing limits.
    cbf_enabled : bool
        Whether the agents filter u* through the FOV CBF QP.
    cbf : CbfParams
        The CBF parameters.
    task : TaskConfig
        The global task (before per-drone overrides; a waypoint global task may lack a goal if every
        drone supplies one).
    drones : tuple of DroneConfig
        The drones, in file order.
    description : str
        Free one-line description.
    tracking : TrackingParams or None
        The ``[tracking]`` table; None (absent) is off, and :meth:`to_map` then has no ``tracking``.
    sensor : SensorConfig or None
        The ``[sensor]`` table; None (absent) is perfect sensing, and :meth:`to_map` then has no ``sensor``.
    plant : PlantConfig or None
        The ``[plant]`` table; None (absent) is the kinematic plant (eq. 2), and :meth:`to_map` then has no
        ``plant``.
    """

    name: str
    dt: float
    duration: float
    seed: int
    mode: str
    world: WorldConfig
    cbf_enabled: bool
    cbf: CbfParams
    task: TaskConfig
    drones: tuple[DroneConfig, ...]
    description: str = ""
    tracking: TrackingParams | None = None
    sensor: SensorConfig | None = None
    plant: PlantConfig | None = None

    @property
    def ticks(self) -> int:
        """Number of world steps, ``round(duration / dt)``."""
        return round(self.duration / self.dt)

    @property
    def drone_ids(self) -> tuple[int, ...]:
        """Ids of the drones, in file order."""
        return tuple(d.id for d in self.drones)

    def drone(self, drone_id: int) -> DroneConfig:
        """The drone with id ``drone_id``.

        Parameters
        ----------
        drone_id : int
            The id to look up.

        Returns
        -------
        DroneConfig

        Raises
        ------
        KeyError
            If the scenario has no such drone.
        """
        for d in self.drones:
            if d.id == drone_id:
                return d
        raise KeyError(drone_id)

    def drone_controller(self, drone_id: int) -> DroneController:
        """The onboard controller of drone ``drone_id``, built from this scenario's parts.

        Without a proximity sensor (``world.proximity_range = 0``) the QP gets no proximity rows: it,
        and its OSQP instance (which would carry ``max_proximity`` unused rows through every ADMM
        iteration), is the paper's exactly.
        """
        params = self.cbf
        if self.world.proximity_range <= 0.0:
            params = dataclasses.replace(params, max_proximity=0)
        if params.range_row:  # the range row keeps neighbours within the camera's range
            params = dataclasses.replace(params, detection_range=self.world.detection_range)
        return DroneController(
            self.drone(drone_id).task,
            self.world.bounds,
            params,
            cbf_enabled=self.cbf_enabled,
            tracking=self.tracking,
            dt=self.dt,
        )

    def to_map(self) -> dict[str, Any]:
        """The scenario as the TOML structure, every default filled in, plain Python types.

        Per-drone ``task`` holds only the keys in which the drone's resolved task differs from the
        global task, and is left out where there are none. ``scenario_from_map(s.to_map()) == s``.

        Returns
        -------
        dict
            Lists, not tuples; writable by msgpack and tomli_w.
        """
        cbf: dict[str, Any] = {"enabled": bool(self.cbf_enabled)}
        for f in dataclasses.fields(CbfParams):
            if f.name == "neighbor_model" and self.cbf.neighbor_model == f.default:
                continue  # the paper's model: the TOML a scenario always resolved to
            # detection_range is the world's; the range row's fields are written when it is on or they
            # were set, so that a scenario without it resolves to the TOML it always did.
            if f.name == "detection_range" or (
                f.name in _RANGE_ROW_FIELDS
                and not self.cbf.range_row
                and getattr(self.cbf, f.name) == f.default
            ):
                continue
            if f.name in _LAG_FIELDS and not self.cbf.lag and getattr(self.cbf, f.name) == f.default:
                continue
            cbf[f.name] = plain(getattr(self.cbf, f.name))
        global_task = self.task.to_map()
        drones = []
        for d in self.drones:
            entry: dict[str, Any] = {"id": d.id, "pose": [float(v) for v in d.pose]}
            override = {k: v for k, v in d.task.to_map().items() if global_task.get(k) != v}
            if override:
                entry["task"] = override
            drones.append(entry)
        out: dict[str, Any] = {
            "name": self.name,
            "description": self.description,
            "dt": self.dt,
            "duration": self.duration,
            "seed": self.seed,
            "mode": self.mode,
            "world": self.world.to_map(),
            "cbf": cbf,
            "task": global_task,
            "drones": drones,
        }
        if self.tracking is not None:
            out["tracking"] = {
                f.name: plain(getattr(self.tracking, f.name)) for f in dataclasses.fields(TrackingParams)
            }
        if self.sensor is not None:
            out["sensor"] = self.sensor.to_map()
        if self.plant is not None:
            out["plant"] = self.plant.to_map()
        return out

    def to_toml(self) -> str:
        """The scenario as TOML text (:meth:`to_map` written compactly; parses back to the same map).

        Returns
        -------
        str
        """
        return dumps_toml(self.to_map())
