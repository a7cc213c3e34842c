"""The ``[plant]`` table (swarm_runtime/scenario/plant.py): its checks, its defaults, its absence (the
kinematic plant, bit for bit), and a lag plant flown by a real ``swarm run`` equal to the in-process engine."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from helpers import CLI, ProcessSet, assert_bad_field_exits_2

from swarm_runtime.bag.recording import Recording
from swarm_runtime.dynamics import crazyflow_plant
from swarm_runtime.errors import ScenarioError
from swarm_runtime.scenario import PlantConfig, load_scenario, scenario_from_map, scenario_from_toml
from swarm_runtime.scenario.plant import CRAZYFLOW_PHYSICS_HZ
from swarm_runtime.sweep.engine import run_lockstep
from world_server.model import WorldModel

ONE_DRONE = "[[drones]]\nid = 0\npose = [1, 1, 0]\n"

PLANT_BAD = [
    ('[plant]\nkind = "rigid"\n', "plant.kind"),
    ('[plant]\nkind = "lag"\ntau_v = 0\n', "plant.tau_v"),
    ('[plant]\nkind = "lag"\ntau_omega = -0.1\n', "plant.tau_omega"),
    ('[plant]\nkind = "lag"\naccel_max = "fast"\n', "plant.accel_max"),
    ('[plant]\nkind = "lag"\nwind = [0.1]\n', "plant.wind"),
    ('[plant]\nkind = "lag"\nwind = [0.1, nan]\n', "plant.wind"),
    ('[plant]\nkind = "lag"\ngust_std = -1\n', "plant.gust_std"),
    ('[plant]\nkind = "lag"\ngust_tau = 0\n', "plant.gust_tau"),
    ('[plant]\nkind = "lag"\nmass = 1\n', "plant.mass"),
    ('[plant]\nkind = "lag"\ndrone = "cf2x_L250"\n', "plant.drone"),  # a crazyflow field
    ("[plant]\ntau_v = 0.3\n", "plant.tau_v"),  # kinematic takes none
    ('[plant]\nkind = "crazyflow"\ntau_v = 0.3\n', "plant.tau_v"),
    ('[plant]\nkind = "crazyflow"\ndrone = "hb_x500"\n', "plant.drone"),
    ('[plant]\nkind = "crazyflow"\naltitude = 0\n', "plant.altitude"),
    ('dt = 0.03\n[plant]\nkind = "crazyflow"\n', "plant.kind"),  # 1 / dt does not divide 500 Hz
    ("plant = 3\n", "plant"),
]


@pytest.mark.parametrize(("text", "field"), PLANT_BAD)
def test_bad_plant_fields_name_the_field(text: str, field: str) -> None:
    with pytest.raises(ScenarioError) as info:
        scenario_from_toml(text + ONE_DRONE, "t.toml", default_name="t")
    assert info.value.field == field, info.value


def test_a_bad_plant_field_exits_2_naming_it(tmp_path: Path) -> None:
    assert_bad_field_exits_2(tmp_path, '[plant]\nkind = "lag"\ntau_v = -1\n', "plant.tau_v")


def test_absent_is_kinematic_and_the_scenario_resolves_as_before() -> None:
    sc = load_scenario("paper-coverage")
    assert sc.plant is None and "plant" not in sc.to_map() and "[plant]" not in sc.to_toml()
    assert WorldModel(sc).dynamics is None and WorldModel(sc).twist(0) is None
    explicit = scenario_from_map({**sc.to_map(), "plant": {"kind": "kinematic"}})
    assert explicit.plant == PlantConfig() and explicit.plant.kinematic
    assert WorldModel(explicit).dynamics is None  # eq. 2's own step, not a plant object


def test_the_table_round_trips_with_its_kinds_fields_only() -> None:
    data = load_scenario("paper-coverage").to_map()
    data["plant"] = {"kind": "lag", "tau_v": 0.1, "wind": [0.02, 0], "gust_std": 0.05}
    sc = scenario_from_map(data)
    assert sc.plant == PlantConfig(kind="lag", tau_v=0.1, wind=(0.02, 0.0), gust_std=0.05)
    assert sc.to_map()["plant"] == {
        "kind": "lag",
        "tau_v": 0.1,
        "tau_omega": 0.1,
        "accel_max": 1.0,
        "wind": [0.02, 0.0],
        "gust_std": 0.05,
        "gust_tau": 1.0,
    }
    assert scenario_from_toml(sc.to_toml()) == sc
    data["plant"] = {"kind": "crazyflow"}
    assert scenario_from_map(data).to_map()["plant"] == {
        "kind": "crazyflow",
        "drone": "cf21B_500",
        "altitude": 1.0,
    }


def test_the_scenario_and_the_plant_agree_on_crazyflows_rate() -> None:
    assert CRAZYFLOW_PHYSICS_HZ == crazyflow_plant.PHYSICS_FREQ
    assert crazyflow_plant.state_freq_of(0.02) == 50
    with pytest.raises(crazyflow_plant.PlantError):
        crazyflow_plant.state_freq_of(0.03)


def test_a_lag_drone_lags_the_kinematic_one() -> None:
    """The same command, kinematic against lag: the lag drone is behind, by the lag's distance."""
    data = load_scenario("paper-coverage").to_map()
    kin = WorldModel(scenario_from_map(data))
    data["plant"] = {"kind": "lag", "tau_v": 0.3, "accel_max": 100.0}
    lag = WorldModel(scenario_from_map(data))
    for _ in range(100):  # 2 s of 0.1 m/s forward
        for m in (kin, lag):
            m.step({i: (0.1, 0.0, 0.0) for i in m.ids})
    i = kin.ids[0]
    (xk, yk, _), (xl, yl, _) = kin.poses[i], lag.poses[i]
    behind = 0.1 * 0.3 * (1 - math.exp(-2.0 / 0.3))  # u (t - tau (1 - e^{-t/tau})) vs u t
    assert math.hypot(xk - xl, yk - yl) == pytest.approx(behind, rel=1e-9)
    assert lag.twist(i)[0] == pytest.approx(0.1 * (1 - math.exp(-2.0 / 0.3)), rel=1e-9)
    assert abs(lag.twist(i)[1]) < 1e-12


