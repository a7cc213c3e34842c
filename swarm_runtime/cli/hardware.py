"""``swarm fly``, ``swarm hardware check|fake``, ``swarm stop|estop``: real vehicles (or fake ones).

The flight's logic (what a stop or an estop means, the exit codes of a flight) lives in
:mod:`swarm_runtime.fly`; this module parses, calls it and prints.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from swarm_runtime.errors import ScenarioError, SwarmError
from swarm_runtime.hardware.fake_options import add_fake_arguments

from .common import (
    EXIT_FAIL,
    EXIT_OK,
    EXIT_USAGE,
    add_set_argument,
    err,
    overrides_row,
    print_metrics,
    stopped_and_metrics,
)
from .run import load_scenario_args

__all__ = ["add_parsers", "cmd_ctl", "cmd_fly", "cmd_hardware"]


def cmd_fly(args: argparse.Namespace) -> int:
    """``swarm fly``: 0 on a flight that ran and landed, 1 otherwise, 2 on a bad file, 130 interrupted."""
    from swarm_runtime.fly import fly
    from swarm_runtime.hardware.config import load_hardware

    try:
        scenario = load_scenario_args(args, duration=args.duration, mode="realtime")
        load_hardware(args.hardware).check_against(scenario)
    except ScenarioError as exc:
        err(f"bad scenario or hardware file: {exc}")
        return EXIT_USAGE
    out = (
        Path(args.out)
        if args.out
        else Path("recordings") / f"{scenario.name}-fly-{time.strftime('%Y%m%d-%H%M%S')}.mcap"
    )

    def progress(event: dict) -> None:
        if event.get("event") == "supervisor":
            who = f" drones {event.get('drones')}" if event.get("drones") else ""
            print(
                f"supervisor [{event.get('phase')}] {event.get('kind')}{who}: {event.get('reason')}",
                file=sys.stderr,
            )

    outcome = fly(scenario, args.hardware, out, dry_run=args.dry_run, progress=progress)
    metrics = stopped_and_metrics(outcome, out, "flight")
    if metrics is None:
        return EXIT_FAIL
    extra = {"recording": str(out), "completed": outcome.ok, "dry_run": args.dry_run}
    extra.update(
        {
            "final_phase": outcome.world_done.get("phase"),
            "drone_states": outcome.world_done.get("states"),
            "vehicles": outcome.world_done.get("vehicles"),
        }
    )
    if outcome.agents_lost:
        extra["agents_lost"] = outcome.agents_lost
    print_metrics(metrics, args.json, extra, header=overrides_row(args))
    if outcome.interrupts:
        return 130
    if outcome.ok and "run" not in (outcome.world_done.get("phases") or []):
        err("the flight never started its run: see the supervisor's lines above")
        return EXIT_FAIL
    return EXIT_OK if outcome.ok else EXIT_FAIL


def cmd_hardware(args: argparse.Namespace) -> int:
    """``swarm hardware check`` / ``swarm hardware fake``."""
    from swarm_runtime.hardware.commands import hardware_check, hardware_fake

    try:
        if args.hardware_verb == "check":
            if args.settings and not args.scenario:
                raise ScenarioError("--set", "sets a field of the --scenario: give one")
            scenario = load_scenario_args(args) if args.scenario else None
            return hardware_check(args.hw, scenario, timeout=args.timeout)
        from swarm_runtime.hardware.fake_options import options_from_args

        return hardware_fake(load_scenario_args(args), args.hardware, args.only, options_from_args(args))
    except ScenarioError as exc:
        err(f"bad scenario or hardware file: {exc}")
        return EXIT_USAGE


def cmd_ctl(args: argparse.Namespace) -> int:
    """``swarm stop`` / ``swarm estop``: send the request; exit 0 only if every vehicle acknowledged
    (:func:`swarm_runtime.fly.run_ctl` names the ones that did not)."""
    from swarm_runtime.fly import run_ctl

    try:
        return run_ctl(
            args.verb, connect=args.connect, credentials_file=args.credentials, run=args.run, timeout=args.timeout
        )
    except (SwarmError, ValueError) as exc:
        err(f"{args.verb}: {exc}")
        return EXIT_FAIL


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Register ``swarm fly``, ``swarm hardware``, ``swarm stop`` and ``swarm estop``."""
    fl = sub.add_parser("fly", help="fly real drones (realtime): world in hardware mode, recording, agents")
    fl.add_argument("scenario", help="built-in scenario name or TOML file")
    fl.add_argument(
        "--hardware", required=True, metavar="HW", help="hardware file, or a built-in (fake-mavlink)"
    )
    fl.add_argument(
        "--dry-run", action="store_true", help="real poses in, the agents' commands recorded, nothing sent"
    )
    fl.add_argument(
        "--duration", type=float, help="how long the run phase lasts, s (takeoff and landing on top)"
    )
    add_set_argument(fl)
    fl.add_argument("--out", help="recording file (default recordings/<name>-fly-<time>.mcap)")
    fl.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    fl.set_defaults(func=cmd_fly)

    hwp = sub.add_parser("hardware", help="check a hardware file's vehicles, or run fake ones")
    hw_sub = hwp.add_subparsers(dest="hardware_verb", required=True, metavar="VERB")
    chk = hw_sub.add_parser(
        "check", help="connect, list the bodies / vehicles seen, each drone's pose and age"
    )
    chk.add_argument("hw", metavar="HW", help="hardware file, or a built-in")
    chk.add_argument("--scenario", help="also check the poses against this scenario's room and drones")
    add_set_argument(chk, "the --scenario")
    chk.add_argument("--timeout", type=float, default=5.0, help="how long to listen, s")
    chk.set_defaults(func=cmd_hardware)
    fk = hw_sub.add_parser("fake", help="one fake MAVLink vehicle per drone on loopback, until Ctrl-C")
    fk.add_argument("scenario", help="built-in scenario name or TOML file")
    fk.add_argument(
        "--hardware", required=True, metavar="HW", help="hardware file, or a built-in (fake-mavlink)"
    )
    fk.add_argument("--only", type=int, nargs="+", metavar="ID", help="only these drones' vehicles")
    add_fake_arguments(fk)
    add_set_argument(fk)
    fk.set_defaults(func=cmd_hardware)

    for verb, helptext in (
        ("stop", "land every drone of a flight"),
        ("estop", "stop every motor of a flight now"),
    ):
        ctl = sub.add_parser(verb, help=helptext)
        ctl.add_argument("--credentials", metavar="FILE", help="the operator file `swarm fly` wrote")
        ctl.add_argument("--connect", metavar="E", help="the world's endpoint (default: the file's)")
        ctl.add_argument("--run", help="the run id (default: the file's, or the one run served)")
        ctl.add_argument("--timeout", type=float, default=5.0, help="bound on the acknowledgement wait, s")
        ctl.set_defaults(func=cmd_ctl)
