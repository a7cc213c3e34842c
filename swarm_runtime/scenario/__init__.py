"""Scenarios: the TOML file format of DESIGN.md, its defaults, its validation and the built-in scenarios.

The package, one concept a module: :mod:`.schema` (the config dataclasses and their defaults),
:mod:`.fields` (the check of one field), :mod:`.validate` (the validator), :mod:`.builtin` (the built-in
scenarios and :func:`load_scenario`), :mod:`.recorded` (a recording's scenario, under the defaults it was
made with) and :mod:`.toml_io` (TOML text in and out).

A scenario fixes everything a run needs: the world step and duration, the clock mode, the room, the CBF
parameters, the task and the drones' initial poses. :func:`scenario_from_map` is the one validator: the
TOML loaders, the command-line overrides (:func:`with_overrides`) and a scenario received as a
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

    [sensor.camera]               # optional (absent = perfect sensing); also [sensor.proximity]
    bearing_std_deg = 0.5         # noise, dropouts, latency, frame period: see scenario/sensing.py

    [plant]                       # optional (absent = kinematic, eq. 2); "lag" or "crazyflow": scenario/plant.py
    kind = "lag"

    [[drones]]
    id = 0
    pose = [2.0, 3.0, 0.0]        # x, y (m), theta (rad, normalised to (-pi, pi])
    task = { kind = "waypoint", goal = [8, 3] }   # optional per-drone override of [task] keys

A per-drone ``task`` overrides the global ``[task]`` key by key; ``density``, when overridden, is
replaced as a whole.
"""

from .builtin import builtin_names, builtin_path, builtin_summary, load_scenario
from .plant import PLANT_KINDS, PlantConfig
from .recorded import RECORDED_DEFAULTS, scenario_as_recorded
from .schema import (
    DENSITY_KINDS,
    MODES,
    TASK_KINDS,
    DensityConfig,
    DroneConfig,
    Scenario,
    TaskConfig,
    WorldConfig,
)
from .validate import scenario_from_map, scenario_from_toml, with_overrides

__all__ = [
    "DENSITY_KINDS",
    "MODES",
    "PLANT_KINDS",
    "RECORDED_DEFAULTS",
    "TASK_KINDS",
    "DensityConfig",
    "DroneConfig",
    "PlantConfig",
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
    "with_overrides",
]
