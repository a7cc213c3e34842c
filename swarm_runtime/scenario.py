"""Scenarios: the TOML file format of DESIGN.md, its defaults, its validation and the built-in scenarios.

A scenario fixes everything a run needs: the world step and duration, the clock mode, the room, the CBF
parameters, the task and the drones' initial poses. :func:`scenario_from_map` is the one validator: the
TOML loaders, the command-line overrides (:meth:`Scenario.with_overrides`) and a scenario received as a
map over Zenoh all pass through it. Every field is checked; the first problem found raises
:class:`~swarm_runtime.errors.ScenarioError` whose ``field`` is the dotted path of the offending field
(``cbf.beta_deg``, ``drones[1].pose``, ``task.density.sigma``, ...).

File format (every field but ``drones`` and, for a string, ``name`` is optional)::

    name = "paper-coverage"       # defaults to the file stem when loaded from a file
    description = "one line"      # shown by `swarm list`
    dt = 0.02                     # s, world step (> 0)
    duration = 120.0              # s of sim time (>= dt)
    seed = 0                      # int >= 0
    mode = "lockstep"             # or "realtime"

    [world]
    bounds = [[0, 0], [10, 0], [10, 6], [0, 6]]   # convex polygon, m; stored counter-clockwise
    detection_range = 6.0
    stale_after = 0.2
    agent_timeout = 2.0
    proximity_range = 0.0         # m, all-round proximity sensor (>= 0); 0 = none, the paper

    [cbf]                         # the fields of CbfParams, plus `enabled`
    enabled = true
    beta_deg = 100.0
    ...
    max_proximity = 5             # sensed drones that get a distance row (int >= 0)
    relaxation = "safety-first"   # or "uniform"

    [task]
    kind = "coverage"             # "coverage" | "waypoint" | "hold"
    k_prop = 0.5
    sensing_radius = 3.0
    density = { kind = "uniform" }   # or { kind = "gaussian", mean = [x, y], sigma = s }
    # goal = [x, y]               # waypoint only

    [[drones]]
    id = 0
    pose = [2.0, 3.0, 0.0]        # x, y (m), theta (rad, normalised to (-pi, pi])
    task = { kind = "waypoint", goal = [8, 3] }   # optional per-drone override of [task] keys

A per-drone ``task`` overrides the global ``[task]`` key by key; ``density``, when overridden, is
replaced as a whole.
"""

from __future__ import annotations

import dataclasses
import math
import pathlib
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from importlib import resources
from typing import Any

import tomli_w

from swarm_runtime.control.cbf import RELAXATIONS, CbfParams
from swarm_runtime.control.controller import DroneController
from swarm_runtime.errors import ParameterError, ScenarioError

