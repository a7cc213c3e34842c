"""The plants' measurements of docs/results/plants.md.

    python benchmarks/bench_plants.py scenarios DIR   # paper-coverage / ring-12 copies with a [plant] table
    python benchmarks/bench_plants.py fig10           # paper-coverage's rotation under each plant (engine)
    python benchmarks/bench_plants.py step            # each plant's step response
    python benchmarks/bench_plants.py cost            # crazyflow's CPU per tick, 12 drones
    python benchmarks/bench_plants.py hotpath PATH    # the kinematic world's per-tick work, PATH's code

crazyflow needs the `physics` extra. This process runs controllers before its first crazyflow plant, so it
loads crazyflow first (``prepare_process``), which switches scipy's array API on. The kinematic figures
are the same with it on as off.
"""

from __future__ import annotations

import json
import statistics
import sys
import time
from pathlib import Path

if len(sys.argv) > 2 and sys.argv[1] == "hotpath":
    sys.path.insert(0, sys.argv[2])  # the checkout to time (it may predate the plants), before this one
else:
    from swarm_runtime.dynamics.crazyflow_plant import prepare_process

    prepare_process()

from swarm_runtime.scenario import load_scenario, scenario_from_map  # noqa: E402
from swarm_runtime.scenario.toml_io import dumps_toml  # noqa: E402

PLANTS = {
    "kinematic": None,
    "lag01": {"kind": "lag", "tau_v": 0.1},
    "lag03": {"kind": "lag", "tau_v": 0.3},
    "lag": {"kind": "lag"},
    "crazyflow": {"kind": "crazyflow"},
}


def scenarios(out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    for base, kinds in (
        ("paper-coverage", ("lag01", "lag03", "crazyflow")),
        ("ring-12", ("kinematic", "lag", "crazyflow")),
    ):
        for kind in kinds:
            data = load_scenario(base).to_map()
            data["name"] = f"{base}-{kind}"
            if PLANTS[kind]:
                data["plant"] = PLANTS[kind]
            (out / f"{base}-{kind}.toml").write_text(dumps_toml(data), encoding="utf-8")
            print(out / f"{base}-{kind}.toml")


def fig10() -> None:
    from swarm_runtime.sweep.engine import run_lockstep
    from swarm_runtime.sweep.metrics import run_row

    keep = ("initial_edges", "edges_kept_end", "min_distance_all", "collisions", "relaxed_share", "cost_end")
    keep += ("rotation_deg", "rotation_min_deg", "rotation_max_deg")
    for v_max in (0.1, 0.5):
        for name in ("kinematic", "lag01", "lag03", "crazyflow"):
            data = load_scenario("paper-coverage").to_map()
            data["cbf"]["v_max"] = v_max
            if PLANTS[name]:
                data["plant"] = PLANTS[name]
            sc = scenario_from_map(data)
            t0 = time.perf_counter()
            run = run_lockstep(sc)
            row = run_row(
                run, sc, variant=name, seed=0, wall_time=time.perf_counter() - t0, engine="inprocess"
            )
            print(json.dumps({"v_max": v_max, "plant": name, **{k: row[k] for k in keep}}), flush=True)


def step() -> None:
    from swarm_runtime.dynamics import build_plant
    from swarm_runtime.scenario import PlantConfig

    for v in (0.1, 0.5, 1.0):
        for name in ("lag01", "lag03", "crazyflow"):
            poses = {0: (1.0, 1.0, 0.0)}
            plant = build_plant(PlantConfig(**PLANTS[name]), poses, 0.02, 0)
            if hasattr(plant, "prepare"):
                plant.prepare()
                for _ in range(50):  # hover 1 s first
                    plant.step(poses, {})
            vs = []
            for _ in range(150):
                plant.step(poses, {0: (v, 0.0, 0.0)})
                vs.append(plant.twist(0, poses[0][2])[0])
            t63 = next(((k + 1) * 0.02 for k, x in enumerate(vs) if x >= 0.632 * v), None)
            print(
                f"V={v} {name}: t63={t63} s, peak={max(vs) / v:.3f} V, v(3 s)={vs[-1] / v:.3f} V", flush=True
            )


def cost() -> None:
    from swarm_runtime.dynamics import build_plant
    from swarm_runtime.scenario import PlantConfig

    sc = load_scenario("ring-12")
    poses = {d.id: d.pose for d in sc.drones}
    plant = build_plant(PlantConfig(kind="crazyflow"), poses, sc.dt, 0)
    plant.prepare()
    cmds = {i: (0.05, 0.0, 0.1) for i in poses}
    w0, c0 = time.perf_counter(), time.process_time()
    for _ in range(200):
        plant.step(poses, cmds)
        time.sleep(0.015)  # the agents' turn
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    print(
        f"12 drones: CPU {cpu / 200 * 1e3:.2f} ms per tick; wall beyond the sleeps {(wall - 3.0) / 200 * 1e3:.2f} ms"
    )


def hotpath() -> None:
    from swarm_runtime.wire import messages
    from world_server.model import WorldModel
    from world_server.sensor import tick_detections

    model = WorldModel(load_scenario("ring-12"))
    cmds = {i: (0.05, 0.01, 0.1) for i in model.ids}
    per_tick = []
    for _ in range(7):
        t0 = time.perf_counter()
        for tick in range(2000):
            _, det = tick_detections(model, None, tick, tick * 0.02)
            for i in model.ids:
                messages.encode_detections(det[i])
                messages.lossless_detections(det[i])
            model.step(cmds)
        per_tick.append((time.perf_counter() - t0) / 2000 * 1e6)
    print(
        f"{sys.argv[2]}: {statistics.median(per_tick):.1f} us/tick (min {min(per_tick):.1f}, max {max(per_tick):.1f})"
    )


if __name__ == "__main__":
    what = sys.argv[1] if len(sys.argv) > 1 else ""
    if what == "scenarios":
        scenarios(Path(sys.argv[2]))
    elif what in ("fig10", "step", "cost", "hotpath"):
        globals()[what]()
    else:
        sys.exit(__doc__)
