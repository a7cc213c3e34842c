"""The documentation site builds with ``mkdocs build --strict``: no broken link or anchor, no page missing from
the nav, every generated reference page (the CLI from the parsers, the fields from the validators, the
messages from the wire module, the API from the docstrings) produced without a warning. The docs' packages
are in the ``test`` extra, so this test runs wherever the suite does (it never skips)."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

#: The build's time bound, s: well above its ~10 s of CPU on the 2-core machine, loaded.
BUILD_TIMEOUT = 240


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, subprocess.CompletedProcess, float]:
    out = tmp_path_factory.mktemp("site")
    env = {
        **os.environ,
        "NO_MKDOCS_2_WARNING": "true",  # mkdocs-material's end-of-life banner
        "DISABLE_MKDOCS_2_WARNING": "true",  # the ProperDocs banner of gen-files / literate-nav
        "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]),
    }
    t0 = time.monotonic()
    proc = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(out)],
        cwd=REPO,
        env=env,
        capture_output=True,
        text=True,
        timeout=BUILD_TIMEOUT,
    )
    return out, proc, time.monotonic() - t0


def test_the_site_builds_strict(site) -> None:
    out, proc, _ = site
    assert proc.returncode == 0, proc.stderr[-4000:]
    assert "WARNING" not in proc.stderr, proc.stderr[-4000:]
    assert (out / "index.html").is_file()


def test_the_generated_references_are_there(site) -> None:
    out, proc, _ = site
    assert proc.returncode == 0, proc.stderr[-4000:]
    cli = (out / "reference" / "cli" / "index.html").read_text(encoding="utf-8")
    for verb in ("swarm run", "swarm fly", "swarm sweep", "swarm world", "swarm hardware check", "--set"):
        assert verb in cli, verb
    scenario = (out / "reference" / "scenario" / "index.html").read_text(encoding="utf-8")
    for field in (
        "cbf.range_row",
        "world.proximity_range",
        "sensor.camera.latency_ticks",
        "tracking.timeout",
    ):
        assert field in scenario, field
    assert "supervisor.pose_timeout" in (out / "reference" / "hardware" / "index.html").read_text(
        encoding="utf-8"
    )
    assert "starts.headings" in (out / "reference" / "sweep" / "index.html").read_text(encoding="utf-8")
    messages = (out / "reference" / "messages" / "index.html").read_text(encoding="utf-8")
    for kind in ("detections", "cmd", "world_state", "world_events", "config"):
        assert kind in messages, kind
    api = out / "reference" / "api" / "swarm_runtime" / "control" / "cbf" / "index.html"
    assert "FovCbf" in api.read_text(encoding="utf-8")


def test_every_readme_link_into_the_docs_exists() -> None:
    """The README points into docs/: each such link names a page that exists."""
    import re

    text = (REPO / "README.md").read_text(encoding="utf-8")
    links = re.findall(r"\]\((docs/[^)#\s]+)", text)
    assert links, "the README links no docs page"
    missing = [link for link in links if not (REPO / link).is_file()]
    assert not missing, missing


def test_the_field_probe_finds_every_field_the_validator_knows() -> None:
    """The scenario reference's fields are found by probing the validator; they must be exactly the fields its
    own tables name (so that a field added to the validator appears in the reference by itself)."""
    sys.path.insert(0, str(REPO / "scripts" / "docs"))
    try:
        from fieldtables import Prober
    finally:
        sys.path.remove(str(REPO / "scripts" / "docs"))
    from swarm_runtime.errors import ScenarioError
    from swarm_runtime.scenario import scenario_from_map, validate

    base = {"name": "probe", "drones": [{"id": 0, "pose": [1.0, 1.0, 0.0]}]}
    docs = {d.path: d for d in Prober(scenario_from_map, ScenarioError).walk(base)}
    expected = {f"world.{f}" for f in validate._WORLD_FIELDS} | {f"cbf.{f}" for f in validate._CBF_FIELDS}
    expected |= {f"tracking.{f}" for f in validate._TRACKING_FIELDS}
    expected |= {f"drones[0].{f}" for f in ("id", "pose")} | {"task.kind", "task.goal", "task.density.sigma"}
    assert expected <= set(docs), sorted(expected - set(docs))
    assert docs["cbf.safe_distance"].checks == ["expected a number", "must be > 0"]
    assert docs["drones[0].pose"].default == "required"
    assert docs["task.density.sigma"].only_with == 'task.density.kind = "gaussian"'
