"""``swarm sweep``: the in-process engine against a real ``swarm run``, the CLI end to end, bad files,
the Dask path and Ctrl-C. Every run here is short (a few seconds of sim time, N <= 4)."""

from __future__ import annotations

import dataclasses
import json
import math
import signal
import time
from pathlib import Path

import pytest
from helpers import CLI, ProcessSet, last_json_object, wait_for

from swarm_runtime.bag.metrics import compute
from swarm_runtime.bag.recording import Recording
from swarm_runtime.control.cbf import CbfParams
from swarm_runtime.scenario import Scenario, load_scenario, scenario_from_toml, with_overrides
from swarm_runtime.sweep.engine import run_lockstep
from swarm_runtime.sweep.metrics import COLUMNS, formation_rotation
from swarm_runtime.sweep.plots import FIGURES
from swarm_runtime.sweep.runner import execute, read_results, run_sweep
from swarm_runtime.sweep.spec import SweepError, load_sweep, sweep_from_map

SMALL = """
name = "small"
counts = [3, 4]
seeds = 2
duration = 2.0
[starts]
cluster_radius = 1.5
[variants.paper]
cbf.enabled = true
[variants.no-cbf]
cbf.enabled = false
"""

#: Starts like the paper's (close, facing, complete graph): the CBF rows bind within seconds.
CLOSE = """
name = "close"
counts = [3]
seeds = 1
first_seed = 5
duration = 4.0
[starts]
margin = 1.0
min_separation = 0.75
headings = "facing"
heading_noise_deg = 20.0
cluster_radius = 1.0
require = "complete"
[variants.safe]
world.proximity_range = 2.0
cbf.max_proximity = 1
"""


def _write(tmp: Path, name: str, text: str) -> Path:
    path = tmp / name
    path.write_text(text, encoding="utf-8")
    return path


@pytest.mark.slow
def test_inprocess_engine_is_bit_identical_to_swarm_run(tmp_path: Path) -> None:
    """The same generated scenario through `swarm run` (processes, Zenoh, MCAP) and in-process: every
    pose and every command equal (==) tick by tick."""
    sweep = load_sweep(str(_write(tmp_path, "close.toml", CLOSE)))
    spec = sweep.runs()[0]
    scenario_file = _write(tmp_path, f"{spec.name}.toml", spec.scenario_toml)
    out = tmp_path / "run.mcap"
    with ProcessSet(tmp_path / "logs") as ps:
        proc = ps.run("swarm-run", [*CLI, "run", str(scenario_file), "--out", str(out), "--json"], 120.0)
        assert proc.returncode == 0, proc.describe()
        summary = last_json_object(proc.stdout())
    rec = Recording.open(out)
    scenario = load_scenario(str(scenario_file))
    mine = run_lockstep(scenario)

    states, ours = rec.world_states(), mine.world_states()
    assert len(states) == len(ours) == scenario.ticks == summary["ticks"]
    for a, b in zip(states, ours, strict=True):
        assert (a.tick, a.t, a.poses, a.edges) == (b.tick, b.t, b.poses, b.edges)
        assert a.extra["hover"] == b.extra["hover"] == []
    recorded, computed = rec.commands(), mine.commands()
    assert sorted(recorded) == sorted(computed) == list(scenario.drone_ids)
    assert any(d.proximity for _, d in rec.detections()[0]), "no proximity detections to compare"
    binding = 0
    for i in scenario.drone_ids:
        assert len(recorded[i]) == len(computed[i]) == scenario.ticks
        for (ta, a), (tb, b) in zip(recorded[i], computed[i], strict=True):
            assert ta == tb
            assert (a.tick, a.t, a.u, a.u_des) == (b.tick, b.t, b.u, b.u_des)
            assert (a.qp.status, a.qp.used, a.qp.h) == (b.qp.status, b.qp.used, b.qp.h)
            assert (a.qp.proximity, a.qp.slack_fov, a.qp.slack_distance) == (
                b.qp.proximity,
                b.qp.slack_fov,
                b.qp.slack_distance,
            )
            binding += a.u != a.u_des
    assert binding > 0, "the CBF never changed a command: the comparison would not test the QP"
    # And so the figures of `swarm run`'s summary are the same.
    m_rec, m_mine = compute(rec), compute(mine, mine.scenario)
    for key in (
        "initial_edges",
        "initial_edges_lost",
        "min_pair_distance_all",
        "min_fov_margin",
        "qp_status",
    ):
        assert getattr(m_rec, key) == getattr(m_mine, key)


