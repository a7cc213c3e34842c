"""``swarm run``: a scenario on this machine (world, recorder and one agent per drone), then its summary."""

from __future__ import annotations

import argparse
import signal
import sys
import time
from pathlib import Path

from swarm_runtime.errors import ScenarioError

from .common import (
    EXIT_FAIL,
    EXIT_OK,
    EXIT_USAGE,
    add_set_argument,
    console,
    err,
    overrides_row,
    positive_int,
    print_metrics,
    stopped_and_metrics,
)

__all__ = ["add_parsers", "cmd_run", "load_scenario_args"]


def load_scenario_args(args: argparse.Namespace, **flags):
    """The scenario of ``args.scenario`` with ``--set`` applied, then the explicit flags (``duration``,
    ``mode``, ``cbf_enabled``, ``seed``: a flag is more specific than a ``--set`` of the same field).

    Raises
    ------
    ScenarioError
        Naming the field.
    """
    from swarm_runtime.scenario import apply_settings, load_scenario, with_overrides

    scenario = apply_settings(load_scenario(args.scenario), getattr(args, "settings", None) or [])
    return with_overrides(scenario, **flags)


def cmd_run(args: argparse.Namespace) -> int:
    """``swarm run``: 0 on a completed run, 1 on a failed one, 2 on a bad scenario, 130 interrupted."""
    from swarm_runtime.orchestrator import run_scenario

    try:
        scenario = load_scenario_args(
            args,
            duration=args.duration,
            mode=args.mode,
            cbf_enabled=False if getattr(args, "no_cbf", False) else None,
            seed=args.seed,
        )
    except ScenarioError as exc:
        err(f"bad scenario: {exc}")
        return EXIT_USAGE
    out = (
        Path(args.out)
        if args.out
        else Path("recordings") / f"{scenario.name}-{time.strftime('%Y%m%d-%H%M%S')}.mcap"
    )
    # SIGTERM behaves as Ctrl-C: stop the children in order and keep the recording.
    signal.signal(signal.SIGTERM, lambda *_: (_ for _ in ()).throw(KeyboardInterrupt()))

    progress = None
    bar = None
    if sys.stderr.isatty() and not args.json:
        from swarm_runtime.progress import ProgressBar

        bar = ProgressBar(scenario.name, scenario.ticks, fields=("sim", "rate"), console=console())

        def progress(event: dict) -> None:
            if event.get("event") == "tick" and event.get("wall", 0) > 0:
                tick, t, wall = event["tick"] + 1, event["t"], event["wall"]
                bar.update(
                    tick,
                    sim=f"{t:6.1f}/{scenario.duration:.0f} s sim",
                    rate=f"{tick / wall:7.0f} ticks/s  {t / wall:5.1f}x real time",
                )
    else:
        print(
            f"swarm run: {scenario.name}, {len(scenario.drones)} drones, {scenario.mode}, "
            f"{scenario.ticks} ticks -> {out}",
            file=sys.stderr,
        )
    try:
        view = (args.view_port if args.view_port is not None else 8765) if args.view else None
        outcome = run_scenario(
            scenario,
            out,
            progress,
            recorder=args.recorder,
            drones_per_process=args.drones_per_process,
            view_port=view,
        )
    finally:
        if bar is not None:
            bar.close()
    metrics = stopped_and_metrics(outcome, out, "run")
    if metrics is None:
        return EXIT_FAIL
    extra = {"recording": str(out), "completed": outcome.ok}
    print_metrics(metrics, args.json, extra, header=overrides_row(args))
    if outcome.reason == "interrupted":
        return 130
    return EXIT_OK if outcome.ok else EXIT_FAIL


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Register ``swarm run``."""
    r = sub.add_parser("run", help="run a scenario: world, recorder and one agent per drone")
    r.add_argument("scenario", help="built-in scenario name (see `swarm list`) or TOML file")
    r.add_argument("--out", help="recording file (default recordings/<name>-<time>.mcap)")
    r.add_argument("--duration", type=float, help="override the duration, s")
    r.add_argument("--mode", choices=("lockstep", "realtime"), help="override the clock mode")
    r.add_argument("--no-cbf", action="store_true", help="run without the CBF (the paper's Fig. 9)")
    r.add_argument("--seed", type=int, help="override the seed")
    add_set_argument(r)
    r.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    r.add_argument("--view", action="store_true", help="also serve the run live to Foxglove (swarm view)")
    r.add_argument(
        "--view-port", type=int, default=None, metavar="P", help="the viewer's WebSocket port (default 8765)"
    )
    r.add_argument(
        "--recorder",
        choices=("world", "process"),
        default="world",
        help="who writes the recording: the world itself (default) or a separate `swarm record` process",
    )
    r.add_argument(
        "--drones-per-process",
        type=positive_int,
        default=1,
        metavar="K",
        help="host K drones' agents per process, each with its own session (default 1)",
    )
    r.set_defaults(func=cmd_run)
