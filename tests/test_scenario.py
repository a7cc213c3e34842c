"""Scenario loading, round-tripping, the built-ins' geometry and one test per validation error."""

from __future__ import annotations

import copy
import dataclasses
import math
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from helpers import assert_bad_field_exits_2

from swarm_runtime.control.cbf import CbfParams
from swarm_runtime.errors import ScenarioError
from swarm_runtime.scenario import (
    DensityConfig,
    Scenario,
    TaskConfig,
    WorldConfig,
    builtin_names,
    builtin_path,
    builtin_summary,
    load_scenario,
    scenario_as_recorded,
    scenario_from_map,
    scenario_from_toml,
    with_overrides,
)

BUILTINS = ("paper-coverage", "paper-validation", "ring-12")


def base_map() -> dict[str, Any]:
    """A small valid scenario map that each validation test breaks in one place."""
    return {
        "name": "t",
        "dt": 0.1,
        "duration": 1.0,
        "world": {"bounds": [[0, 0], [10, 0], [10, 6], [0, 6]]},
        "cbf": {"beta_deg": 100.0},
        "task": {"kind": "coverage", "density": {"kind": "uniform"}},
        "drones": [
            {"id": 0, "pose": [2.0, 3.0, 0.0]},
            {"id": 1, "pose": [4.0, 3.0, math.pi]},
        ],
    }


# --------------------------------------------------------------------------------------------------------
# Built-ins
# --------------------------------------------------------------------------------------------------------


def test_builtin_names() -> None:
    assert set(BUILTINS) <= set(builtin_names())
    for name in BUILTINS:
        assert builtin_path(name).is_file()


@pytest.mark.parametrize("name", BUILTINS)
def test_builtin_loads_and_round_trips(name: str) -> None:
    sc = load_scenario(name)
    assert sc.name == name
    assert sc.description
    assert scenario_from_toml(sc.to_toml()) == sc
    assert scenario_from_map(sc.to_map()) == sc
    assert tomllib.loads(sc.to_toml()) == sc.to_map()
    assert load_scenario(str(builtin_path(name))) == sc


def test_builtin_summary() -> None:
    rows = {row[0]: row for row in builtin_summary()}
    assert rows["paper-coverage"][1:3] == (3, "coverage")
    assert rows["ring-12"][1:3] == (12, "coverage")
    assert rows["paper-validation"][1] == 3
    assert all(row[3] for row in rows.values())


def test_paper_validation_contents() -> None:
    sc = load_scenario("paper-validation")
    assert (sc.dt, sc.duration, sc.ticks) == (0.02, 40.0, 2000)
    assert sc.task.kind == "hold" and sc.task.k_prop == 0.5
    assert sc.drone(0).pose == (2.0, 3.0, 0.0)
    assert sc.drone(0).task.kind == "waypoint" and sc.drone(0).task.goal == (8.0, 3.0)
    assert sc.drone(1).pose == (5.0, 3.8, 0.0) and sc.drone(1).task.kind == "hold"
    assert sc.drone(2).pose == (5.0, 2.2, 0.0) and sc.drone(2).task.kind == "hold"
    assert sc.cbf == CbfParams()
    with pytest.raises(KeyError):
        sc.drone(3)


def _sees(sc: Scenario, i: int, j: int) -> bool:
    xi, yi, th = sc.drone(i).pose
    xj, yj, _ = sc.drone(j).pose
    bearing = math.atan2(yj - yi, xj - xi) - th
    bearing = math.atan2(math.sin(bearing), math.cos(bearing))
    in_range = math.hypot(xj - xi, yj - yi) <= sc.world.detection_range
    return in_range and abs(math.degrees(bearing)) < sc.cbf.beta_deg / 2.0


def test_paper_coverage_geometry() -> None:
    sc = load_scenario("paper-coverage-symmetric")
    assert sc.duration == 120.0 and sc.task.kind == "coverage" and sc.task.density == DensityConfig()
    assert sc.cbf.beta_deg / 2.0 == 50.0
    for i in sc.drone_ids:
        for j in sc.drone_ids:
            if i != j:
                assert _sees(sc, i, j), (i, j)
        x, y, _ = sc.drone(i).pose
        assert math.hypot(x - 5.0, y - 3.0) == pytest.approx(0.8, abs=1e-6)


