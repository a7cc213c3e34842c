"""``swarm plot FILE [FILE2] [-o DIR]``: every figure of one run, or of two and their comparison."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from swarm_runtime.bag.plots.barriers import barrier_data, barrier_truth_data, draw_barriers
from swarm_runtime.bag.plots.comparison import Parts, draw_comparison
from swarm_runtime.bag.plots.coverage import COVERAGE_SAMPLES, coverage_data, draw_coverage, has_coverage_task
from swarm_runtime.bag.plots.distance import distance_data, draw_distance
from swarm_runtime.bag.plots.qp import draw_qp, qp_data
from swarm_runtime.bag.plots.run import Run, drone_ids, load_run
from swarm_runtime.bag.plots.trajectories import draw_trajectories, trajectory_data
from swarm_runtime.errors import RecordingError
from swarm_runtime.progress import LONG_TICKS, ProgressBar, recording_bar

__all__ = ["cmd_plot", "write_figures"]


def _unique_stems(runs: Sequence[Run]) -> list[str]:
    stems = [r.stem for r in runs]
    if len(stems) == 2 and stems[0] == stems[1]:
        stems = [f"{stems[0]}-A", f"{stems[1]}-B"]
    return stems


def _steps(run: Run) -> float:
    cov = min(len(run.rec.world_states()), COVERAGE_SAMPLES) if has_coverage_task(run.scenario) else 0
    return 8 + cov


def write_figures(
    run: Run, out_dir: Path, stem: str | None = None, bar: Any = None
) -> tuple[list[Path], Parts]:
    """Compute the series of one run and write its figures into ``out_dir``.

    Returns the paths written and ``(label, trajectories, distances, coverage or None)`` for a comparison.
    """
    bar = bar if bar is not None else ProgressBar("", None, enabled=False)
    stem = stem or run.stem
    title = run.label
    out: list[Path] = []
    bar.describe(f"{run.path.name}: trajectories")
    traj = trajectory_data(run.rec, run.scenario)
    bar.advance()
    out.append(draw_trajectories(traj, title, out_dir / f"{stem}-trajectories.png"))
    bar.advance()
    bar.describe(f"{run.path.name}: barrier functions")
    hdata = barrier_data(run.rec)
    source = "cmd"
    if not run.scenario.cbf_enabled and not any(hdata.values()):
        hdata, source = barrier_truth_data(run.rec, run.scenario), "truth"
    for i in drone_ids(run.rec, run.scenario):
        hdata.setdefault(i, {})
    bar.advance()
    out.append(draw_barriers(hdata, title, out_dir / f"{stem}-barriers.png", source=source))
    bar.advance()
    bar.describe(f"{run.path.name}: distances")
    dist = distance_data(run.rec, run.scenario)
    out.append(draw_distance(dist, title, out_dir / f"{stem}-distance.png"))
    bar.advance()
    cov = None
    if has_coverage_task(run.scenario):
        bar.describe(f"{run.path.name}: coverage cost")
        cov = coverage_data(run.rec, run.scenario, on_sample=bar.advance)
        out.append(draw_coverage(cov, title, out_dir / f"{stem}-coverage.png"))
    bar.advance()
    bar.describe(f"{run.path.name}: QP")
    out.append(draw_qp(qp_data(run.rec), title, out_dir / f"{stem}-qp.png", run.scenario.dt))
    bar.advance(2)
    return out, (title, traj, dist, cov)


def _err(msg: str) -> None:
    print(f"swarm: {msg}", file=sys.stderr)


def cmd_plot(args: argparse.Namespace) -> int:
    """``swarm plot FILE [FILE2] [-o DIR]``: 0 ok, 2 bad input (one line on stderr)."""
    files = [Path(f) for f in args.files]
    if not 1 <= len(files) <= 2:
        _err(f"plot takes one recording, or two to compare side by side (got {len(files)})")
        return 2
    runs: list[Run] = []
    for f in files:
        try:
            runs.append(load_run(f))
        except RecordingError as exc:
            _err(str(exc) if str(f) in str(exc) else f"{f}: {exc}")
            return 2
        if runs[-1].rec.truncated:
            _err(f"warning: {f} is truncated (its writer was killed): plotting its complete chunks")
    out_dir = Path(args.out_dir) if getattr(args, "out_dir", None) else files[0].resolve().parent
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        _err(f"{out_dir}: cannot create the output directory ({exc.strerror or exc})")
        return 2
    stems = _unique_stems(runs)
    long = any(len(r.rec.world_states()) >= LONG_TICKS for r in runs)
    total = sum(_steps(r) for r in runs) + (2 if len(runs) == 2 else 0)
    written: list[Path] = []
    try:
        with recording_bar(total, "plotting", enabled=long) as bar:
            parts = []
            for run, stem in zip(runs, stems, strict=True):
                paths, part = write_figures(run, out_dir, stem, bar)
                written += paths
                parts.append(part)
            if len(runs) == 2:
                bar.describe("comparison")
                written.append(draw_comparison(parts[0], parts[1], out_dir / f"{stems[0]}-vs-{stems[1]}.png"))
                bar.advance(2)
    except OSError as exc:
        _err(f"{out_dir}: cannot write a figure ({exc.strerror or exc})")
        return 1
    for p in written:
        print(p)
    return 0
