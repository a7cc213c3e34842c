"""``--set KEY=VALUE``: parsed as TOML, validated like the file, recorded in the run's scenario, shown in the
summary; on ``swarm run``, ``swarm world``, ``swarm sweep`` (every run) and ``swarm fly``'s loader."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest
from helpers import CLI, ProcessSet, last_json_object

from swarm_runtime.bag.recording import Recording
from swarm_runtime.cli import build_parser
from swarm_runtime.cli.common import overrides_row
from swarm_runtime.errors import ScenarioError
from swarm_runtime.scenario import apply_settings, load_scenario, parse_setting, scenario_from_toml
from swarm_runtime.sweep.settings import with_settings
from swarm_runtime.sweep.spec import sweep_from_map


def _apply(*texts: str):
    return apply_settings(load_scenario("paper-coverage"), [parse_setting(t) for t in texts])


# ------------------------------------------------------------------------------------------- parsing


@pytest.mark.parametrize(
    ("text", "key", "value"),
    [
        ("cbf.range_row=true", "cbf.range_row", True),
        ("world.proximity_range=1.0", "world.proximity_range", 1.0),
        ("sensor.camera.latency_ticks=5", "sensor.camera.latency_ticks", 5),
        ('cbf.relaxation="uniform"', "cbf.relaxation", "uniform"),
        ("cbf.relaxation=fewest-edges", "cbf.relaxation", "fewest-edges"),  # a bare word is a string
        ("drones[1].pose=[2.0, 2.5, 0.0]", "drones[1].pose", [2.0, 2.5, 0.0]),
        ("task.density={ kind = 'uniform' }", "task.density", {"kind": "uniform"}),
        (" seed = 7 ", "seed", 7),
    ],
)
def test_a_setting_is_a_dotted_key_and_a_toml_value(text: str, key: str, value: object) -> None:
    setting = parse_setting(text)
    assert (setting.key, setting.value) == (key, value)


@pytest.mark.parametrize(
    ("text", "field"),
    [
        ("cbf.range_row", "--set"),
        ("=1", "--set"),
        ("cbf..x=1", "--set"),
        ("cbf.beta_deg=[1,", "cbf.beta_deg"),
    ],
)
def test_a_malformed_setting_names_what_is_wrong(text: str, field: str) -> None:
    with pytest.raises(ScenarioError) as info:
        parse_setting(text)
    assert info.value.field == field


def test_settings_reach_the_scenario_and_only_what_they_set() -> None:
    base = load_scenario("paper-coverage")
    sc = _apply("cbf.range_row=true", "world.proximity_range=1.0", "sensor.camera.latency_ticks=5")
    assert sc.cbf.range_row and not base.cbf.range_row
    assert sc.world.proximity_range == 1.0
    assert sc.sensor is not None and sc.sensor.camera.latency_ticks == 5
    assert sc.cbf.beta_deg == base.cbf.beta_deg and sc.drones == base.drones
    assert _apply("drones[2].pose=[5.0, 1.0, 0.5]").drones[2].pose == (5.0, 1.0, 0.5)
    assert _apply("seed=3", "seed=4").seed == 4  # in order: the last one wins


@pytest.mark.parametrize(
    ("text", "field"),
    [
        ("cbf.range_rowx=true", "cbf.range_rowx"),  # unknown key
        ("cbf.range_row=1", "cbf.range_row"),  # wrong type
        ("world.proximity_range=-1.0", "world.proximity_range"),  # out of range
        ("cbf.relaxation=sometimes", "cbf.relaxation"),  # not a choice
        ("dt.x=1", "dt"),  # into a value that is not a table
        ("drones[9].pose=[1, 1, 0]", "drones[9]"),
    ],
)
def test_a_bad_setting_is_named_as_the_file_would_name_it(text: str, field: str) -> None:
    with pytest.raises(ScenarioError) as info:
        _apply(text)
    assert info.value.field == field
    assert f"--set {text}" in str(info.value)


# ------------------------------------------------------------------------------------------- the verbs


def test_swarm_run_with_set_records_and_shows_the_override(tmp_path: Path) -> None:
    out = tmp_path / "run.mcap"
    argv = [
        *CLI,
        "run",
        "paper-coverage",
        "--set",
        "cbf.range_row=true",
        "--duration",
        "2",
        "--out",
        str(out),
    ]
    with ProcessSet(tmp_path / "logs") as ps:
        proc = ps.run("swarm-run", argv, 180.0)
        assert proc.returncode == 0, proc.describe()
        text = proc.stdout()
        as_json = ps.run("swarm-run-json", [*argv[:-2], "--out", str(tmp_path / "j.mcap"), "--json"], 180.0)
    assert as_json.returncode == 0, as_json.describe()
    # the summary's header names the override
    assert text.splitlines()[0].split() == ["overrides", "cbf.range_row=true"]
    assert last_json_object(as_json.stdout())["overrides"] == "cbf.range_row=true"
    # the recording's resolved scenario holds it (the metadata record and the attachment)
    rec = Recording.open(out)
    sc = scenario_from_toml(rec.scenario_toml, source=str(out))
    assert sc.cbf.range_row is True and sc.duration == 2.0
    assert "range_row = true" in rec.scenario_toml
    attached = scenario_from_toml(rec.attachments["scenario.toml"].decode("utf-8"), source=str(out))
    assert attached == sc


def test_swarm_run_without_set_has_no_overrides_row() -> None:
    """The header row appears only with ``--set``: the paper's summary stays as it was."""
    parser = build_parser()
    assert overrides_row(parser.parse_args(["run", "paper-coverage"])) == {}
    args = parser.parse_args(["run", "paper-coverage", "--set", "a.b=1", "--set", "c=x"])
    assert overrides_row(args) == {"overrides": "a.b=1 c=x"}


