"""``swarm sweep speed`` (issue 21): the built-in file's cells, what each variant's controller models, and a
crazyflow cell without the `physics` extra said clearly."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

from swarm_runtime.sweep.runner import read_results
from swarm_runtime.sweep.spec import load_sweep


def test_the_speed_sweep_is_built_in_with_its_cells() -> None:
    sweep = load_sweep("speed")
    assert sweep.counts == (4, 8, 12) and len(sweep.seeds) >= 5
    assert set(sweep.variants) == {"safe-range", "estimated", "dynamics-aware"}
    assert len(sweep.levels) == 16 and sweep.size == 720
    speeds, plants = set(), set()
    for level in sweep.levels:
        s = sweep.scenario("dynamics-aware", 4, 0, level)
        speeds.add(s.cbf.v_max)
        kind = "kinematic" if s.plant is None else s.plant.kind  # absent: kinematic
        plants.add((kind, s.plant.tau_v if kind == "lag" else None))
        assert s.cbf.dynamics == "lag"
        # one acceleration bound in the rows and in the estimator
        assert s.tracking is not None and s.tracking.accel_max == s.cbf.accel_max
        if kind == "lag":  # the controller's model of its plant is the plant
            assert (s.cbf.tau_v, s.cbf.accel_max) == (s.plant.tau_v, s.plant.accel_max)
    assert speeds == {0.1, 0.25, 0.5, 1.0}
    assert plants == {("kinematic", None), ("lag", 0.1), ("lag", 0.3), ("crazyflow", None)}
    estimated = sweep.scenario("estimated", 4, 0, "v50-lag300ms")
    assert estimated.cbf.dynamics == "kinematic" and estimated.tracking.accel_max == 0.1
    safe = sweep.scenario("safe-range", 4, 0, "v50-lag300ms")
    assert safe.cbf.neighbor_model == "worst-case" and safe.tracking is None and safe.cbf.range_row


def test_crazyflow_cells_are_the_ones_needing_physics() -> None:
    sweep = load_sweep("speed")
    sweep = type(sweep)(**{**sweep.__dict__, "counts": (4,), "seeds": (0,)})
    plan = sweep.runs()
    needing = {spec.level for spec in plan if spec.needs_physics}
    assert needing == {f"v{v}-cf" for v in (10, 25, 50, 100)}


@pytest.mark.skipif(importlib.util.find_spec("crazyflow") is not None, reason="crazyflow is installed here")
@pytest.mark.timeout(120)
def test_without_physics_a_crazyflow_cell_says_so(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from swarm_runtime.cli import main as cli_main

    sweep = tmp_path / "cf.toml"
    sweep.write_text(
        'name = "cf"\nbase = "paper-coverage-symmetric"\ncounts = [3]\nseeds = 1\nduration = 0.1\n'
        "[variants.safe]\nworld.proximity_range = 1.0\n"
        '[levels.kin]\n[levels.cf]\nplant = { kind = "crazyflow" }\n'
    )
    out = tmp_path / "out"
    rc = cli_main(["sweep", str(sweep), "--workers", "1", "--no-plots", "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 1
    assert "1 of 2 runs (cf)" in err and "`physics`" in err
    rows = {r["level"]: r for r in read_results(out / "results.csv")}
    assert rows["kin"]["status"] == "ok"
    assert rows["cf"]["status"] == "error" and "physics" in rows["cf"]["error"]