def test_ring_12_geometry() -> None:
    sc = load_scenario("ring-12")
    assert len(sc.drones) == 12 and sc.duration == 60.0
    assert sc.task.density == DensityConfig(kind="gaussian", mean=(7.0, 3.0), sigma=1.0)
    for d in sc.drones:
        x, y, th = d.pose
        assert math.hypot(x - 5.0, y - 3.0) == pytest.approx(2.0, abs=1e-6)
        to_centre = math.atan2(3.0 - y, 5.0 - x)
        assert math.cos(th - to_centre) == pytest.approx(1.0, abs=1e-9)
        assert -math.pi < th <= math.pi


# --------------------------------------------------------------------------------------------------------
# Defaults, normalisation, overrides, loading
# --------------------------------------------------------------------------------------------------------


def test_defaults_filled_in() -> None:
    sc = scenario_from_map({"name": "d", "drones": [{"id": 3, "pose": [1, 1, 0]}]})
    assert sc.mode == "lockstep" and sc.seed == 0 and sc.cbf_enabled
    assert sc.world == WorldConfig() and sc.cbf == CbfParams() and sc.task == TaskConfig()
    data = sc.to_map()
    assert data["cbf"]["enabled"] is True and data["cbf"]["H"] == [1.0, 1.0, 0.05]
    assert data["drones"] == [{"id": 3, "pose": [1.0, 1.0, 0.0]}]
    assert isinstance(data["world"]["bounds"][0], list)


def test_theta_normalised_and_bounds_made_ccw() -> None:
    data = base_map()
    data["world"]["bounds"] = [[0, 0], [0, 6], [10, 6], [10, 0]]  # clockwise
    data["drones"][0]["pose"] = [2.0, 3.0, 3 * math.pi / 2]
    data["drones"][1]["pose"] = [4.0, 3.0, -math.pi]
    sc = scenario_from_map(data)
    assert sc.world.bounds == ((0.0, 0.0), (10.0, 0.0), (10.0, 6.0), (0.0, 6.0))
    assert sc.drone(0).pose[2] == pytest.approx(-math.pi / 2)
    assert sc.drone(1).pose[2] == math.pi


def test_per_drone_task_merge_and_to_map_diff() -> None:
    data = base_map()
    data["task"] = {"kind": "coverage", "k_prop": 0.7}
    data["drones"][1]["task"] = {"kind": "waypoint", "goal": [8, 3]}
    sc = scenario_from_map(data)
    assert sc.drone(1).task == TaskConfig(kind="waypoint", k_prop=0.7, goal=(8.0, 3.0))
    assert sc.drone(0).task == sc.task
    drones = sc.to_map()["drones"]
    assert "task" not in drones[0]
    assert drones[1]["task"] == {"kind": "waypoint", "goal": [8.0, 3.0]}


def test_with_overrides() -> None:
    sc = load_scenario("paper-coverage")
    other = with_overrides(sc, duration=5, mode="realtime", cbf_enabled=False, seed=7)
    assert (other.duration, other.mode, other.cbf_enabled, other.seed) == (5.0, "realtime", False, 7)
    assert other.drones == sc.drones and other.ticks == 250
    with pytest.raises(ScenarioError) as err:
        with_overrides(sc, mode="fast")
    assert err.value.field == "mode"
    with pytest.raises(ScenarioError) as err:
        with_overrides(sc, duration=-1.0)
    assert err.value.field == "duration"


def test_load_from_file_defaults_name_to_stem(tmp_path: Path) -> None:
    path = tmp_path / "my-room.toml"
    path.write_text("[[drones]]\nid = 0\npose = [1, 1, 0]\n")
    assert load_scenario(str(path)).name == "my-room"


def test_load_missing() -> None:
    with pytest.raises(ScenarioError) as err:
        load_scenario("no-such-builtin")
    assert err.value.field == "scenario"
    with pytest.raises(ScenarioError) as err:
        load_scenario("/no/such/file.toml")
    assert err.value.field == "scenario"
    with pytest.raises(ScenarioError) as err:
        builtin_path("no-such-builtin")
    assert err.value.field == "scenario"