def _sweep_through_the_cli(tmp_path: Path, name: str, text: str) -> list[dict[str, str]]:
    """``swarm sweep`` on ``text`` (written to ``tmp_path/name``) with 2 workers, into ``tmp_path/out`` (the
    scenarios into ``tmp_path/scenarios``); it must exit 0. Its rows."""
    sweep_file = _write(tmp_path, name, text)
    out, scenarios = tmp_path / "out", tmp_path / "scenarios"
    argv = [
        *CLI,
        "sweep",
        str(sweep_file),
        "--out",
        str(out),
        "--workers",
        "2",
        "--scenarios",
        str(scenarios),
    ]
    with ProcessSet(tmp_path / "logs") as ps:
        proc = ps.run("swarm-sweep", argv, 180.0)
    assert proc.returncode == 0, proc.describe()
    return read_results(out / "results.csv")


@pytest.mark.slow
def test_sweep_end_to_end_through_the_cli(tmp_path: Path) -> None:
    out, scenarios = tmp_path / "out", tmp_path / "scenarios"
    rows = _sweep_through_the_cli(tmp_path, "small.toml", SMALL)
    assert len(rows) == 8
    assert tuple(rows[0]) == COLUMNS
    keys = {(r["variant"], int(r["n"]), int(r["seed"])) for r in rows}
    assert keys == {(v, n, s) for v in ("paper", "no-cbf") for n in (3, 4) for s in (0, 1)}
    for r in rows:
        assert r["status"] == "ok", r["error"]
        assert int(r["ticks"]) == 100
        assert int(r["edges_kept_run"]) <= int(r["edges_kept_end"]) <= int(r["initial_edges"])
        assert float(r["min_distance_all"]) >= 0.75 - 2.0 * 0.1 * 2.0  # 1.5 D at start, v_max = 0.1 m/s
        assert float(r["min_distance_guarded"]) >= float(r["min_distance_all"])
    paper = [r for r in rows if r["variant"] == "paper"]
    assert all(r["edges_kept_run"] == r["initial_edges"] for r in paper)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["finished"] == summary["planned"] == 8 and not summary["interrupted"]
    groups = {(g["variant"], g["n"]): g for g in summary["groups"]}
    assert set(groups) == {(v, n) for v in ("paper", "no-cbf") for n in (3, 4)}
    assert groups[("paper", 3)]["edges_kept_run_share"] == {"median": 1.0, "worst": 1.0}
    for name in FIGURES:
        assert (out / name).stat().st_size > 10_000
    # Every run's scenario is a file `swarm run` accepts; the same start is the same file.
    written = sorted(p.name for p in scenarios.glob("*.toml"))
    assert len(written) == 8 and "paper-n4-s1.toml" in written
    sc = load_scenario(str(scenarios / "paper-n4-s1.toml"))
    assert len(sc.drones) == 4 and sc.duration == 2.0 and sc.cbf_enabled
    # `swarm plot DIR` on a sweep directory writes the sweep's figures.
    with ProcessSet(tmp_path / "logs2") as ps:
        plot = ps.run("swarm-plot", [*CLI, "plot", str(out), "-o", str(tmp_path / "figs")], 60.0)
    assert plot.returncode == 0, plot.describe()
    assert sorted(p.name for p in (tmp_path / "figs").iterdir()) == sorted(FIGURES)