__all__ = [
    "DENSITY_KINDS",
    "MODES",
    "TASK_KINDS",
    "DensityConfig",
    "DroneConfig",
    "Scenario",
    "TaskConfig",
    "WorldConfig",
    "builtin_names",
    "builtin_path",
    "builtin_summary",
    "load_scenario",
    "scenario_as_recorded",
    "scenario_from_map",
    "scenario_from_toml",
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

#: Largest integer accepted for ``seed`` and drone ids (TOML integers are 64-bit signed).
_MAX_INT = 2**63 - 1
#: Largest scenario file read, bytes.
_MAX_FILE_BYTES = 4 * 1024 * 1024
#: Tolerance, metres, for "on the boundary" of the room.
_GEOM_EPS = 1e-9

_TOP_FIELDS = ("name", "description", "dt", "duration", "seed", "mode", "world", "cbf", "task", "drones")
_WORLD_FIELDS = ("bounds", "detection_range", "stale_after", "agent_timeout", "proximity_range")
_TASK_FIELDS = ("kind", "k_prop", "sensing_radius", "density", "goal")
_DRONE_FIELDS = ("id", "pose", "task")
_CBF_PARAM_FIELDS = tuple(f.name for f in dataclasses.fields(CbfParams))
_CBF_FIELDS = ("enabled", *_CBF_PARAM_FIELDS)


# --------------------------------------------------------------------------------------------------------
# Data model
# --------------------------------------------------------------------------------------------------------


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
        return DroneController(
            self.drone(drone_id).task, self.world.bounds, params, cbf_enabled=self.cbf_enabled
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
            cbf[f.name] = _plain(getattr(self.cbf, f.name))
        global_task = self.task.to_map()
        drones = []
        for d in self.drones:
            entry: dict[str, Any] = {"id": d.id, "pose": [float(v) for v in d.pose]}
            override = {k: v for k, v in d.task.to_map().items() if global_task.get(k) != v}
            if override:
                entry["task"] = override
            drones.append(entry)
        return {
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

    def to_toml(self) -> str:
        """The scenario as TOML text (:meth:`to_map` written compactly; parses back to the same map).

        Returns
        -------
        str
        """
        return _dumps_toml(self.to_map())

    def with_overrides(
        self,
        *,
        duration: float | None = None,
        mode: str | None = None,
        cbf_enabled: bool | None = None,
        seed: int | None = None,
    ) -> Scenario:
        """A copy with command-line overrides applied, validated again.

        Parameters
        ----------
        duration : float, optional
            New sim duration, s.
        mode : str, optional
            New clock mode.
        cbf_enabled : bool, optional
            Enable or disable the CBF filter (``--no-cbf``).
        seed : int, optional
            New seed.

        Returns
        -------
        Scenario

        Raises
        ------
        ScenarioError
            If an override is invalid (the field is named as in the file: ``duration``, ``cbf.enabled``...).
        """
        data = self.to_map()
        if duration is not None:
            data["duration"] = duration
        if mode is not None:
            data["mode"] = mode
        if cbf_enabled is not None:
            data["cbf"]["enabled"] = cbf_enabled
        if seed is not None:
            data["seed"] = seed
        return scenario_from_map(data, source="<overrides>")


# --------------------------------------------------------------------------------------------------------
# Loading
# --------------------------------------------------------------------------------------------------------


def scenario_from_map(
    data: Mapping[str, Any], source: str = "<map>", *, default_name: str | None = None
) -> Scenario:
    """Validate a scenario map (the TOML structure) and build the :class:`Scenario`.

    Parameters
    ----------
    data : Mapping
        The scenario as parsed from TOML or decoded from msgpack.
    source : str
        Where the map came from; a real file name is appended to error reasons.
    default_name : str, optional
        The name to use when ``name`` is absent (the file stem); without it ``name`` is required.

    Returns
    -------
    Scenario

    Raises
    ------
    ScenarioError
        On the first invalid, unknown or missing field, naming it.
    """
    try:
        return _parse_scenario(data, default_name)
    except ScenarioError as exc:
        if source and not source.startswith("<"):
            raise ScenarioError(exc.field, f"{exc.reason} (in {source})") from None
        raise


def scenario_from_toml(text: str, source: str = "<string>", *, default_name: str | None = None) -> Scenario:
    """Parse and validate a scenario from TOML text.

    Parameters
    ----------
    text : str
        The TOML document.
    source : str
        Where the text came from (for messages).
    default_name : str, optional
        The name to use when the document has no ``name``.

    Returns
    -------
    Scenario

    Raises
    ------
    ScenarioError
        ``field="<toml>"`` on a syntax error (the reason gives line and column), else as
        :func:`scenario_from_map`.
    """
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        where = "" if source.startswith("<") else f" in {source}"
        raise ScenarioError("<toml>", f"invalid TOML{where}: {exc}") from None
    return scenario_from_map(data, source, default_name=default_name)


#: What a field absent from a recorded scenario meant before the field existed (a recording made since
#: holds every field): the relaxation of an infeasible QP was the uniform one.
RECORDED_DEFAULTS: dict[str, dict[str, Any]] = {"cbf": {"relaxation": "uniform"}}


def scenario_as_recorded(data: Mapping[str, Any] | str, source: str = "<recording>") -> Scenario:
    """Validate a scenario map read back from a recording: as :func:`scenario_from_map`, except that a field
    the recording predates takes the value it had then (:data:`RECORDED_DEFAULTS`), so that re-running
    the controllers on an old recording (``swarm verify``) runs the controllers that made it.

    Parameters
    ----------
    data : Mapping or str
        The recorded scenario: its TOML text, or the config message's map.
    source : str
        Where it came from (for messages).

    Returns
    -------
    Scenario

    Raises
    ------
    ScenarioError
        As :func:`scenario_from_toml` / :func:`scenario_from_map`.
    """
    if isinstance(data, str):
        try:
            data = tomllib.loads(data)
        except tomllib.TOMLDecodeError as exc:
            raise ScenarioError("<toml>", f"invalid TOML in {source}: {exc}") from None
    filled = dict(data)
    for table, defaults in RECORDED_DEFAULTS.items():
        section = filled.get(table, {})
        if isinstance(section, Mapping):
            filled[table] = {**defaults, **section}
    return scenario_from_map(filled, source)


def load_scenario(name_or_path: str) -> Scenario:
    """Load a built-in scenario by name or a scenario file by path.

    A string without a path separator that does not end in ``.toml`` and names a built-in is that built-in;
    anything else is a file path. A file without ``name`` is named after its stem.

    Parameters
    ----------
    name_or_path : str
        ``"paper-coverage"`` or ``"path/to/file.toml"``.

    Returns
    -------
    Scenario

    Raises
    ------
    ScenarioError
        ``field="scenario"`` if no such built-in or file exists or the file cannot be read; otherwise as
        :func:`scenario_from_toml`.
    """
    text = str(name_or_path)
    looks_like_path = "/" in text or "\\" in text or text.endswith(".toml")
    if not looks_like_path and text in builtin_names():
        resource = _builtin_resource(text)
        return scenario_from_toml(resource.read_text(encoding="utf-8"), f"built-in {text}", default_name=text)
    path = pathlib.Path(text)
    if not path.is_file():
        if looks_like_path or path.exists():
            reason = f"no scenario file {text!r}" + (" (not a regular file)" if path.exists() else "")
        else:
            reason = f"no built-in scenario or file named {text!r}; built-ins: {', '.join(builtin_names())}"
        raise ScenarioError("scenario", reason)
    try:
        if path.stat().st_size > _MAX_FILE_BYTES:
            raise ScenarioError("scenario", f"{text}: file larger than {_MAX_FILE_BYTES} bytes")
        raw = path.read_bytes()
    except OSError as exc:
        raise ScenarioError("scenario", f"cannot read {text}: {exc.strerror or exc}") from None
    try:
        content = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError("scenario", f"{text} is not UTF-8 text: {exc}") from None
    return scenario_from_toml(content, str(path), default_name=path.stem)


def _builtin_dir() -> Any:
    return resources.files("swarm_runtime").joinpath("scenarios")


def _builtin_resource(name: str) -> Any:
    if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9_.-]+", name) or name not in builtin_names():
        raise ScenarioError(
            "scenario", f"no built-in scenario {name!r}; built-ins: {', '.join(builtin_names())}"
        )
    return _builtin_dir().joinpath(f"{name}.toml")


def builtin_names() -> list[str]:
    """Names of the built-in scenarios, sorted.

    Returns
    -------
    list of str
    """
    directory = _builtin_dir()
    if not directory.is_dir():
        return []
    return sorted(p.name[: -len(".toml")] for p in directory.iterdir() if p.name.endswith(".toml"))


def builtin_path(name: str) -> pathlib.Path:
    """File system path of a built-in scenario.

    Parameters
    ----------
    name : str
        A name from :func:`builtin_names`.

    Returns
    -------
    pathlib.Path

    Raises
    ------
    ScenarioError
        ``field="scenario"`` if there is no such built-in (or the package is not on a file system).
    """
    resource = _builtin_resource(name)
    path = pathlib.Path(str(resource))
    if not path.is_file():
        raise ScenarioError("scenario", f"built-in scenario {name!r} is not available as a file")
    return path


def builtin_summary() -> list[tuple[str, int, str, str]]:
    """One row per built-in scenario, for ``swarm list``.

    Returns
    -------
    list of (name, number of drones, task kind, description)
        The task kind is the drones' resolved task kind, or the distinct kinds in drone order joined by
        ``+`` (e.g. ``"waypoint+hold"``) when they differ. The description is its first line.
    """
    rows = []
    for name in builtin_names():
        sc = load_scenario(name)
        kinds = list(dict.fromkeys(d.task.kind for d in sc.drones))
        description = sc.description.strip().splitlines()[0] if sc.description.strip() else ""
        rows.append((name, len(sc.drones), "+".join(kinds), description))
    return rows


# --------------------------------------------------------------------------------------------------------
# Validation
# --------------------------------------------------------------------------------------------------------


def _join(prefix: str, key: str) -> str:
    return f"{prefix}.{key}" if prefix else key


def _show(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def _type_name(value: Any) -> str:
    return {bool: "boolean", int: "integer", float: "float", str: "string", list: "array", dict: "table"}.get(
        type(value), type(value).__name__
    )


def _table(value: Any, field_name: str, allowed: tuple[str, ...]) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise ScenarioError(
            field_name or "<map>", f"expected a table, got {_type_name(value)} {_show(value)}"
        )
    for key in value:
        if not isinstance(key, str) or key not in allowed:
            raise ScenarioError(
                _join(field_name, str(key)), f"unknown field; allowed here: {', '.join(allowed)}"
            )
    return value


def _number(value: Any, field_name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ScenarioError(field_name, f"expected a number, got {_type_name(value)} {_show(value)}")
    try:
        out = float(value)
    except OverflowError:
        raise ScenarioError(field_name, f"number too large: {_show(value)}") from None
    if not math.isfinite(out):
        raise ScenarioError(field_name, f"must be finite, got {_show(value)}")
    return out


def _positive(value: Any, field_name: str, unit: str = "") -> float:
    out = _number(value, field_name)
    if out <= 0.0:
        raise ScenarioError(field_name, f"must be > 0{unit}, got {_show(value)}")
    return out


def _non_negative(value: Any, field_name: str, unit: str = "") -> float:
    out = _number(value, field_name)
    if out < 0.0:
        raise ScenarioError(field_name, f"must be >= 0{unit}, got {_show(value)}")
    return out


def _integer(value: Any, field_name: str, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ScenarioError(field_name, f"expected an integer, got {_type_name(value)} {_show(value)}")
    if value < minimum:
        raise ScenarioError(field_name, f"must be an integer >= {minimum}, got {value}")
    if value > _MAX_INT:
        raise ScenarioError(field_name, f"must be <= {_MAX_INT}, got {value}")
    return int(value)


def _string(value: Any, field_name: str) -> str:
    if not isinstance(value, str):
        raise ScenarioError(field_name, f"expected a string, got {_type_name(value)} {_show(value)}")
    return value


def _choice(value: Any, field_name: str, choices: tuple[str, ...]) -> str:
    text = _string(value, field_name)
    if text not in choices:
        raise ScenarioError(field_name, f"must be one of {', '.join(choices)}; got {text!r}")
    return text


def _vector(value: Any, field_name: str, n: int, what: str) -> tuple[float, ...]:
    if not isinstance(value, list | tuple) or len(value) != n:
        raise ScenarioError(field_name, f"expected {what} ({n} numbers), got {_show(value)}")
    if any(isinstance(v, bool) or not isinstance(v, int | float) for v in value):
        raise ScenarioError(field_name, f"expected {what} ({n} numbers), got {_show(value)}")
    return tuple(_number(v, field_name) for v in value)


def _wrap_angle(theta: float) -> float:
    """theta wrapped to (-pi, pi] (idempotent on values already in range)."""
    wrapped = math.remainder(theta, 2.0 * math.pi)
    return math.pi if wrapped <= -math.pi else wrapped


def _cross(o: tuple[float, float], a: tuple[float, float], b: tuple[float, float]) -> float:
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])


def _parse_bounds(value: Any, field_name: str) -> tuple[tuple[float, float], ...]:
    if not isinstance(value, list | tuple):
        raise ScenarioError(field_name, f"expected an array of [x, y] points, got {_show(value)}")
    points = [tuple(_vector(p, f"{field_name}[{i}]", 2, "a point [x, y]")) for i, p in enumerate(value)]
    if len(points) < 3:
        raise ScenarioError(field_name, f"a polygon needs at least 3 points, got {len(points)}")
    n = len(points)
    area2 = sum(
        points[i][0] * points[(i + 1) % n][1] - points[(i + 1) % n][0] * points[i][1] for i in range(n)
    )
    scale = max(max(abs(c) for p in points for c in p), 1.0)
    if abs(area2) <= 1e-12 * scale * scale:
        raise ScenarioError(field_name, "polygon has zero area")
    if area2 < 0.0:  # clockwise: reverse, keeping the first point first
        points = [points[0], *points[:0:-1]]
    turning = 0.0
    for i in range(n):
        a, b, c = points[i - 1], points[i], points[(i + 1) % n]
        e1 = (b[0] - a[0], b[1] - a[1])
        e2 = (c[0] - b[0], c[1] - b[1])
        len1, len2 = math.hypot(*e1), math.hypot(*e2)
        if len1 == 0.0 or len2 == 0.0:
            raise ScenarioError(field_name, f"repeated vertex {list(b)}")
        cross = e1[0] * e2[1] - e1[1] * e2[0]
        dot = e1[0] * e2[0] + e1[1] * e2[1]
        eps = 1e-12 * len1 * len2
        if cross < -eps or (abs(cross) <= eps and dot < 0.0):
            raise ScenarioError(field_name, f"polygon is not convex (at vertex {list(b)})")
        turning += math.atan2(max(cross, 0.0), dot)
    if abs(turning - 2.0 * math.pi) > 1e-6:
        raise ScenarioError(field_name, "polygon is not convex (it winds more than once)")
    return tuple((float(x), float(y)) for x, y in points)


def _inside(point: tuple[float, float], bounds: tuple[tuple[float, float], ...]) -> bool:
    """Whether ``point`` lies in the closed convex CCW polygon ``bounds``."""
    n = len(bounds)
    for i in range(n):
        a, b = bounds[i], bounds[(i + 1) % n]
        length = math.hypot(b[0] - a[0], b[1] - a[1])
        if _cross(a, b, point) < -_GEOM_EPS * length:
            return False
    return True


def _parse_world(value: Any) -> WorldConfig:
    table = _table(value, "world", _WORLD_FIELDS)
    default = WorldConfig()
    bounds = _parse_bounds(table["bounds"], "world.bounds") if "bounds" in table else default.bounds
    return WorldConfig(
        bounds=bounds,
        detection_range=_positive(
            table.get("detection_range", default.detection_range), "world.detection_range", " m"
        ),
        stale_after=_positive(table.get("stale_after", default.stale_after), "world.stale_after", " s"),
        agent_timeout=_positive(
            table.get("agent_timeout", default.agent_timeout), "world.agent_timeout", " s"
        ),
        proximity_range=_non_negative(
            table.get("proximity_range", default.proximity_range), "world.proximity_range", " m"
        ),
    )


def _parse_cbf(value: Any) -> tuple[bool, CbfParams]:
    table = _table(value, "cbf", _CBF_FIELDS)
    enabled = table.get("enabled", True)
    if not isinstance(enabled, bool):
        raise ScenarioError("cbf.enabled", f"expected a boolean, got {_type_name(enabled)} {_show(enabled)}")
    kwargs: dict[str, Any] = {}
    for key, raw in table.items():
        if key == "enabled":
            continue
        name = f"cbf.{key}"
        if key == "beta_deg":
            beta = _number(raw, name)
            if not 0.0 < beta < 180.0:
                raise ScenarioError(name, f"must be in (0, 180) degrees, got {_show(raw)}")
            kwargs[key] = beta
        elif key in ("safe_distance", "v_max", "omega_max", "gamma_f", "gamma_s"):
            kwargs[key] = _positive(raw, name)
        elif key == "max_neighbors":
            kwargs[key] = _integer(raw, name, 0)
        elif key == "speed_polygon_sides":
            kwargs[key] = _integer(raw, name, 3)
        elif key == "max_proximity":
            kwargs[key] = _integer(raw, name, 0)
        elif key == "relaxation":
            kwargs[key] = _choice(raw, name, RELAXATIONS)
        elif key == "H":
            H = _vector(raw, name, 3, "the diagonal [h_vx, h_vy, h_omega]")
            if not all(h > 0.0 for h in H):
                raise ScenarioError(name, f"must be 3 numbers > 0, got {_show(raw)}")
            kwargs[key] = H
        else:  # a CbfParams field added later: CbfParams itself checks it
            kwargs[key] = tuple(raw) if isinstance(raw, list) else raw
    try:
        params = CbfParams(**kwargs)
    except ParameterError as exc:
        words = str(exc).split()
        culprit = words[0] if words and words[0] in _CBF_PARAM_FIELDS else ""
        raise ScenarioError(_join("cbf", culprit), str(exc)) from None
    except TypeError as exc:
        raise ScenarioError("cbf", str(exc)) from None
    return enabled, params


def _parse_density(value: Any, field_name: str) -> DensityConfig:
    if not isinstance(value, Mapping):
        raise ScenarioError(field_name, f"expected a table, got {_type_name(value)} {_show(value)}")
    kind = _choice(value.get("kind", "uniform"), f"{field_name}.kind", DENSITY_KINDS)
    if kind == "uniform":
        _table(value, field_name, ("kind",))
        return DensityConfig()
    _table(value, field_name, ("kind", "mean", "sigma"))
    for key in ("mean", "sigma"):
        if key not in value:
            raise ScenarioError(f"{field_name}.{key}", "required for a gaussian density")
    mean = _vector(value["mean"], f"{field_name}.mean", 2, "a point [x, y]")
    sigma = _positive(value["sigma"], f"{field_name}.sigma", " m")
    return DensityConfig(kind="gaussian", mean=(mean[0], mean[1]), sigma=sigma)


def _parse_task(
    value: Any, field_name: str, bounds: tuple[tuple[float, float], ...], *, require_goal: bool
) -> TaskConfig:
    table = _table(value, field_name, _TASK_FIELDS)
    default = TaskConfig()
    kind = _choice(table.get("kind", default.kind), f"{field_name}.kind", TASK_KINDS)
    k_prop = _number(table.get("k_prop", default.k_prop), f"{field_name}.k_prop")
    if k_prop < 0.0:
        raise ScenarioError(f"{field_name}.k_prop", f"must be >= 0, got {_show(table['k_prop'])}")
    sensing_radius = _positive(
        table.get("sensing_radius", default.sensing_radius), f"{field_name}.sensing_radius", " m"
    )
    density = (
        _parse_density(table["density"], f"{field_name}.density") if "density" in table else DensityConfig()
    )
    goal: tuple[float, float] | None = None
    if "goal" in table:
        g = _vector(table["goal"], f"{field_name}.goal", 2, "a point [x, y]")
        goal = (g[0], g[1])
        if not _inside(goal, bounds):
            raise ScenarioError(f"{field_name}.goal", f"goal {list(goal)} lies outside world.bounds")
    if require_goal and kind == "waypoint" and goal is None:
        raise ScenarioError(f"{field_name}.goal", "a waypoint task needs a goal [x, y]")
    return TaskConfig(kind=kind, k_prop=k_prop, sensing_radius=sensing_radius, density=density, goal=goal)


def _parse_name(data: Mapping[str, Any], default_name: str | None) -> str:
    if "name" not in data:
        if default_name is None:
            raise ScenarioError("name", "required (a scenario not loaded from a file must be named)")
        return default_name
    name = _string(data["name"], "name")
    if not name.strip() or name != name.strip():
        raise ScenarioError("name", f"must be non-empty without surrounding blanks, got {name!r}")
    if "/" in name or "\\" in name or any(ord(c) < 32 or ord(c) == 127 for c in name):
        raise ScenarioError("name", f"must not contain path separators or control characters, got {name!r}")
    return name


def _parse_scenario(data: Mapping[str, Any], default_name: str | None) -> Scenario:
    _table(data, "", _TOP_FIELDS)
    name = _parse_name(data, default_name)
    description = _string(data.get("description", ""), "description")
    dt = _positive(data.get("dt", DEFAULT_DT), "dt", " s")
    duration = _positive(data.get("duration", DEFAULT_DURATION), "duration", " s")
    if duration < dt:
        raise ScenarioError("duration", f"must be >= dt = {dt} s, got {duration}")
    seed = _integer(data.get("seed", DEFAULT_SEED), "seed", 0)
    mode = _choice(data.get("mode", DEFAULT_MODE), "mode", MODES)
    world = _parse_world(data.get("world", {}))
    cbf_enabled, cbf = _parse_cbf(data.get("cbf", {}))
    task_raw = data.get("task", {})
    task = _parse_task(task_raw, "task", world.bounds, require_goal=False)

    if "drones" not in data:
        raise ScenarioError("drones", "required: at least one [[drones]] entry")
    drones_raw = data["drones"]
    if not isinstance(drones_raw, list | tuple):
        raise ScenarioError("drones", f"expected an array of tables, got {_type_name(drones_raw)}")
    if not drones_raw:
        raise ScenarioError("drones", "a scenario needs at least one drone")
    drones: list[DroneConfig] = []
    seen: dict[int, int] = {}
    for i, entry in enumerate(drones_raw):
        prefix = f"drones[{i}]"
        table = _table(entry, prefix, _DRONE_FIELDS)
        for key in ("id", "pose"):
            if key not in table:
                raise ScenarioError(f"{prefix}.{key}", "required")
        drone_id = _integer(table["id"], f"{prefix}.id", 0)
        if drone_id in seen:
            raise ScenarioError(
                f"{prefix}.id", f"duplicate drone id {drone_id} (also drones[{seen[drone_id]}])"
            )
        seen[drone_id] = i
        x, y, theta = _vector(table["pose"], f"{prefix}.pose", 3, "a pose [x, y, theta]")
        if not _inside((x, y), world.bounds):
            raise ScenarioError(f"{prefix}.pose", f"position [{x}, {y}] lies outside world.bounds")
        if "task" in table:
            override = table["task"]
            if not isinstance(override, Mapping):
                raise ScenarioError(f"{prefix}.task", f"expected a table, got {_type_name(override)}")
            merged = {**task_raw, **override}
            drone_task = _parse_task(merged, f"{prefix}.task", world.bounds, require_goal=True)
        else:
            if task.kind == "waypoint" and task.goal is None:
                raise ScenarioError(f"{prefix}.task.goal", "a waypoint task needs a goal [x, y]")
            drone_task = task
        for other in drones:
            distance = math.hypot(x - other.pose[0], y - other.pose[1])
            if distance < cbf.safe_distance:
                raise ScenarioError(
                    f"{prefix}.pose",
                    f"drones {other.id} and {drone_id} start {distance:.3f} m apart, closer than "
                    f"cbf.safe_distance = {cbf.safe_distance} m",
                )
        drones.append(DroneConfig(id=drone_id, pose=(x, y, _wrap_angle(theta)), task=drone_task))

    return Scenario(
        name=name,
        dt=dt,
        duration=duration,
        seed=seed,
        mode=mode,
        world=world,
        cbf_enabled=cbf_enabled,
        cbf=cbf,
        task=task,
        drones=tuple(drones),
        description=description,
    )


# --------------------------------------------------------------------------------------------------------
# TOML writing
# --------------------------------------------------------------------------------------------------------


def _plain(value: Any) -> Any:
    """Tuples to lists, recursively (for msgpack / TOML writers)."""
    if isinstance(value, tuple | list):
        return [_plain(v) for v in value]
    if isinstance(value, Mapping):
        return {k: _plain(v) for k, v in value.items()}
    return value


def _toml_key(key: str) -> str:
    return key if re.fullmatch(r"[A-Za-z0-9_-]+", key) else _toml_value(key)


def _toml_value(value: Any) -> str:
    """One TOML value on one line; strings and non-finite floats are formatted by tomli_w."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float) and math.isfinite(value):
        return repr(value)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, Mapping):
        if not value:
            return "{}"
        return "{ " + ", ".join(f"{_toml_key(k)} = {_toml_value(v)}" for k, v in value.items()) + " }"
    return tomli_w.dumps({"v": value})[len("v = ") :].rstrip("\n")


def _dumps_toml(data: Mapping[str, Any]) -> str:
    """A compact, readable TOML document: scalars, then tables, then arrays of tables.

    Values nested below a table (e.g. ``density``, a drone's ``task``) are written inline.
    """
    scalars: list[str] = []
    sections: list[str] = []
    for key, value in data.items():
        if isinstance(value, Mapping):
            body = "".join(f"{_toml_key(k)} = {_toml_value(v)}\n" for k, v in value.items())
            sections.append(f"[{_toml_key(key)}]\n{body}")
        elif isinstance(value, list) and value and all(isinstance(v, Mapping) for v in value):
            for item in value:
                body = "".join(f"{_toml_key(k)} = {_toml_value(v)}\n" for k, v in item.items())
                sections.append(f"[[{_toml_key(key)}]]\n{body}")
        else:
            scalars.append(f"{_toml_key(key)} = {_toml_value(value)}\n")
    return "\n".join(["".join(scalars), *sections])