def test_toml_syntax_error_names_line() -> None:
    with pytest.raises(ScenarioError) as err:
        scenario_from_toml('name = "x"\ndt = = 1\n')
    assert err.value.field == "<toml>"
    assert "line 2" in err.value.reason


def test_file_error_names_file(tmp_path: Path) -> None:
    path = tmp_path / "bad.toml"
    path.write_text("dt = 0\n[[drones]]\nid = 0\npose = [1, 1, 0]\n")
    with pytest.raises(ScenarioError) as err:
        load_scenario(str(path))
    assert err.value.field == "dt" and "bad.toml" in err.value.reason


# --------------------------------------------------------------------------------------------------------
# Validation: one case per rule
# --------------------------------------------------------------------------------------------------------


def _set(path: str, value: Any) -> Callable[[dict[str, Any]], None]:
    """A mutation setting ``path`` (dotted, ``drones.1.pose`` style) to ``value``."""

    def mutate(data: dict[str, Any]) -> None:
        *parents, last = path.split(".")
        node: Any = data
        for key in parents:
            node = node[int(key)] if isinstance(node, list) else node.setdefault(key, {})
        if isinstance(node, list):
            node[int(last)] = value
        else:
            node[last] = value

    return mutate


def _del(path: str) -> Callable[[dict[str, Any]], None]:
    """A mutation deleting ``path``."""

    def mutate(data: dict[str, Any]) -> None:
        *parents, last = path.split(".")
        node: Any = data
        for key in parents:
            node = node[int(key)] if isinstance(node, list) else node[key]
        del node[last]

    return mutate


INF = float("inf")
NAN = float("nan")

