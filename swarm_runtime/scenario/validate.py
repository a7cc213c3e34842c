"""The one validator of scenarios: a map (parsed TOML, or decoded msgpack) to a :class:`Scenario`.

Every field is checked; the first problem found raises :class:`~swarm_runtime.errors.ScenarioError` whose
``field`` is the dotted path of the offending field (``cbf.beta_deg``, ``drones[1].pose``, ...).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

from swarm_runtime.control.cbf import NEIGHBOR_MODELS, RELAXATIONS, CbfParams
from swarm_runtime.control.params import DYNAMICS
from swarm_runtime.control.tracking import TrackingParams
from swarm_runtime.errors import ParameterError, ScenarioError

from . import fields
from .plant import parse_plant
from .schema import (
    DEFAULT_DT,
    DEFAULT_DURATION,
    DEFAULT_MODE,
    DEFAULT_SEED,
    DENSITY_KINDS,
    MODES,
    TASK_KINDS,
    DensityConfig,
    DroneConfig,
    Scenario,
    TaskConfig,
    WorldConfig,
)
from .sensing import parse_sensor
from .toml_io import loads_toml, naming_source

__all__ = ["scenario_from_map", "scenario_from_toml", "with_overrides"]

_TOP_FIELDS = ("name", "description", "dt", "duration", "seed", "mode", "world", "cbf", "task", "drones")
_TOP_FIELDS += ("tracking",)  # the [tracking] table (control/tracking.py)
_TRACKING_FIELDS = tuple(f.name for f in dataclasses.fields(TrackingParams))
_TOP_FIELDS += ("sensor",)  # the [sensor] table (scenario/sensing.py)
_TOP_FIELDS += ("plant",)  # the [plant] table (scenario/plant.py)
_WORLD_FIELDS = ("bounds", "detection_range", "stale_after", "agent_timeout", "proximity_range")
_TASK_FIELDS = ("kind", "k_prop", "sensing_radius", "density", "goal")
_DRONE_FIELDS = ("id", "pose", "task")
# detection_range is world.detection_range, handed to the CBF by Scenario.drone_controller: not a [cbf] field.
_CBF_PARAM_FIELDS = tuple(f.name for f in dataclasses.fields(CbfParams) if f.name != "detection_range")
_CBF_FIELDS = ("enabled", *_CBF_PARAM_FIELDS)

Bounds = tuple[fields.Point, ...]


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
    with naming_source(source):
        return _parse_scenario(data, default_name)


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
    return scenario_from_map(loads_toml(text, source), source, default_name=default_name)


def _parse_world(value: Any) -> WorldConfig:
    table = fields.table(value, "world", _WORLD_FIELDS)
    default = WorldConfig()
    bounds = fields.convex_polygon(table["bounds"], "world.bounds") if "bounds" in table else default.bounds

    def get(key: str) -> Any:
        return table.get(key, getattr(default, key))

    return WorldConfig(
        bounds=bounds,
        detection_range=fields.positive(get("detection_range"), "world.detection_range", " m"),
        stale_after=fields.positive(get("stale_after"), "world.stale_after", " s"),
        agent_timeout=fields.positive(get("agent_timeout"), "world.agent_timeout", " s"),
        proximity_range=fields.non_negative(get("proximity_range"), "world.proximity_range", " m"),
    )


def _cbf_value(key: str, raw: Any) -> Any:
    """One ``[cbf]`` field checked, in the type of its :class:`CbfParams` field."""
    name = f"cbf.{key}"
    if key == "beta_deg":
        beta = fields.number(raw, name)
        if not 0.0 < beta < 180.0:
            raise ScenarioError(name, f"must be in (0, 180) degrees, got {fields.show(raw)}")
        return beta
    if key in ("safe_distance", "v_max", "omega_max", "gamma_f", "gamma_s", "gamma_r"):
        return fields.positive(raw, name)
    if key == "tau_v":
        return fields.positive(raw, name, " s")
    if key == "lag_gain":
        gain = fields.positive(raw, name)
        if gain < 1.0:
            raise ScenarioError(
                name, f"must be >= 1 (kappa / tau_v no slower than the plant), got {fields.show(raw)}"
            )
        return gain
    if key == "accel_max":
        return fields.positive(raw, name, " m/s^2")
    if key == "dynamics":
        return fields.choice(raw, name, DYNAMICS)
    if key == "range_row":
        return fields.boolean(raw, name)
    if key in ("max_neighbors", "max_proximity"):
        return fields.integer(raw, name, 0)
    if key == "speed_polygon_sides":
        return fields.integer(raw, name, 3)
    if key == "relaxation":
        return fields.choice(raw, name, RELAXATIONS)
    if key == "neighbor_model":
        return fields.choice(raw, name, NEIGHBOR_MODELS)
    if key == "H":
        H = fields.vector(raw, name, 3, "the diagonal [h_vx, h_vy, h_omega]")
        if not all(h > 0.0 for h in H):
            raise ScenarioError(name, f"must be 3 numbers > 0, got {fields.show(raw)}")
        return H
    # a CbfParams field added later: CbfParams itself checks it
    return tuple(raw) if isinstance(raw, list) else raw


def _parse_cbf(value: Any) -> tuple[bool, CbfParams]:
    table = fields.table(value, "cbf", _CBF_FIELDS)
    enabled = fields.boolean(table.get("enabled", True), "cbf.enabled")
    kwargs = {key: _cbf_value(key, raw) for key, raw in table.items() if key != "enabled"}
    try:
        params = CbfParams(**kwargs)
    except ParameterError as exc:
        words = str(exc).split()
        culprit = words[0] if words and words[0] in _CBF_PARAM_FIELDS else ""
        raise ScenarioError(fields.join("cbf", culprit), str(exc)) from None
    except TypeError as exc:
        raise ScenarioError("cbf", str(exc)) from None
    return enabled, params


def _parse_tracking(value: Any, cbf: CbfParams) -> TrackingParams:
    """The ``[tracking]`` table: each field checked and named (``enabled`` defaults to true when present).

    ``accel_max`` left out is ``cbf.accel_max`` under ``cbf.dynamics = "lag"`` (one parameter bounds the
    neighbours' acceleration in the rows and in the estimator), else 0.1 m/s^2, the value every recording
    and sweep row before the lag rows was made with."""
    table = fields.table(value, "tracking", _TRACKING_FIELDS)
    kwargs: dict[str, Any] = {"enabled": fields.boolean(table.get("enabled", True), "tracking.enabled")}
    if cbf.lag:
        kwargs["accel_max"] = cbf.accel_max
    for key in ("timeout", "epsilon0", "accel_max", "velocity_floor"):
        if key in table:
            kwargs[key] = fields.non_negative(table[key], f"tracking.{key}")
    if "epsilon1" in table:
        e1 = fields.non_negative(table["epsilon1"], "tracking.epsilon1")
        if not e1 < 1.0:
            raise ScenarioError("tracking.epsilon1", f"must be a fraction of the range in [0, 1), got {e1}")
        kwargs["epsilon1"] = e1
    if "velocity_window" in table:
        kwargs["velocity_window"] = fields.positive(
            table["velocity_window"], "tracking.velocity_window", " s"
        )
    try:
        return TrackingParams(**kwargs)
    except ParameterError as exc:
        raise ScenarioError(fields.join("tracking", str(exc).split()[0]), str(exc)) from None


def _parse_density(value: Any, field_name: str) -> DensityConfig:
    kind = fields.choice(
        fields.mapping(value, field_name).get("kind", "uniform"), f"{field_name}.kind", DENSITY_KINDS
    )
    if kind == "uniform":
        fields.table(value, field_name, ("kind",))
        return DensityConfig()
    fields.table(value, field_name, ("kind", "mean", "sigma"))
    for key in ("mean", "sigma"):
        if key not in value:
            raise ScenarioError(f"{field_name}.{key}", "required for a gaussian density")
    mean = fields.point(value["mean"], f"{field_name}.mean")
    sigma = fields.positive(value["sigma"], f"{field_name}.sigma", " m")
    return DensityConfig(kind="gaussian", mean=mean, sigma=sigma)


def _parse_task(value: Any, field_name: str, bounds: Bounds, *, require_goal: bool) -> TaskConfig:
    table = fields.table(value, field_name, _TASK_FIELDS)
    default = TaskConfig()
    kind = fields.choice(table.get("kind", default.kind), f"{field_name}.kind", TASK_KINDS)
    k_prop = fields.non_negative(table.get("k_prop", default.k_prop), f"{field_name}.k_prop")
    sensing_radius = fields.positive(
        table.get("sensing_radius", default.sensing_radius), f"{field_name}.sensing_radius", " m"
    )
    density = (
        _parse_density(table["density"], f"{field_name}.density") if "density" in table else DensityConfig()
    )
    goal: fields.Point | None = None
    if "goal" in table:
        goal = fields.point(table["goal"], f"{field_name}.goal")
        if not fields.inside(goal, bounds):
            raise ScenarioError(f"{field_name}.goal", f"goal {list(goal)} lies outside world.bounds")
    if require_goal and kind == "waypoint" and goal is None:
        raise ScenarioError(f"{field_name}.goal", "a waypoint task needs a goal [x, y]")
    return TaskConfig(kind=kind, k_prop=k_prop, sensing_radius=sensing_radius, density=density, goal=goal)


def _parse_name(data: Mapping[str, Any], default_name: str | None) -> str:
    if "name" not in data:
        if default_name is None:
            raise ScenarioError("name", "required (a scenario not loaded from a file must be named)")
        return default_name
    name = fields.string(data["name"], "name")
    if not name.strip() or name != name.strip():
        raise ScenarioError("name", f"must be non-empty without surrounding blanks, got {name!r}")
    if "/" in name or "\\" in name or any(ord(c) < 32 or ord(c) == 127 for c in name):
        raise ScenarioError("name", f"must not contain path separators or control characters, got {name!r}")
    return name


def _parse_drone(
    entry: Any, prefix: str, seen: dict[int, int], world: WorldConfig, task_raw: Any, task: TaskConfig
) -> tuple[int, fields.Point, float, TaskConfig]:
    """One ``[[drones]]`` entry: an id not in ``seen``, a position in the room, heading and resolved task."""
    table = fields.table(entry, prefix, _DRONE_FIELDS)
    for key in ("id", "pose"):
        if key not in table:
            raise ScenarioError(f"{prefix}.{key}", "required")
    drone_id = fields.integer(table["id"], f"{prefix}.id", 0)
    if drone_id in seen:
        raise ScenarioError(f"{prefix}.id", f"duplicate drone id {drone_id} (also drones[{seen[drone_id]}])")
    x, y, theta = fields.vector(table["pose"], f"{prefix}.pose", 3, "a pose [x, y, theta]")
    if not fields.inside((x, y), world.bounds):
        raise ScenarioError(f"{prefix}.pose", f"position [{x}, {y}] lies outside world.bounds")
    if "task" in table:
        override = fields.mapping(table["task"], f"{prefix}.task")
        drone_task = _parse_task({**task_raw, **override}, f"{prefix}.task", world.bounds, require_goal=True)
    else:
        if task.kind == "waypoint" and task.goal is None:
            raise ScenarioError(f"{prefix}.task.goal", "a waypoint task needs a goal [x, y]")
        drone_task = task
    return drone_id, (x, y), theta, drone_task


def _parse_drones(
    data: Mapping[str, Any], world: WorldConfig, cbf: CbfParams, task_raw: Any, task: TaskConfig
) -> tuple[DroneConfig, ...]:
    """The ``[[drones]]`` array: each entry, unique ids, starts at least ``cbf.safe_distance`` apart."""
    if "drones" not in data:
        raise ScenarioError("drones", "required: at least one [[drones]] entry")
    drones_raw = data["drones"]
    if not isinstance(drones_raw, list | tuple):
        raise ScenarioError("drones", f"expected an array of tables, got {fields.type_name(drones_raw)}")
    if not drones_raw:
        raise ScenarioError("drones", "a scenario needs at least one drone")
    drones: list[DroneConfig] = []
    seen: dict[int, int] = {}
    for i, entry in enumerate(drones_raw):
        prefix = f"drones[{i}]"
        drone_id, (x, y), theta, drone_task = _parse_drone(entry, prefix, seen, world, task_raw, task)
        seen[drone_id] = i
        for other in drones:
            distance = math.hypot(x - other.pose[0], y - other.pose[1])
            if distance < cbf.safe_distance:
                raise ScenarioError(
                    f"{prefix}.pose",
                    f"drones {other.id} and {drone_id} start {distance:.3f} m apart, closer than "
                    f"cbf.safe_distance = {cbf.safe_distance} m",
                )
        drones.append(DroneConfig(id=drone_id, pose=(x, y, fields.wrap_angle(theta)), task=drone_task))
    return tuple(drones)


def _parse_scenario(data: Mapping[str, Any], default_name: str | None) -> Scenario:
    fields.table(data, "", _TOP_FIELDS)
    name = _parse_name(data, default_name)
    description = fields.string(data.get("description", ""), "description")
    dt = fields.positive(data.get("dt", DEFAULT_DT), "dt", " s")
    duration = fields.positive(data.get("duration", DEFAULT_DURATION), "duration", " s")
    if duration < dt:
        raise ScenarioError("duration", f"must be >= dt = {dt} s, got {duration}")
    seed = fields.integer(data.get("seed", DEFAULT_SEED), "seed", 0)
    mode = fields.choice(data.get("mode", DEFAULT_MODE), "mode", MODES)
    world = _parse_world(data.get("world", {}))
    cbf_enabled, cbf = _parse_cbf(data.get("cbf", {}))
    if cbf.lag and cbf.lag_gain * dt > cbf.tau_v:
        # psi_dot >= -(kappa / tau_v) psi sampled once a tick: a rate past 1 / dt overshoots (the rows chase
        # their own last answer and the QP turns infeasible).
        raise ScenarioError(
            "cbf.lag_gain",
            f"kappa = {cbf.lag_gain} makes the rows' rate kappa / tau_v = {cbf.lag_gain / cbf.tau_v:.3g} /s faster "
            f"than the tick 1 / dt = {1.0 / dt:.3g} /s: lower it or raise cbf.tau_v to >= {cbf.lag_gain * dt:.3g} s",
        )
    task_raw = data.get("task", {})
    task = _parse_task(task_raw, "task", world.bounds, require_goal=False)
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
        drones=_parse_drones(data, world, cbf, task_raw, task),
        description=description,
        tracking=_parse_tracking(data["tracking"], cbf) if "tracking" in data else None,
        sensor=parse_sensor(data["sensor"]) if "sensor" in data else None,
        plant=parse_plant(data["plant"], dt) if "plant" in data else None,
    )


def with_overrides(
    scenario: Scenario,
    *,
    duration: float | None = None,
    mode: str | None = None,
    cbf_enabled: bool | None = None,
    seed: int | None = None,
) -> Scenario:
    """A copy of ``scenario`` with command-line overrides applied, validated again (the validator's own
    module: it builds the scenario classes, which therefore never import it).

    Parameters
    ----------
    scenario : Scenario
        The scenario to start from.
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
    data = scenario.to_map()
    for key, value in (("duration", duration), ("mode", mode), ("seed", seed)):
        if value is not None:
            data[key] = value
    if cbf_enabled is not None:
        data["cbf"]["enabled"] = cbf_enabled
    return scenario_from_map(data, source="<overrides>")
