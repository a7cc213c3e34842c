"""The crazyflow plant (swarm_runtime/dynamics/crazyflow_plant.py).

crazyflow is an optional extra (``physics``, about 1.3 GB with jax and mujoco) that CI's ``.[test]`` does not
install: the tests that fly it skip without it. They run in fresh interpreters, as the world process does,
because crazyflow must be imported before scipy and this test process has imported scipy already. What runs
everywhere: a process that imported scipy first gets a PlantError saying what to do (not a crash), and a
world without the extra exits 2 naming ``plant.kind``.
"""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from helpers import CLI, ProcessSet, clean_env, last_json_object

from swarm_runtime.dynamics import PlantError, build_plant
from swarm_runtime.scenario import PlantConfig, load_scenario
from swarm_runtime.scenario.toml_io import dumps_toml

HAVE_CRAZYFLOW = importlib.util.find_spec("crazyflow") is not None
needs_crazyflow = pytest.mark.skipif(not HAVE_CRAZYFLOW, reason="the optional extra `physics` (crazyflow)")

ROOT = Path(__file__).resolve().parents[1]


def test_a_process_that_imported_scipy_first_is_told_what_to_do() -> None:
    import scipy  # noqa: F401 - what the controllers do before a plant, in a process like this one

    if os.environ.get("SCIPY_ARRAY_API") == "1" or "crazyflow" in sys.modules:
        pytest.skip("scipy's array API is on in this process: crazyflow would load")
    with pytest.raises(PlantError, match="SCIPY_ARRAY_API|physics"):
        build_plant(PlantConfig(kind="crazyflow"), {0: (1.0, 1.0, 0.0)}, 0.02, 0).prepare()


@pytest.mark.skipif(HAVE_CRAZYFLOW, reason="crazyflow is installed: the world would fly it")
def test_a_world_without_the_extra_exits_2_naming_the_plant(tmp_path: Path) -> None:
    path = tmp_path / "cf.toml"
    path.write_text('name = "cf"\n[plant]\nkind = "crazyflow"\n[[drones]]\nid = 0\npose = [1, 1, 0]\n')
    proc = subprocess.run(
        [sys.executable, "-m", "world_server", str(path), "--listen", "tcp/127.0.0.1:0"],
        capture_output=True,
        text=True,
        timeout=60,
        env=clean_env(),
    )
    assert proc.returncode == 2, proc.stderr
    assert "plant.kind" in proc.stderr and "physics" in proc.stderr and "Traceback" not in proc.stderr


STEP_RESPONSE = """
import json, math
from swarm_runtime.dynamics import build_plant
from swarm_runtime.scenario import PlantConfig, load_scenario
from swarm_runtime.scenario.toml_io import dumps_toml
poses = {0: (1.0, 1.0, 0.5), 1: (3.0, 1.0, 0.0)}
plant = build_plant(PlantConfig(kind="crazyflow"), poses, 0.02, 0)
assert plant.twist(0, 0.5) == (0.0, 0.0, 0.0)  # at rest before the simulator exists
plant.prepare()
import scipy  # after crazyflow: its array API on, as the engine's controllers will find it
for _ in range(50):
    plant.step(poses, {})
hover = dict(poses)
twists = []
for k in range(100):  # 2 s: drone 0 forward 0.3 m/s and turning 0.5 rad/s, drone 1 sideways 0.3 m/s
    plant.step(poses, {0: (0.3, 0.0, 0.5), 1: (0.0, 0.3, 0.0)})
    twists.append([plant.twist(i, poses[i][2]) for i in (0, 1)])
print(json.dumps({"hover": hover, "poses": poses, "twists": twists, "heights": plant.heights()}))
"""


@needs_crazyflow
@pytest.mark.timeout(240)
def test_a_crazyflie_follows_velocity_and_yaw_rate_commands() -> None:
    proc = subprocess.run(
        [sys.executable, "-c", STEP_RESPONSE],
        capture_output=True,
        text=True,
        timeout=200,
        env=clean_env(),
        cwd=ROOT,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    hover, poses, twists = out["hover"], out["poses"], out["twists"]
    # hovering in place for 1 s: no drift worth a centimetre, yaw kept
    assert abs(hover["0"][0] - 1.0) < 0.01 and abs(hover["0"][1] - 1.0) < 0.01
    assert abs(hover["0"][2] - 0.5) < 0.02
    # the height is held near the flight altitude (crazyflow's controller settles a few cm off)
    assert all(abs(z - 1.0) < 0.15 for z in out["heights"].values())
    # after 2 s the body-frame twist is the command, within the Mellinger loop's steady-state shortfall
    (vx0, vy0, w0), (vx1, vy1, w1) = twists[-1]
    assert 0.24 < vx0 < 0.36 and abs(vy0) < 0.06 and 0.35 < w0 < 0.65
    assert 0.24 < vy1 < 0.36 and abs(vx1) < 0.06 and abs(w1) < 0.05
    # and it lags: after one tick it is far from the command (tau ~0.2 s)
    assert twists[0][1][1] < 0.15
    # drone 0 turned about 1 rad (0.5 rad/s for 2 s) from 0.5 rad
    assert abs(poses["0"][2] - 1.5) < 0.15
    # drone 1 moved to its left (world +y at heading 0) by about 0.3 m/s * (2 s - tau)
    assert 0.35 < poses["1"][1] - 1.0 < 0.65 and abs(poses["1"][0] - 3.0) < 0.05


@needs_crazyflow
@pytest.mark.slow
@pytest.mark.timeout(600)
def test_paper_coverage_on_crazyflow_keeps_every_edge_through_swarm_run(tmp_path: Path) -> None:
    """``swarm run`` (world, agents, recorder as processes) on a Crazyflie plant: completes, every initial
    edge kept, no pair closer than D."""
    data = load_scenario("paper-coverage").to_map()
    data["name"], data["duration"] = "paper-coverage-crazyflow", 20.0
    data["plant"] = {"kind": "crazyflow"}
    path = tmp_path / "cf.toml"
    path.write_text(dumps_toml(data), encoding="utf-8")
    with ProcessSet(tmp_path / "logs") as ps:
        proc = ps.run(
            "swarm-run", [*CLI, "run", str(path), "--out", str(tmp_path / "cf.mcap"), "--json"], 500.0
        )
        assert proc.returncode == 0, proc.describe()
    summary = last_json_object(proc.stdout())
    assert summary["completed"] is True, summary
    assert summary["initial_edges"] and summary["initial_edges_lost"] == [], summary
    assert summary["collisions_guarded"] == 0 and summary["collisions_unguarded"] == 0, summary
    assert summary["min_pair_distance_all"] > 0.5, summary
