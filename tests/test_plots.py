"""Tests of swarm_runtime.bag.plots: the figures of `swarm plot` and the data that goes into them.

Two short real recordings are made once for the module (paper-validation with the CBF, paper-coverage
without it). The data extracted for each figure is checked against the recording read independently
(raw MCAP + msgpack), the PNG files are checked for being real, sensibly sized images, and bad input is
checked to fail with exit code 2 and one line on stderr.
"""

from __future__ import annotations

import contextlib
import io
import math
import os
import subprocess
import sys
from pathlib import Path

import msgpack
import numpy as np
import pytest
from helpers import record_run
from mcap.reader import make_reader
from mcap.writer import Writer

from swarm_runtime import cli
from swarm_runtime.bag import plots
from swarm_runtime.bag.recording import Recording, RecordingWriter
from swarm_runtime.control.coverage import coverage_cost

REPO = Path(__file__).resolve().parents[1]
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
FIGURES = ("trajectories", "barriers", "distance", "qp")


def _run(tmp: Path, name: str, *extra: str) -> Path:
    return record_run(tmp, name, 3, *extra)


@pytest.fixture(scope="module")
def recordings(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    tmp = tmp_path_factory.mktemp("plots")
    return {
        "validation": _run(tmp, "paper-validation"),
        "coverage": _run(tmp, "paper-coverage", "--no-cbf"),
    }


@pytest.fixture(scope="module")
def raw(recordings: dict[str, Path]) -> dict[str, dict[str, list[dict]]]:
    """Every recording read WITHOUT swarm_runtime: topic suffix -> decoded msgpack maps in file order."""
    out: dict[str, dict[str, list[dict]]] = {}
    for name, path in recordings.items():
        rows: dict[str, list[dict]] = {}
        with open(path, "rb") as fh:
            for _, channel, message in make_reader(fh).iter_messages(log_time_order=True):
                parts = channel.topic.split("/")
                if parts[-1] in ("state", "cmd", "detections"):
                    key = "state" if parts[-1] == "state" else f"{parts[-1]}/{parts[-2]}"
                    rows.setdefault(key, []).append(
                        msgpack.unpackb(message.data, raw=False, strict_map_key=False)
                    )
        for value in rows.values():
            value.sort(key=lambda m: m["tick"])
        out[name] = rows
    return out


@pytest.fixture(scope="module")
def runs(recordings: dict[str, Path]) -> dict[str, plots.Run]:
    return {name: plots.load_run(path) for name, path in recordings.items()}


@pytest.fixture(scope="module")
def written(recordings: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> dict[str, object]:
    """Run `swarm plot A B -o DIR` once (in process) and keep what it printed."""
    out_dir = tmp_path_factory.mktemp("figures")
    buf_out, buf_err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(buf_out), contextlib.redirect_stderr(buf_err):
        code = cli.main(
            ["plot", str(recordings["validation"]), str(recordings["coverage"]), "-o", str(out_dir)]
        )
    return {"code": code, "stdout": buf_out.getvalue(), "stderr": buf_err.getvalue(), "dir": out_dir}


def _png_size(path: Path) -> tuple[int, int]:
    try:
        from PIL import Image

        with Image.open(path) as img:
            return img.size
    except ImportError:  # pragma: no cover
        import matplotlib.image

        h, w = matplotlib.image.imread(path).shape[:2]
        return w, h


# ------------------------------------------------------------------------------------------------ files


def test_plot_writes_every_figure_and_prints_the_paths(written: dict[str, object]) -> None:
    assert written["code"] == 0, written["stderr"]
    out_dir = written["dir"]
    assert isinstance(out_dir, Path)
    expected = [out_dir / f"paper-validation-{f}.png" for f in FIGURES]
    expected += [out_dir / f"paper-coverage-{f}.png" for f in (*FIGURES, "coverage")]
    expected.append(out_dir / "paper-validation-vs-paper-coverage.png")
    printed = [Path(line) for line in str(written["stdout"]).splitlines()]
    assert sorted(printed) == sorted(expected)
    # no coverage figure for a run in which no drone covers
    assert not (out_dir / "paper-validation-coverage.png").exists()
    for path in expected:
        data = path.read_bytes()
        assert data.startswith(PNG_SIGNATURE), path
        assert len(data) > 10_000, path
        w, h = _png_size(path)
        assert 600 <= w <= 4000 and 300 <= h <= 4000, (path, w, h)
    w, h = _png_size(out_dir / "paper-validation-vs-paper-coverage.png")
    assert w > h  # side by side


def test_plot_defaults_to_the_directory_of_the_first_file(
    recordings: dict[str, Path], tmp_path: Path
) -> None:
    src = tmp_path / "copy.mcap"
    src.write_bytes(recordings["validation"].read_bytes())
    assert cli.main(["plot", str(src)]) == 0
    for f in FIGURES:
        assert (tmp_path / f"copy-{f}.png").stat().st_size > 10_000


# ------------------------------------------------------------------------------------------------ data


def test_trajectory_data_are_the_world_state_poses(runs, raw) -> None:
    for name in ("validation", "coverage"):
        data = plots.trajectory_data(runs[name].rec, runs[name].scenario)
        states = raw[name]["state"]
        ids = sorted({int(p[0]) for s in states for p in s["poses"]})
        assert sorted(data.tracks) == ids
        for i in ids:
            rows = [(s["tick"], s["t"], *p[1:]) for s in states for p in s["poses"] if p[0] == i]
            expect = np.array(rows, dtype=float)
            tr = data.tracks[i]
            np.testing.assert_array_equal(tr.tick, expect[:, 0])
            np.testing.assert_array_equal(tr.t, expect[:, 1])
            np.testing.assert_array_equal(tr.x, expect[:, 2])
            np.testing.assert_array_equal(tr.y, expect[:, 3])
            np.testing.assert_array_equal(tr.theta, expect[:, 4])
        assert data.initial_edges == sorted(tuple(e) for e in states[0]["edges"])
        assert data.final_edges == sorted(tuple(e) for e in states[-1]["edges"])
        assert data.beta_deg == runs[name].scenario.cbf.beta_deg
    # the waypoint goal of drone 0 in paper-validation
    assert plots.trajectory_data(runs["validation"].rec).goals == {0: (8.0, 3.0)}


def test_barrier_data_are_the_cmd_qp_h_values(runs, raw) -> None:
    data = plots.barrier_data(runs["validation"].rec)
    cmd_keys = sorted(k for k in raw["validation"] if k.startswith("cmd/"))
    assert sorted(data) == sorted(int(k.split("/")[1]) for k in cmd_keys)
    reported = 0
    for key in cmd_keys:
        drone = int(key.split("/")[1])
        expect: dict[int, list[tuple[float, ...]]] = {}
        for m in raw["validation"][key]:
            for j, h1, h2, h3 in m["qp"]["h"]:
                expect.setdefault(j, []).append((m["tick"], m["t"], h1, h2, h3))
        assert sorted(data[drone]) == sorted(expect)
        for j, rows in expect.items():
            a = np.array(rows)
            s = data[drone][j]
            for column, series in enumerate((s.tick, s.t, s.h1, s.h2, s.h3)):
                np.testing.assert_array_equal(series, a[:, column])
            reported += len(rows)
    assert reported > 0  # drone 0 guards drones 1 and 2 in this scenario
    assert sorted(data[0]) == [1, 2]


def test_barrier_truth_data_match_eq3_and_the_qp(runs, raw) -> None:
    run = runs["validation"]
    truth = plots.barrier_truth_data(run.rec, run.scenario)
    t, D = math.tan(math.radians(run.scenario.cbf.beta_deg) / 2), run.scenario.cbf.safe_distance
    states = raw["validation"]["state"]
    for i, j in (tuple(e) for e in states[0]["edges"]):
        rows = []
        for s in states:
            pose = {p[0]: p[1:] for p in s["poses"]}
            (xi, yi, th), (xj, yj, _) = pose[i], pose[j]
            dx, dy = xj - xi, yj - yi
            bx, by = math.cos(th) * dx + math.sin(th) * dy, -math.sin(th) * dx + math.cos(th) * dy
            rows.append((t * bx + by, t * bx - by, bx * bx + by * by - D * D))
        a = np.array(rows)
        s = truth[i][j]
        np.testing.assert_allclose(np.column_stack([s.h1, s.h2, s.h3]), a, rtol=0, atol=1e-12)
    # with the CBF on and noise-free detections, the QP saw exactly these values
    qp = plots.barrier_data(run.rec)
    for j, s in qp[0].items():
        np.testing.assert_allclose(s.h1, truth[0][j].h1, atol=1e-9)
        np.testing.assert_allclose(s.h3, truth[0][j].h3, atol=1e-9)


def test_barrier_figure_of_a_run_without_cbf_uses_the_ground_truth(runs, written) -> None:
    assert not any(plots.barrier_data(runs["coverage"].rec).values())  # CBF off: no qp.h at all
    assert (written["dir"] / "paper-coverage-barriers.png").stat().st_size > 10_000


def test_distance_data_match_numpy(runs, raw) -> None:
    for name in ("validation", "coverage"):
        data = plots.distance_data(runs[name].rec, runs[name].scenario)
        states = raw[name]["state"]
        edges0 = {(min(i, j), max(i, j)) for i, j in states[0]["edges"]}
        all_min, guarded_min = [], []
        for s in states:
            poses = sorted(s["poses"])
            ids = [p[0] for p in poses]
            xy = np.array([p[1:3] for p in poses])
            d = np.linalg.norm(xy[:, None, :] - xy[None, :, :], axis=-1)
            iu = np.triu_indices(len(ids), 1)
            all_min.append(d[iu].min())
            g = [d[a, b] for a, b in zip(*iu, strict=True) if (ids[a], ids[b]) in edges0]
            guarded_min.append(min(g) if g else np.nan)
        np.testing.assert_allclose(data.min_all, all_min, rtol=0, atol=1e-12)
        np.testing.assert_allclose(data.min_guarded, guarded_min, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(data.t, [s["t"] for s in states])
        assert data.safe_distance == runs[name].scenario.cbf.safe_distance
        assert data.guarded_pairs == sorted(edges0)
    # paper-validation guards 0-1 and 0-2 only: the guarded minimum is not the overall one at the start
    v = plots.distance_data(runs["validation"].rec)
    assert v.guarded_pairs == [(0, 1), (0, 2)]
    assert v.min_guarded[0] > v.min_all[0]


def test_coverage_data_are_the_cost_of_the_poses_and_subsample(runs, raw) -> None:
    run = runs["coverage"]
    states = raw["coverage"]["state"]
    task = run.scenario.task
    full = plots.coverage_data(run.rec, run.scenario)
    assert len(full.t) == len(states)  # short run: every tick
    few = plots.coverage_data(run.rec, run.scenario, max_samples=7)
    assert 2 <= len(few.t) <= 7
    assert few.tick[0] == states[0]["tick"] and few.tick[-1] == states[-1]["tick"]
    by_tick = {s["tick"]: s for s in states}
    for tick, t, cost in zip(few.tick, few.t, few.cost, strict=True):
        s = by_tick[int(tick)]
        assert t == s["t"]
        expect = coverage_cost(
            [p[1:3] for p in s["poses"]], run.scenario.world.bounds, task.sensing_radius, task.density
        )
        assert cost == pytest.approx(expect, rel=1e-12)
    assert few.sensing_radius == task.sensing_radius


def test_qp_data_are_the_cmd_status_and_solve_time(runs, raw) -> None:
    for name in ("validation", "coverage"):
        data = plots.qp_data(runs[name].rec)
        for key in (k for k in raw[name] if k.startswith("cmd/")):
            rows = raw[name][key]
            q = data[int(key.split("/")[1])]
            assert list(q.status) == [m["qp"]["status"] for m in rows]
            np.testing.assert_array_equal(q.solve_us, [m["qp"]["solve_us"] for m in rows])
            np.testing.assert_array_equal(q.t, [m["t"] for m in rows])
    statuses = {s for q in plots.qp_data(runs["coverage"].rec).values() for s in q.status}
    assert statuses == {"unconstrained"}  # CBF off


def test_running_median_and_heading_marks() -> None:
    v = np.array([1.0, 100.0, 1.0, 1.0, 1.0, 50.0, 1.0])
    med = plots.qp.running_median(v, 3)
    assert len(med) == len(v)
    np.testing.assert_array_equal(med[1:-1], [1, 1, 1, 1, 1])  # the spikes are gone (ends: shorter windows)
    assert len(plots.qp.running_median(np.arange(5.0), 99)) == 5
    n = 200
    tr = plots.DroneTrack(
        0, np.arange(n), np.arange(n) * 0.02, np.linspace(0, 4, n), np.zeros(n), np.zeros(n)
    )
    marks = plots.trajectories.heading_marks(tr, spacing=1.0)
    assert marks[0] == 0 and marks[-1] == n - 1 and 4 <= len(marks) <= 7


# ------------------------------------------------------------------------------------------------ bad input


def _bad(tmp_path: Path, name: str, data: bytes | None = None) -> Path:
    path = tmp_path / name
    if data is not None:
        path.write_bytes(data)
    return path


def _foreign_mcap(path: Path) -> Path:
    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start(profile="ros2", library="other-tool")
        sid = w.register_schema(name="Img", encoding="jsonschema", data=b'{"type":"object"}')
        cid = w.register_channel(topic="/camera/image", message_encoding="json", schema_id=sid)
        for k in range(5):
            w.add_message(channel_id=cid, log_time=k, publish_time=k, data=b'{"a": 1}')
        w.finish()
    return path


def _empty_swarm_recording(path: Path, scenario_toml: str) -> Path:
    with RecordingWriter(path, scenario_toml=scenario_toml):
        pass
    return path


@pytest.mark.parametrize("kind", ["empty", "random", "foreign", "missing", "no-states"])
def test_bad_input_exits_2_with_one_line(kind: str, tmp_path: Path, capsys, runs) -> None:
    if kind == "empty":
        path = _bad(tmp_path, "empty.mcap", b"")
    elif kind == "random":
        path = _bad(tmp_path, "random.mcap", np.random.default_rng(1).bytes(5000))
    elif kind == "foreign":
        path = _foreign_mcap(tmp_path / "foreign.mcap")
    elif kind == "missing":
        path = tmp_path / "nope.mcap"
    else:
        path = _empty_swarm_recording(tmp_path / "nostates.mcap", runs["validation"].rec.scenario_toml)
    code = cli.main(["plot", str(path), "-o", str(tmp_path / "out")])
    captured = capsys.readouterr()
    assert code == 2
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("swarm: "), captured.err
    assert str(path) in lines[0]
    assert "Traceback" not in captured.err
    assert captured.out == ""
    assert not (tmp_path / "out").exists()  # nothing written


def test_bad_second_file_writes_nothing(recordings, tmp_path: Path, capsys) -> None:
    bad = _bad(tmp_path, "junk.mcap", b"not an mcap at all")
    code = cli.main(["plot", str(recordings["validation"]), str(bad), "-o", str(tmp_path / "out")])
    assert code == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()


def test_three_files_is_a_usage_error(recordings, capsys) -> None:
    f = str(recordings["validation"])
    assert cli.main(["plot", f, f, f]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("swarm: ")


def test_bad_input_from_the_command_line_has_no_traceback(tmp_path: Path) -> None:
    path = _foreign_mcap(tmp_path / "foreign.mcap")
    proc = subprocess.run(
        [sys.executable, "-m", "swarm_runtime.cli", "plot", str(path)],
        capture_output=True,
        text=True,
        timeout=60,
        env={**os.environ, "PYTHONPATH": str(REPO)},
    )
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("swarm: ") and "not a swarm recording" in lines[0]
    assert "Traceback" not in proc.stderr


def test_a_truncated_recording_still_plots(recordings, tmp_path: Path, capsys) -> None:
    data = recordings["validation"].read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.8)])
    assert Recording.open(cut).truncated
    code = cli.main(["plot", str(cut), "-o", str(tmp_path)])
    err = capsys.readouterr().err
    if code == 2:  # the cut removed every world/state chunk: a clean refusal is fine too
        assert err.strip().startswith("swarm: ")
        return
    assert code == 0
    assert "truncated" in err
    assert (tmp_path / "cut-trajectories.png").stat().st_size > 10_000