BAD = [
    ("counts = [3, 0]", "counts[1]"),
    ("counts = [3]\n[variants.safe]\ncbf.beta_deg = 200.0", "variants.safe.cbf.beta_deg"),
    ('counts = [3]\n[starts]\nheadings = "north"\n[variants.a]\ncbf.enabled = true', "starts.headings"),
    (
        "counts = [3]\n[levels.x]\nsensor.camera.p_detect = 3.0\n[variants.a]\ncbf.enabled = true",
        "levels.x.sensor.camera.p_detect",
    ),
]


@pytest.mark.slow
@pytest.mark.parametrize(("body", "field"), BAD)
def test_a_bad_sweep_file_exits_2_naming_the_field(tmp_path: Path, body: str, field: str) -> None:
    text = "seeds = 1\n" + body + ("\n[variants.p]\ncbf.enabled = true\n" if "variants" not in body else "\n")
    path = _write(tmp_path, "bad.toml", text)
    with ProcessSet(tmp_path / "logs") as ps:
        proc = ps.run("swarm-sweep", [*CLI, "sweep", str(path), "--out", str(tmp_path / "o")], 60.0)
    assert proc.returncode == 2, proc.describe()
    lines = proc.stderr().strip().splitlines()
    assert len(lines) == 1 and field in lines[0] and "Traceback" not in proc.stderr()


@pytest.mark.parametrize(
    ("data", "field"),
    [
        ({"counts": [3], "seeds": 1}, "variants"),
        ({"counts": [3], "seeds": 0, "variants": {"a": {}}}, "seeds"),
        ({"counts": [3], "seeds": 1, "variants": {"a": {"drones": []}}}, "variants.a.drones"),
        ({"counts": [3], "seeds": 1, "variants": {"a": {"world": {"bogus": 1}}}}, "variants.a.world.bogus"),
        ({"counts": [3], "seeds": 1, "room": [[0, 0], [1, 0]], "variants": {"a": {}}}, "room"),
        ({"counts": [3], "seeds": 1, "density": {"kind": "x"}, "variants": {"a": {}}}, "density.kind"),
        (
            {"counts": [3], "seeds": 1, "starts": {"min_separation": 0.1}, "variants": {"a": {}}},
            "starts.min_separation",
        ),
        ({"counts": [3], "seeds": 1, "duraton": 3.0, "variants": {"a": {}}}, "duraton"),
    ],
)
def test_sweep_validation_names_the_field(data: dict, field: str) -> None:
    with pytest.raises(SweepError) as info:
        sweep_from_map(data)
    assert info.value.field == field


def test_the_standard_sweep_is_built_in() -> None:
    sweep = load_sweep("standard")
    assert sweep.counts == (3, 4, 6, 8, 10, 12)
    assert len(sweep.counts) * len(sweep.seeds) >= 100
    assert {"paper", "safe", "safe-range"} <= set(sweep.variants)
    # safe-range is safe with the range row on (DESIGN.md; issue 16), the others without it
    safe, safe_range = sweep.scenario("safe", 4, 0), sweep.scenario("safe-range", 4, 0)
    assert safe_range.cbf == dataclasses.replace(safe.cbf, range_row=True)
    assert safe_range.world == safe.world and safe_range.drones == safe.drones
    assert not sweep.scenario("paper", 4, 0).cbf.range_row


def test_formation_rotation_counts_signed_laps() -> None:
    from swarm_runtime.wire.messages import WorldState

    states = []
    for k in range(401):  # three drones on a circle, one counter-clockwise lap and a quarter
        a = 2 * math.pi * 1.25 * k / 400
        poses = tuple(
            (i, 5 + math.cos(a + 2 * math.pi * i / 3), 3 + math.sin(a + 2 * math.pi * i / 3), 0.0)
            for i in range(3)
        )
        states.append(WorldState(k, k * 0.02, poses, ()))
    rotation = formation_rotation(states)
    assert all(abs(v - 450.0) < 1e-6 for v in rotation.values())
    mirrored = [
        WorldState(s.tick, s.t, tuple((i, x, 6 - y, 0.0) for i, x, y, _ in s.poses), ()) for s in states
    ]
    assert all(abs(v + 450.0) < 1e-6 for v in formation_rotation(mirrored).values())