CASES: list[tuple[str, Callable[[dict[str, Any]], None], str]] = [
    # unknown fields, at every level
    ("unknown top", _set("speed", 1.0), "speed"),
    ("unknown world", _set("world.size", 1.0), "world.size"),
    ("unknown cbf", _set("cbf.beta", 90.0), "cbf.beta"),
    ("unknown task", _set("task.gain", 1.0), "task.gain"),
    ("unknown density", _set("task.density", {"kind": "uniform", "sigma": 1.0}), "task.density.sigma"),
    ("unknown drone", _set("drones.0.yaw", 0.0), "drones[0].yaw"),
    ("unknown drone task", _set("drones.1.task", {"speed": 1.0}), "drones[1].task.speed"),
    # wrong types
    ("bool is not a number", _set("dt", True), "dt"),
    ("string is not a number", _set("cbf.v_max", "fast"), "cbf.v_max"),
    ("world not a table", _set("world", [1, 2]), "world"),
    ("drones not an array", _set("drones", {"id": 0}), "drones"),
    ("drone not a table", _set("drones.0", 3), "drones[0]"),
    ("enabled not bool", _set("cbf.enabled", 1), "cbf.enabled"),
    ("name not a string", _set("name", 3), "name"),
    ("description not a string", _set("description", 3), "description"),
    ("pose wrong type", _set("drones.1.pose", [1.0, "a", 0.0]), "drones[1].pose"),
    # missing required
    ("missing drones", _del("drones"), "drones"),
    ("missing drone id", _del("drones.1.id"), "drones[1].id"),
    ("missing drone pose", _del("drones.1.pose"), "drones[1].pose"),
    ("missing name", _del("name"), "name"),
    # non-finite
    ("inf dt", _set("dt", INF), "dt"),
    ("nan pose", _set("drones.1.pose", [4.0, NAN, 0.0]), "drones[1].pose"),
    ("inf bound", _set("world.bounds", [[0, 0], [INF, 0], [10, 6]]), "world.bounds[1]"),
    ("nan beta", _set("cbf.beta_deg", NAN), "cbf.beta_deg"),
    # top level
    ("dt zero", _set("dt", 0.0), "dt"),
    ("dt negative", _set("dt", -0.1), "dt"),
    ("duration zero", _set("duration", 0), "duration"),
    ("duration < dt", _set("duration", 0.05), "duration"),
    ("mode", _set("mode", "fast"), "mode"),
    ("seed negative", _set("seed", -1), "seed"),
    ("seed float", _set("seed", 1.5), "seed"),
    ("name empty", _set("name", ""), "name"),
    # world
    ("bounds 2 points", _set("world.bounds", [[0, 0], [10, 0]]), "world.bounds"),
    ("bounds not convex", _set("world.bounds", [[0, 0], [10, 0], [5, 1], [10, 6], [0, 6]]), "world.bounds"),
    ("bounds pentagram", _set("world.bounds", [[5, 0], [8, 6], [0, 2], [10, 2], [2, 6]]), "world.bounds"),
    ("bounds zero area", _set("world.bounds", [[0, 0], [5, 0], [10, 0]]), "world.bounds"),
    ("bounds bad point", _set("world.bounds", [[0, 0], [10, 0, 1], [10, 6]]), "world.bounds[1]"),
    ("detection_range", _set("world.detection_range", 0.0), "world.detection_range"),
    ("stale_after", _set("world.stale_after", -1.0), "world.stale_after"),
    ("agent_timeout", _set("world.agent_timeout", 0), "world.agent_timeout"),
    ("proximity_range negative", _set("world.proximity_range", -0.5), "world.proximity_range"),
    ("proximity_range string", _set("world.proximity_range", "1 m"), "world.proximity_range"),
    ("proximity_range inf", _set("world.proximity_range", INF), "world.proximity_range"),
    ("proximity_range bool", _set("world.proximity_range", True), "world.proximity_range"),
    # cbf
    ("beta 0", _set("cbf.beta_deg", 0.0), "cbf.beta_deg"),
    ("beta 180", _set("cbf.beta_deg", 180), "cbf.beta_deg"),
    ("safe_distance", _set("cbf.safe_distance", 0.0), "cbf.safe_distance"),
    ("v_max", _set("cbf.v_max", -0.1), "cbf.v_max"),
    ("omega_max", _set("cbf.omega_max", 0.0), "cbf.omega_max"),
    ("gamma_f", _set("cbf.gamma_f", 0.0), "cbf.gamma_f"),
    ("gamma_s", _set("cbf.gamma_s", -2.0), "cbf.gamma_s"),
    ("max_neighbors negative", _set("cbf.max_neighbors", -1), "cbf.max_neighbors"),
    ("max_neighbors float", _set("cbf.max_neighbors", 5.0), "cbf.max_neighbors"),
    ("speed_polygon_sides", _set("cbf.speed_polygon_sides", 2), "cbf.speed_polygon_sides"),
    ("H two numbers", _set("cbf.H", [1.0, 1.0]), "cbf.H"),
    ("H non-positive", _set("cbf.H", [1.0, 0.0, 0.05]), "cbf.H"),
    ("max_proximity negative", _set("cbf.max_proximity", -1), "cbf.max_proximity"),
    ("max_proximity float", _set("cbf.max_proximity", 2.0), "cbf.max_proximity"),
    ("max_proximity bool", _set("cbf.max_proximity", True), "cbf.max_proximity"),
    ("relaxation unknown", _set("cbf.relaxation", "lexicographic"), "cbf.relaxation"),
    ("relaxation not a string", _set("cbf.relaxation", 1), "cbf.relaxation"),
    # task
    ("task kind", _set("task.kind", "dance"), "task.kind"),
    ("k_prop negative", _set("task.k_prop", -0.5), "task.k_prop"),
    ("sensing_radius", _set("task.sensing_radius", 0.0), "task.sensing_radius"),
    ("density kind", _set("task.density", {"kind": "poisson"}), "task.density.kind"),
    ("gaussian no mean", _set("task.density", {"kind": "gaussian", "sigma": 1.0}), "task.density.mean"),
    ("gaussian no sigma", _set("task.density", {"kind": "gaussian", "mean": [7, 3]}), "task.density.sigma"),
    (
        "gaussian sigma 0",
        _set("task.density", {"kind": "gaussian", "mean": [7, 3], "sigma": 0}),
        "task.density.sigma",
    ),
    ("waypoint no goal (global)", _set("task.kind", "waypoint"), "drones[0].task.goal"),
    ("waypoint no goal (drone)", _set("drones.1.task", {"kind": "waypoint"}), "drones[1].task.goal"),
    ("goal outside", _set("task.goal", [11.0, 3.0]), "task.goal"),
    (
        "drone goal outside",
        _set("drones.1.task", {"kind": "waypoint", "goal": [5, -1]}),
        "drones[1].task.goal",
    ),
    ("drone k_prop", _set("drones.1.task", {"k_prop": -1}), "drones[1].task.k_prop"),
    # drones
    ("duplicate id", _set("drones.1.id", 0), "drones[1].id"),
    ("negative id", _set("drones.1.id", -1), "drones[1].id"),
    ("bool id", _set("drones.1.id", True), "drones[1].id"),
    ("no drones", _set("drones", []), "drones"),
    ("drone outside", _set("drones.1.pose", [10.5, 3.0, 0.0]), "drones[1].pose"),
    ("pose two numbers", _set("drones.1.pose", [4.0, 3.0]), "drones[1].pose"),
    ("drones too close", _set("drones.1.pose", [2.3, 3.0, 0.0]), "drones[1].pose"),
]