@pytest.mark.parametrize(
    ("verb", "setting", "named"),
    [
        (["run", "paper-coverage"], "cbf.range_rowx=true", "cbf.range_rowx"),
        (["run", "paper-coverage"], "cbf.range_row=maybe", "cbf.range_row"),
        (["run", "paper-coverage"], "cbf.beta_deg=[1,", "cbf.beta_deg"),
        (["run", "paper-coverage"], "no-equals-sign", "--set"),
        (
            ["world", "paper-coverage", "--listen", "tcp/127.0.0.1:1"],
            "world.proximity_range=-2",
            "world.proximity_range",
        ),
        (["sweep", "standard"], "cbf.gamma_f=-1.0", "cbf.gamma_f"),
        (["sweep", "standard"], "drones[0].pose=[1, 1, 0]", "drones[0].pose"),
        (["fly", "paper-coverage", "--hardware", "fake-mavlink", "--dry-run"], "cbf.nope=1", "cbf.nope"),
        (["hardware", "check", "fake-mavlink", "--timeout", "0.1"], "cbf.range_row=true", "--set"),
        (["hardware", "fake", "paper-validation", "--hardware", "fake-mavlink"], "cbf.nope=1", "cbf.nope"),
    ],
)
def test_a_bad_set_exits_2_naming_the_key(verb: list[str], setting: str, named: str, tmp_path: Path) -> None:
    proc = subprocess.run(
        [*CLI, *verb, "--set", setting], capture_output=True, text=True, timeout=120, cwd=tmp_path
    )
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    assert named in proc.stderr and "Traceback" not in proc.stderr, proc.stderr


SMALL = {
    "name": "small",
    "counts": [3],
    "seeds": 2,
    "duration": 1.0,
    "starts": {"cluster_radius": 1.5},
    "variants": {"paper": {"cbf": {"relaxation": "uniform"}}, "safe": {"world": {"proximity_range": 2.0}}},
    "levels": {"perfect": {}, "poor": {"sensor": {"camera": {"p_detect": 0.8}}}},
}


def test_the_sweep_applies_a_setting_to_every_run() -> None:
    sweep = with_settings(sweep_from_map(SMALL), [parse_setting("cbf.range_row=true")])
    runs = sweep.runs()
    assert len(runs) == 2 * 2 * 2
    for run in runs:
        sc = scenario_from_toml(run.scenario_toml)
        assert sc.cbf.range_row is True
        # after the variant and the level: both still apply
        assert (sc.world.proximity_range == 2.0) == (run.variant == "safe")
        assert (sc.sensor is not None) == (run.level == "poor")
    untouched = sweep_from_map(SMALL).runs()
    assert all(not scenario_from_toml(r.scenario_toml).cbf.range_row for r in untouched)


def test_a_sweep_setting_bad_for_one_variant_names_it() -> None:
    with pytest.raises(ScenarioError) as info:
        with_settings(sweep_from_map(SMALL), [parse_setting("sensor.camera.p_detect=3.0")])
    assert info.value.field == "sensor.camera.p_detect"


def test_swarm_sweep_with_set_runs_it_everywhere(tmp_path: Path) -> None:
    path = tmp_path / "tiny.toml"
    path.write_text(
        'name = "tiny"\ncounts = [3]\nseeds = 1\nduration = 1.0\n[starts]\ncluster_radius = 1.5\n'
        "[variants.a]\ncbf.enabled = true\n[variants.b]\ncbf.enabled = false\n"
    )
    out, scen = tmp_path / "out", tmp_path / "scen"
    argv = [*CLI, "sweep", str(path), "--out", str(out), "--workers", "1", "--no-plots"]
    argv += ["--scenarios", str(scen), "--set", "world.proximity_range=1.5"]
    with ProcessSet(tmp_path / "logs") as ps:
        proc = ps.run("swarm-sweep", argv, 180.0)
    assert proc.returncode == 0, proc.describe()
    assert "overrides  world.proximity_range=1.5" in proc.stderr()
    files = sorted(scen.glob("*.toml"))
    assert len(files) == 2
    assert all(load_scenario(str(f)).world.proximity_range == 1.5 for f in files)
    assert json.loads((out / "summary.json").read_text())["overrides"] == ["world.proximity_range=1.5"]