@pytest.mark.slow
def test_the_dask_path_gives_the_in_process_rows(tmp_path: Path) -> None:
    distributed = pytest.importorskip("distributed")
    sweep = load_sweep(str(_write(tmp_path, "small.toml", SMALL.replace("counts = [3, 4]", "counts = [3]"))))
    plan = [s for s in sweep.runs() if s.seed == 0]
    local = {(s.variant, s.seed): execute(s) for s in plan}
    with distributed.LocalCluster(
        processes=True, n_workers=1, threads_per_worker=1, dashboard_address=None
    ) as cluster:
        result = run_sweep(sweep, tmp_path / "dask", dask_address=cluster.scheduler_address, specs=plan)
    assert len(result.rows) == len(plan) and not result.interrupted
    timing = {"wall_time", "solve_us_p50", "solve_us_p99"}
    for row in result.rows:
        assert row["status"] == "ok", row["error"]
        ref = local[(row["variant"], row["seed"])]
        assert {k: v for k, v in row.items() if k not in timing} == {
            k: v for k, v in ref.items() if k not in timing
        }
    assert len(read_results(tmp_path / "dask" / "results.csv")) == len(plan)


@pytest.mark.slow
def test_ctrl_c_keeps_the_finished_rows(tmp_path: Path) -> None:
    text = SMALL.replace("seeds = 2", "seeds = 20").replace("duration = 2.0", "duration = 3.0")
    sweep_file = _write(tmp_path, "many.toml", text)
    out = tmp_path / "out"
    argv = [*CLI, "sweep", str(sweep_file), "--out", str(out), "--workers", "2", "--no-plots"]
    with ProcessSet(tmp_path / "logs") as ps:
        proc = ps.spawn("swarm-sweep", argv)

        def rows_done() -> int:
            path = out / "results.csv"
            return len(read_results(path)) if path.exists() else 0

        wait_for(rows_done, 120.0, "the first finished row")
        proc.popen.send_signal(signal.SIGINT)
        t0 = time.monotonic()
        rc = proc.wait(60.0)
        stopped_in = time.monotonic() - t0
    assert rc == 130, proc.describe()
    rows = read_results(out / "results.csv")
    summary = json.loads((out / "summary.json").read_text())
    assert 1 <= len(rows) < 80 and summary["interrupted"] and summary["finished"] == len(rows)
    assert all(r["status"] == "ok" for r in rows)
    assert stopped_in < 30.0


@pytest.mark.slow
def test_paper_coverage_shows_figs_9_and_10() -> None:
    """The built-in start (benchmarks/paper_coverage_search.py): every drone sees the other two; without
    the CBF two drones come closer than D; with it every initial edge is kept and nobody comes close."""
    sc = load_scenario("paper-coverage")
    assert (sc.world.proximity_range, sc.cbf.relaxation, sc.duration) == (0.0, "uniform", 120.0)
    free = compute(run_lockstep(with_overrides(sc, cbf_enabled=False)))
    assert len(free.initial_edges) == 6 and free.min_pair_distance_all < sc.cbf.safe_distance
    safe = compute(run_lockstep(sc))
    assert safe.initial_edges_lost == [] and safe.min_pair_distance_all > sc.cbf.safe_distance


# ------------------------------------------------------------------------------------------- sensing

POOR = (
    "sensor.camera = { bearing_std_deg = 2.0, range_std = 0.1, p_detect = 0.9, p_detect_far = 0.7,"
    " latency_ticks = 5, period_ticks = 2 }\n"
    "sensor.proximity = { bearing_std_deg = 2.0, range_std = 0.1, p_detect = 0.95, latency_ticks = 2,"
    " period_ticks = 2 }\n"
)