@pytest.mark.parametrize(("mutate", "field"), [(m, f) for _, m, f in CASES], ids=[c[0] for c in CASES])
def test_validation_error(mutate: Callable[[dict[str, Any]], None], field: str) -> None:
    data = copy.deepcopy(base_map())
    scenario_from_map(copy.deepcopy(data))  # the base is valid
    mutate(data)
    with pytest.raises(ScenarioError) as err:
        scenario_from_map(data)
    assert err.value.field == field, str(err.value)
    assert str(err.value).startswith(f"{field}: ")


def test_unknown_field_lists_allowed() -> None:
    data = base_map()
    data["cbf"]["beta"] = 90.0
    with pytest.raises(ScenarioError) as err:
        scenario_from_map(data)
    assert "beta_deg" in err.value.reason and "speed_polygon_sides" in err.value.reason


def test_too_close_names_both_ids() -> None:
    data = base_map()
    data["drones"][1] = {"id": 7, "pose": [2.2, 3.1, 0.0]}
    with pytest.raises(ScenarioError) as err:
        scenario_from_map(data)
    assert "0" in err.value.reason and "7" in err.value.reason


def test_boundary_values_accepted() -> None:
    data = base_map()
    data["drones"][1]["pose"] = [2.5, 3.0, 0.0]  # exactly safe_distance apart
    data["drones"][0]["pose"] = [2.0, 3.0, 0.0]
    data["drones"].append({"id": 2, "pose": [10, 6, 0]})  # on a corner of the room
    data["task"]["k_prop"] = 0
    data["cbf"]["max_neighbors"] = 0
    data["duration"] = 0.1  # == dt
    sc = scenario_from_map(data)
    assert sc.ticks == 1


def test_proximity_and_relaxation_defaults_and_round_trip() -> None:
    sc = scenario_from_map(base_map())
    assert sc.world.proximity_range == 0.0
    assert sc.cbf.max_proximity == 5 and sc.cbf.relaxation == "safety-first"
    data = base_map()
    data["world"]["proximity_range"] = 1
    data["cbf"]["max_proximity"] = 0
    data["cbf"]["relaxation"] = "uniform"
    sc = scenario_from_map(data)
    assert sc.world.proximity_range == 1.0 and type(sc.world.proximity_range) is float
    assert sc.cbf.max_proximity == 0 and sc.cbf.relaxation == "uniform"
    again = scenario_from_toml(sc.to_toml(), "round trip")
    assert again == sc
    assert again.to_map()["world"]["proximity_range"] == 1.0
    assert again.to_map()["cbf"]["relaxation"] == "uniform"


@pytest.mark.parametrize("name", ["paper-coverage", "paper-validation"])
def test_paper_scenarios_have_no_proximity_sensor(name: str) -> None:
    assert load_scenario(name).world.proximity_range == 0.0


@pytest.mark.parametrize(
    ("text", "field"),
    [
        ("[world]\nproximity_range = -1.0\n", "world.proximity_range"),
        ('[cbf]\nrelaxation = "soft"\n', "cbf.relaxation"),
        ("[cbf]\nmax_proximity = 1.5\n", "cbf.max_proximity"),
    ],
)
def test_bad_new_fields_exit_2_naming_the_field(tmp_path: Path, text: str, field: str) -> None:
    """Through the real command line: one line naming the field, exit code 2, no traceback."""
    assert_bad_field_exits_2(tmp_path, text, field)