LAG_RUN = """
name = "lag-run"
duration = 3.0
[cbf]
v_max = 0.5
[plant]
kind = "lag"
tau_v = 0.2
accel_max = 1.5
wind = [0.03, -0.01]
gust_std = 0.05
gust_tau = 0.5
[task]
kind = "waypoint"
[[drones]]
id = 0
pose = [2.0, 3.0, 0.0]
task = { kind = "waypoint", goal = [6.0, 3.2] }
[[drones]]
id = 1
pose = [4.0, 3.0, 3.14]
task = { kind = "waypoint", goal = [1.0, 2.8] }
[[drones]]
id = 2
pose = [3.0, 4.2, -1.5]
task = { kind = "waypoint", goal = [3.0, 1.0] }
"""


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_a_lag_run_through_swarm_run_equals_the_engine_and_carries_the_twist(tmp_path: Path) -> None:
    """Lockstep ``swarm run`` with a gusty lag plant against the in-process engine: every detection (its
    twist included), pose and command equal (==) tick by tick; agents got the twist."""
    path = tmp_path / "lag-run.toml"
    path.write_text(LAG_RUN, encoding="utf-8")
    out = tmp_path / "run.mcap"
    with ProcessSet(tmp_path / "logs") as ps:
        proc = ps.run("swarm-run", [*CLI, "run", str(path), "--out", str(out), "--json"], 180.0)
        assert proc.returncode == 0, proc.describe()
    rec = Recording.open(out)
    scenario = load_scenario(str(path))
    mine = run_lockstep(scenario)
    recorded, computed = rec.detections(), mine.detections()
    for i in scenario.drone_ids:
        assert [d for _, d in recorded[i]] == [d for _, d in computed[i]]
        assert all(d.twist is not None for _, d in recorded[i])
        assert max(abs(d.twist[0]) for _, d in recorded[i]) > 0.05  # they flew
    for a, b in zip(rec.world_states(), mine.world_states(), strict=True):
        assert (a.tick, a.poses, a.edges) == (b.tick, b.poses, b.edges)
    for i in scenario.drone_ids:
        for (_, a), (_, b) in zip(rec.commands()[i], mine.commands()[i], strict=True):
            assert (a.tick, a.u, a.u_des, a.qp.status, a.qp.used, a.qp.h) == (
                b.tick, b.u, b.u_des, b.qp.status, b.qp.used, b.qp.h,
            )  # fmt: skip
    assert scenario_from_toml(rec.scenario_toml).plant == scenario.plant  # the recording says which plant