#: 2 levels x 1 variant x N = 3, 2 seeds, 5 s (the sensing sweep's syntax, in small).
TINY_SENSING = f"""
name = "tiny-sensing"
base = "paper-coverage-symmetric"
counts = [3]
seeds = 2
duration = 5.0
cross = ["variants", "levels"]
[starts]
cluster_radius = 1.5
[levels.perfect]
[levels.poor]
{POOR}
[variants.safe]
world.proximity_range = 1.0
cbf.relaxation = "safety-first"
"""


def _levelled(**extra) -> dict:
    data = {
        "counts": [3],
        "seeds": 2,
        "duration": 1.0,
        "variants": {"a": {"cbf": {"gamma_s": 3.0}}, "b": {"world": {"proximity_range": 1.0}}},
        "levels": {
            "perfect": {},
            "noisy": {"sensor": {"camera": {"range_std": 0.05}}, "cbf": {"gamma_s": 1.5}},
        },
    }
    data.update(extra)
    return data


def test_levels_cross_the_variants() -> None:
    sweep = sweep_from_map(_levelled())
    assert sweep.size == 1 * 2 * 2 * 2 == len(sweep.runs())
    runs = sweep.runs()
    assert {(r.variant, r.level, r.seed) for r in runs} == {
        (v, lv, s) for v in "ab" for lv in ("perfect", "noisy") for s in (0, 1)
    }
    assert len({r.name for r in runs}) == len(runs) and "a-noisy-n3-s1" in {r.name for r in runs}
    sc = {(r.variant, r.level, r.seed): scenario_from_toml(r.scenario_toml, "<t>") for r in runs}
    assert sc["a", "perfect", 0].sensor is None and sc["a", "perfect", 0].cbf.gamma_s == 3.0
    assert (
        sc["b", "noisy", 0].sensor.camera.range_std == 0.05
        and sc["b", "noisy", 0].world.proximity_range == 1.0
    )
    assert sc["a", "noisy", 0].cbf.gamma_s == 1.5  # merged variant then level: the level wins
    assert sc["a", "noisy", 0].drones == sc["a", "perfect", 0].drones  # the same start at every level
    flipped = sweep_from_map(_levelled(cross=["levels", "variants"]))
    assert flipped.scenario("a", 3, 0, "noisy").cbf.gamma_s == 3.0  # the other way round
    # without levels nothing changes: no level, the old names
    plain = sweep_from_map({k: v for k, v in _levelled().items() if k != "levels"})
    assert {r.level for r in plain.runs()} == {""} and plain.runs()[0].name == "a-n3-s0"


@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"levels": {"x": {"sensor": {"camera": {"p_detect": 2.0}}}}}, "levels.x.sensor.camera.p_detect"),
        ({"levels": {"x": {"seed": 3}}}, "levels.x.seed"),
        ({"levels": {}}, "levels"),
        ({"cross": ["variants"]}, "cross"),
        ({"cross": ["variants", "levels", "levels"]}, "cross"),
        ({"variants": {"a": {"bogus_table": {"x": 1}}}}, "variants.a.bogus_table"),
        ({"variants": {"a": {"sensor": {"lidar": {}}}}}, "variants.a.sensor.lidar"),
        ({"levels": {"x": {"sensor": "poor"}}}, "levels.x.sensor"),
    ],
)
def test_a_bad_level_or_cross_names_the_field(change: dict, field: str) -> None:
    with pytest.raises(SweepError) as info:
        sweep_from_map(_levelled(**change))
    assert info.value.field == field


def test_cross_needs_levels() -> None:
    data = {k: v for k, v in _levelled(cross=["variants", "levels"]).items() if k != "levels"}
    with pytest.raises(SweepError) as info:
        sweep_from_map(data)
    assert info.value.field == "cross"


#: Fields of the sensing sweep's variants that other engineers add, and whether they exist yet.
_LATER_FIELDS = {
    "cbf.range_row": lambda: "range_row" in CbfParams.__dataclass_fields__,
    "tracking": lambda: "tracking" in Scenario.__dataclass_fields__,
    "cbf.neighbor_model": lambda: "neighbor_model" in CbfParams.__dataclass_fields__,
}