def test_a_recording_that_predates_the_relaxation_field_ran_uniform() -> None:
    """``swarm verify`` re-runs a recording's controllers: one recorded before ``cbf.relaxation`` existed
    ran the uniform relaxation; one recorded since holds the field and keeps it."""
    old = base_map()
    old["cbf"].pop("relaxation", None)
    assert scenario_as_recorded(old).cbf.relaxation == "uniform"
    assert scenario_from_map(old).cbf.relaxation == "safety-first"  # a new file gets the new default
    new = scenario_from_map(base_map())
    again = scenario_as_recorded(new.to_toml())
    assert again == new and again.cbf.relaxation == "safety-first"
    with pytest.raises(ScenarioError) as err:
        scenario_as_recorded("dt = [", "rec.mcap")
    assert err.value.field == "<toml>" and "rec.mcap" in err.value.reason


def test_ring_12_safe_is_ring_12_with_a_proximity_sensor() -> None:
    safe, ring = load_scenario("ring-12-safe"), load_scenario("ring-12")
    assert "ring-12-safe" in builtin_names()
    assert safe.world.proximity_range == 1.0 and safe.cbf.relaxation == "safety-first"
    assert safe.drones == ring.drones and safe.task == ring.task and safe.duration == ring.duration
    assert dataclasses.replace(safe.world, proximity_range=0.0) == ring.world
    assert safe.cbf == ring.cbf
    assert scenario_from_toml(safe.to_toml()) == safe


SENSOR_BAD = [
    ("[sensor]\nlidar = {}\n", "sensor.lidar"),
    ("[sensor.camera]\np_detect = 1.2\n", "sensor.camera.p_detect"),
    ("[sensor.camera]\nbearing_std_deg = -0.5\n", "sensor.camera.bearing_std_deg"),
    ("[sensor.proximity]\nrange_std = true\n", "sensor.proximity.range_std"),
    ("[sensor.proximity]\nlatency_ticks = 1.5\n", "sensor.proximity.latency_ticks"),
    ("[sensor.camera]\nperiod_ticks = 0\n", "sensor.camera.period_ticks"),
    ("[sensor.camera]\np_detect_far = -0.1\n", "sensor.camera.p_detect_far"),
    ("[sensor.camera]\nbearing_noise = 1.0\n", "sensor.camera.bearing_noise"),
    ("sensor = 3\n", "sensor"),
]


@pytest.mark.parametrize(("text", "field"), SENSOR_BAD)
def test_bad_sensor_fields_name_the_field(text: str, field: str) -> None:
    body = text + "[[drones]]\nid = 0\npose = [1, 1, 0]\n"
    with pytest.raises(ScenarioError) as info:
        scenario_from_toml(body, "t.toml", default_name="t")
    assert info.value.field == field


def test_a_bad_sensor_field_exits_2_naming_it(tmp_path: Path) -> None:
    test_bad_new_fields_exit_2_naming_the_field(
        tmp_path, "[sensor.camera]\np_detect = 2\n", "sensor.camera.p_detect"
    )


def test_the_sensor_table_round_trips_and_is_absent_by_default() -> None:
    sc = load_scenario("paper-coverage")
    assert sc.sensor is None and "sensor" not in sc.to_map() and "[sensor" not in sc.to_toml()
    data = sc.to_map()
    data["sensor"] = {"camera": {"bearing_std_deg": 1, "p_detect": 0.9, "latency_ticks": 2}}
    noisy = scenario_from_map(data)
    cam, prox = noisy.sensor.camera, noisy.sensor.proximity
    assert (cam.bearing_std_deg, cam.p_detect, cam.p_detect_far, cam.latency_ticks) == (1.0, 0.9, 0.9, 2)
    assert type(cam.bearing_std_deg) is float and prox.perfect and not cam.perfect
    assert scenario_from_toml(noisy.to_toml(), "round trip") == noisy
    assert with_overrides(noisy, duration=3.0).sensor == noisy.sensor
