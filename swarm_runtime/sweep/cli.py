"""``swarm sweep SWEEP.toml``: load, run with a progress bar, write the table, the summary and the plots.

Exit codes: 0 every run finished; 1 some run failed (its row says why); 2 a bad sweep file (one line
naming the field) or bad arguments; 130 interrupted (the rows finished by then are kept).
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import time
from pathlib import Path
from typing import Any

from swarm_runtime.errors import SwarmError

__all__ = ["add_arguments", "cmd_sweep"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The arguments of ``swarm sweep``."""
    p.add_argument("sweep", help="sweep file, or a built-in sweep name (e.g. standard)")
    p.add_argument("--out", help="output directory (default sweeps/<name>-<time>)")
    p.add_argument("--workers", type=int, help="worker processes (default: the number of cores)")
    engine = p.add_mutually_exclusive_group()
    engine.add_argument("--distributed", action="store_true", help="run each through `swarm run` (processes)")
    engine.add_argument(
        "--dask", metavar="ADDRESS", help="send the runs to a Dask scheduler, tcp://HOST:8786"
    )
    p.add_argument(
        "--scenarios", metavar="DIR", help="write every run's scenario there (TOML for `swarm run`)"
    )
    p.add_argument("--no-plots", action="store_true", help="skip the PNG figures")


def _err(msg: str) -> None:
    print(f"swarm: {msg}", file=sys.stderr)


def _progress(total: int):
    """A rich progress bar on a terminal; otherwise one line per finished run on stderr."""
    if not sys.stderr.isatty():

        def line(row: dict[str, Any], done: int, planned: int) -> None:
            state = "ok" if row["status"] == "ok" else f"ERROR {row['error']}"
            label = row["variant"] + (f"/{row['level']}" if row.get("level") else "")
            print(
                f"[{done}/{planned}] {label} N={row['n']} seed={row['seed']}: {state}",
                file=sys.stderr,
                flush=True,
            )

        return None, line
    from swarm_runtime.progress import ProgressBar

    bar = ProgressBar("sweep", total, count="of", fields=("last",), remaining=True)

    def update(row: dict[str, Any], done: int, planned: int) -> None:
        last = f"{row['variant']} N={row['n']} s{row['seed']}" + ("" if row["status"] == "ok" else " FAILED")
        bar.update(done, last=last)

    return bar, update


def _print_table(summary_groups: list[dict[str, Any]]) -> None:
    from rich.console import Console
    from rich.table import Table

    leveled = any(g.get("level") for g in summary_groups)
    columns = ["variant", *(["level"] if leveled else []), "N", "runs", "edges kept", "collisions"]
    columns += [*(["beyond bound"] if leveled else []), "relaxed", "min distance (all pairs)"]
    title = "median / worst per N, variant" + (" and level" if leveled else "")
    table = Table(*columns, box=None, title=title)

    def pair(stats: dict[str, Any], fmt: str) -> str:
        return " / ".join("-" if stats[k] is None else fmt.format(stats[k]) for k in ("median", "worst"))

    for g in summary_groups:
        cells = [g["variant"], *([g.get("level", "")] if leveled else []), str(g["n"])]
        cells += [
            str(g["runs"]) + (f" ({g['failed']} failed)" if g["failed"] else ""),
            pair(g["edges_kept_run_share"], "{:.0%}"),
            pair(g["collisions"], "{:.0f}"),
        ]
        if leveled:
            cells.append(pair(g["collisions_beyond_bound"], "{:.0f}"))
        cells += [pair(g["relaxed_share"], "{:.1%}"), pair(g["min_distance_all"], "{:.3f} m")]
        table.add_row(*cells)
    Console(highlight=False).print(table)


def _say_what_needs_physics(plan: list) -> None:
    """Name the runs whose plant is crazyflow when the optional extra ``physics`` is not installed: they run
    and fail with that reason in their rows; the others are unaffected."""
    import importlib.util

    needing = [spec for spec in plan if spec.needs_physics]
    if needing and importlib.util.find_spec("crazyflow") is None:
        cells = sorted({spec.level or spec.variant for spec in needing})
        _err(
            f"{len(needing)} of {len(plan)} runs ({', '.join(cells)}) fly the crazyflow plant, which needs the "
            "optional extra `physics` (pip install -e '.[physics]'); crazyflow is not installed here, so their "
            "rows will say so (status error) and every other run goes on"
        )


def cmd_sweep(args: argparse.Namespace) -> int:
    """``swarm sweep``: see the module docstring for the exit codes."""
    import json

    from swarm_runtime.sweep.runner import run_sweep
    from swarm_runtime.sweep.settings import with_settings
    from swarm_runtime.sweep.spec import load_sweep

    try:
        sweep = load_sweep(args.sweep)
    except SwarmError as exc:
        _err(f"bad sweep file: {exc}")
        return 2
    try:
        sweep = with_settings(sweep, getattr(args, "settings", None) or [])
    except SwarmError as exc:
        _err(f"bad --set: {exc}")
        return 2
    if args.workers is not None and args.workers < 1:
        _err(f"--workers: must be >= 1, got {args.workers}")
        return 2
    out = Path(args.out) if args.out else Path("sweeps") / f"{sweep.name}-{time.strftime('%Y%m%d-%H%M%S')}"
    try:
        plan = sweep.runs()
    except SwarmError as exc:  # no feasible start (a room too small for the drone count)
        _err(f"bad sweep file: starts: {exc}")
        return 2
    _say_what_needs_physics(plan)
    workers = args.workers or os.cpu_count() or 1
    where = f"Dask at {args.dask}" if args.dask else f"{workers} worker(s)"
    engine = "distributed (swarm run)" if args.distributed else "in-process"
    print(f"swarm sweep: {sweep.name}, {len(plan)} runs, {engine}, {where} -> {out}", file=sys.stderr)
    if sweep.settings:
        print(f"overrides  {' '.join(s.text for s in sweep.settings)}", file=sys.stderr)
    signal.signal(signal.SIGTERM, lambda *_: (_ for _ in ()).throw(KeyboardInterrupt()))
    bar, on_row = _progress(len(plan))
    try:
        result = run_sweep(
            sweep,
            out,
            workers=workers,
            distributed=args.distributed,
            dask_address=args.dask,
            scenarios_dir=Path(args.scenarios) if args.scenarios else None,
            on_row=on_row,
            specs=plan,
        )
    except (RuntimeError, OSError) as exc:
        _err(str(exc))
        return 1
    finally:
        if bar is not None:
            bar.close()
    if not args.no_plots and result.rows:
        from swarm_runtime.sweep.plots import write_sweep_figures

        write_sweep_figures(out)
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    _print_table(summary["groups"])
    print(
        f"{len(result.rows)}/{result.planned} runs in {result.wall_time:.1f} s"
        + (f", {result.failed} failed" if result.failed else "")
        + (" (INTERRUPTED: the finished rows are kept)" if result.interrupted else "")
        + f" -> {out}/results.csv, summary.json"
        + ("" if args.no_plots else ", *.png"),
    )
    if result.interrupted:
        return 130
    return 1 if result.failed else 0