def _sensing_file() -> dict:
    import tomllib
    from importlib import resources

    return tomllib.loads(resources.files("swarm_runtime").joinpath("sweeps/sensing.toml").read_text())


def test_the_sensing_sweep_is_built_in() -> None:
    data = _sensing_file()
    assert data["counts"] == [3, 4, 6, 8, 10, 12] and data["seeds"] >= 10 and data["duration"] == 40.0
    assert list(data["levels"]) == ["perfect", "good", "poor"] and "sensor" not in data["levels"]["perfect"]
    # each level carries the tracked variants' error bound: one sigma of its range noise, none when perfect
    for level, sigma in (("perfect", 0.0), ("good", 0.02), ("poor", 0.1)):
        assert data["levels"][level]["tracking"] == {"epsilon0": 0.0, "epsilon1": sigma}
    for untracked in ("safe", "safe-range"):
        assert data["variants"][untracked]["tracking"] == {"enabled": False}
    good, poor = (data["levels"][k]["sensor"]["camera"] for k in ("good", "poor"))
    assert (good["bearing_std_deg"], good["range_std"], good["latency_ticks"], good["period_ticks"]) == (
        0.5, 0.02, 1, 1,
    )  # fmt: skip
    assert (poor["bearing_std_deg"], poor["range_std"], poor["latency_ticks"], poor["period_ticks"]) == (
        2.0, 0.1, 5, 2,
    )  # fmt: skip
    # detection probability averaged over the range, as the issue's levels give it
    assert (good["p_detect"] + good["p_detect_far"]) / 2 == pytest.approx(0.98)
    assert (poor["p_detect"] + poor["p_detect_far"]) / 2 == pytest.approx(0.8)
    assert list(data["variants"]) == ["safe", "safe-range", "tracked", "estimated"]
    assert sweep_from_map({**data, "variants": {"safe": data["variants"]["safe"]}}).size == 6 * 10 * 3


def test_tracking_switched_off_is_the_paper_bit_for_bit() -> None:
    """The sensing sweep's untracked variants carry the level's [tracking] table with ``enabled = false``:
    their commands must be those of a scenario without the table (the paper's rows, not the robust path)."""
    from swarm_runtime.scenario import scenario_from_map

    base = with_overrides(load_scenario("ring-12-safe"), duration=1.0).to_map()
    off = scenario_from_map({**base, "tracking": {"enabled": False, "epsilon0": 0.0, "epsilon1": 0.1}})
    plain, switched_off = run_lockstep(scenario_from_map(base)), run_lockstep(off)
    for i in plain.cmds:
        assert [repr(c.u) + repr(c.qp.h) for _, c in plain.cmds[i]] == [
            repr(c.u) + repr(c.qp.h) for _, c in switched_off.cmds[i]
        ]
        assert all(c.qp.inputs is None for _, c in switched_off.cmds[i])


@pytest.mark.parametrize("variant", ["safe", "safe-range", "tracked", "estimated"])
def test_each_sensing_variant_validates_once_its_fields_exist(variant: str) -> None:
    """A variant using fields another engineer adds fails, until they land, on such a field only."""
    data = _sensing_file()
    table = data["variants"][variant]
    used = set(table) | {f"{k}.{sub}" for k, v in table.items() if isinstance(v, dict) for sub in v}
    missing = {f for f, exists in _LATER_FIELDS.items() if f in used and not exists()}
    one = {**data, "variants": {variant: table}}
    if not missing:
        assert sweep_from_map(one).size == 6 * 10 * 3
        return
    with pytest.raises(SweepError) as info:
        sweep_from_map(one)
    assert info.value.field in {f"variants.{variant}.{f}" for f in missing}


def test_sensing_errors_explain_a_collision_against_the_bound() -> None:
    """Two drones meeting head on; one measurement of the other is off by 0.2 m just before."""
    from swarm_runtime.control.types import Detections
    from swarm_runtime.scenario import scenario_from_map
    from swarm_runtime.sweep.engine import InMemoryRun
    from swarm_runtime.sweep.sensing import sensing_errors
    from swarm_runtime.wire.messages import WorldState

    sc = scenario_from_map(
        {
            "name": "meet",
            "dt": 0.1,
            "duration": 2.0,
            "sensor": {"camera": {"range_std": 0.1}},
            "drones": [{"id": 0, "pose": [1.0, 1.0, 0.0]}, {"id": 1, "pose": [3.0, 1.0, math.pi]}],
        }
    )
    run = InMemoryRun(scenario=sc, dets={0: [], 1: []})
    for k in range(20):
        gap = 2.0 - 0.1 * k  # closer than D = 0.5 from tick 16 on
        run.states.append(
            WorldState(k, k * 0.1, ((0, 1.0, 1.0, 0.0), (1, 1.0 + gap, 1.0, math.pi)), ((0, 1), (1, 0)))
        )
        err = 0.2 if k == 12 else 0.0
        run.dets[0].append((k, Detections(k, k * 0.1, (1.0, 1.0, 0.0), ((1, gap + err, 0.0),))))
        run.dets[1].append((k, Detections(k, k * 0.1, (1.0 + gap, 1.0, math.pi), ())))  # drone 1 sees nothing
    exact = sensing_errors(run, sc, bound=(0.0, 0.2))  # at tick 12 the range is 0.8 m: the bound is 0.16 m
    assert exact.max_range_error == pytest.approx(0.2) and exact.max_position_error == pytest.approx(0.2)
    assert exact.max_bearing_error_deg == 0.0 and exact.camera_recall == pytest.approx(0.5)
    assert exact.collisions_beyond_bound == 1 and exact.collision_error_ratio == pytest.approx(0.2 / 0.16)
    wide = sensing_errors(run, sc, bound=(0.0, 0.3))
    assert wide.collisions_beyond_bound == 0 and wide.collision_error_ratio == pytest.approx(0.2 / 0.24)
    short = sensing_errors(run, sc, bound=(0.0, 0.2), window_s=0.3)  # tick 12 is 0.4 s before tick 16
    assert short.collisions_beyond_bound == 0 and short.collision_error_ratio == 0.0
    unbounded = sensing_errors(run, sc)  # no [tracking]: any error is beyond a controller that assumes none
    assert unbounded.collisions_beyond_bound == 1 and unbounded.collision_error_ratio == math.inf


@pytest.mark.slow
def test_a_sensing_run_through_swarm_run_equals_the_engine(tmp_path: Path) -> None:
    """Lockstep `swarm run` with [sensor] (noise, dropouts, latency, period, both sensors) against the
    in-process engine: every detection, pose and command equal (==) tick by tick."""
    sweep = load_sweep(str(_write(tmp_path, "close.toml", CLOSE + "[levels.poor]\n" + POOR)))
    spec = sweep.runs()[0]
    assert spec.level == "poor"
    scenario_file = _write(tmp_path, f"{spec.name}.toml", spec.scenario_toml)
    out = tmp_path / "run.mcap"
    with ProcessSet(tmp_path / "logs") as ps:
        proc = ps.run("swarm-run", [*CLI, "run", str(scenario_file), "--out", str(out), "--json"], 120.0)
        assert proc.returncode == 0, proc.describe()
    rec = Recording.open(out)
    scenario = load_scenario(str(scenario_file))
    assert scenario.sensor is not None and not scenario.sensor.camera.perfect
    mine = run_lockstep(scenario)
    recorded_dets, computed_dets = rec.detections(), mine.detections()
    late = dropped = 0
    for i in scenario.drone_ids:
        assert [d for _, d in recorded_dets[i]] == [d for _, d in computed_dets[i]]
        late += sum(1 for _, d in recorded_dets[i] if d.captured is not None and d.captured < d.tick)
        dropped += sum(1 for _, d in recorded_dets[i] if d.captured is None and d.tick >= 5)
    assert late > 0 and dropped == 0
    for a, b in zip(rec.world_states(), mine.world_states(), strict=True):
        assert (a.tick, a.poses, a.edges) == (b.tick, b.poses, b.edges)
    for i in scenario.drone_ids:
        for (_, a), (_, b) in zip(rec.commands()[i], mine.commands()[i], strict=True):
            assert (a.tick, a.u, a.u_des, a.qp.status, a.qp.used, a.qp.h) == (
                b.tick, b.u, b.u_des, b.qp.status, b.qp.used, b.qp.h,
            )  # fmt: skip
    # the sweep's row of the recording is the in-process row (wall-clock columns aside)
    timing = {"wall_time", "solve_us_p50", "solve_us_p99", "engine"}
    from swarm_runtime.sweep.metrics import run_row

    row_rec = run_row(rec, scenario, variant="safe", seed=5, wall_time=0, engine="x", level="poor")
    row_mine = run_row(mine, scenario, variant="safe", seed=5, wall_time=0, engine="x", level="poor")
    assert {k: v for k, v in row_rec.items() if k not in timing} == {
        k: v for k, v in row_mine.items() if k not in timing
    }
    assert row_rec["sense_max_range_error"] > 0 and row_rec["camera_recall"] < 1.0


@pytest.mark.slow
def test_the_sensing_sweep_end_to_end_through_the_cli(tmp_path: Path) -> None:
    out, scenarios = tmp_path / "out", tmp_path / "scenarios"
    rows = _sweep_through_the_cli(tmp_path, "tiny.toml", TINY_SENSING)
    assert tuple(rows[0]) == COLUMNS and len(rows) == 4
    assert {(r["variant"], r["level"], int(r["seed"])) for r in rows} == {
        ("safe", lv, s) for lv in ("perfect", "poor") for s in (0, 1)
    }
    for r in rows:
        assert r["status"] == "ok", r["error"]
        assert int(r["ticks"]) == 250 and int(r["n"]) == 3
        injected = float(r["sense_max_range_error"])
        if r["level"] == "perfect":
            assert injected == 0.0 and float(r["camera_recall"]) == 1.0
        else:
            assert 0.0 < injected < 6.0 * 0.1 * 6  # 6 sigma of 10 % at the 6 m range
            assert 0.0 < float(r["sense_max_bearing_error_deg"]) < 6 * 2.0
            assert 0.5 < float(r["camera_recall"]) < 1.0
    # the perfect level is the same run as the variant alone (no [sensor]: bit for bit)
    without_levels = TINY_SENSING.split("[levels.perfect]")[0].replace('cross = ["variants", "levels"]', "")
    without_levels += TINY_SENSING[TINY_SENSING.index("[variants.safe]") :]
    alone = load_sweep(str(_write(tmp_path, "alone.toml", without_levels)))
    base_row = execute(next(s for s in alone.runs() if s.seed == 0))
    perfect_row = next(r for r in rows if r["level"] == "perfect" and r["seed"] == "0")
    for key in ("edges_kept_run", "min_distance_all", "cost_end", "rotation_deg", "ticks_relaxed"):
        assert str(base_row[key]) == perfect_row[key]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["levels"]["perfect"] == {} and summary["cross"] == ["variants", "levels"]
    groups = {(g["variant"], g["level"], g["n"]): g for g in summary["groups"]}
    assert set(groups) == {("safe", "perfect", 3), ("safe", "poor", 3)}
    assert "collisions_beyond_bound" in groups["safe", "poor", 3]
    assert sorted(p.name for p in scenarios.glob("*.toml")) == sorted(
        f"safe-{lv}-n3-s{s}.toml" for lv in ("perfect", "poor") for s in (0, 1)
    )
    assert load_scenario(str(scenarios / "safe-poor-n3-s1.toml")).sensor.camera.latency_ticks == 5
    for name in FIGURES:
        assert (out / name).stat().st_size > 10_000
