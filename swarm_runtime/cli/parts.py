"""The run's parts started by hand (``swarm world``, ``swarm agent``, ``swarm record``, ``swarm view``, each
forwarding its arguments to the process's own parser), ``swarm credentials`` for a run over hosts, and
``swarm list``."""

from __future__ import annotations

import argparse
import importlib
import json
from pathlib import Path

from swarm_runtime.errors import ScenarioError

from .common import EXIT_OK, EXIT_USAGE, console, err

__all__ = [
    "PASSTHROUGH",
    "add_parsers",
    "cmd_credentials",
    "cmd_list",
    "passthrough_parser",
    "run_passthrough",
]

#: verb -> (module whose ``main(argv)`` and ``build_parser()`` it forwards to, one-line help).
PASSTHROUGH: dict[str, tuple[str, str]] = {
    "world": ("world_server.main", "run the world server (router) by hand; see `swarm world -h`"),
    "agent": ("drone_agent.agent", "run one drone agent by hand; see `swarm agent -h`"),
    "record": ("swarm_runtime.bag.recorder", "record a run to MCAP by hand; see `swarm record -h`"),
    "view": (
        "swarm_runtime.bag.viewer",
        "serve a run live to Foxglove (WebSocket, read-only); see `swarm view -h`",
    ),
}


def run_passthrough(verb: str, argv: list[str]) -> int:
    """Run ``swarm VERB ARGV`` through the process's own ``main``."""
    return importlib.import_module(PASSTHROUGH[verb][0]).main(argv)


def passthrough_parser(verb: str) -> argparse.ArgumentParser:
    """The process's own parser of a forwarded verb (for ``-h`` and the generated reference)."""
    return importlib.import_module(PASSTHROUGH[verb][0]).build_parser()


def cmd_list(args: argparse.Namespace) -> int:
    """``swarm list``: the built-in scenarios."""
    from rich.table import Table

    from swarm_runtime.scenario import builtin_summary

    rows = builtin_summary()
    if args.json:
        print(json.dumps([{"name": n, "drones": k, "task": t, "description": d} for n, k, t, d in rows]))
        return EXIT_OK
    table = Table("scenario", "drones", "task", "description", box=None)
    for name, n, task, desc in rows:
        table.add_row(name, str(n), task, desc)
    console(stderr=False).print(table)
    return EXIT_OK


def cmd_credentials(args: argparse.Namespace) -> int:
    """``swarm credentials``: one file per host of a run spread over hosts, mode 0600."""
    from swarm_runtime.scenario import load_scenario
    from swarm_runtime.wire import credentials, keys

    try:
        scenario = load_scenario(args.scenario)
        run = keys.check_run_id(args.run)
    except (ScenarioError, ValueError) as exc:
        err(str(exc))
        return EXIT_USAGE
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    creds = credentials.RunCredentials.generate(run, scenario.drone_ids)
    creds.to_file(out / "run.json")
    for i in scenario.drone_ids:
        credentials.write_private(out / f"drone-{i}.json", json.dumps(creds.for_drone(i), indent=2) + "\n")
    credentials.write_private(
        out / "recorder.json", json.dumps({"run": run, **creds.recorder.to_dict()}, indent=2) + "\n"
    )
    if creds.viewer is not None:  # swarm view: read-only
        credentials.write_private(
            out / "viewer.json", json.dumps({"run": run, **creds.viewer.to_dict()}, indent=2) + "\n"
        )
    if creds.operator is not None:  # swarm stop / estop of a hardware flight: world/ctl only
        credentials.write_private(
            out / "operator.json", json.dumps({"run": run, **creds.operator.to_dict()}, indent=2) + "\n"
        )
    print(
        f"wrote {out}/run.json (world: --credentials), recorder.json, viewer.json, operator.json and drone-<id>.json for drones "
        f"{list(scenario.drone_ids)} (each host gets only its own file; all mode 0600)"
    )
    return EXIT_OK


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Register the forwarded verbs, ``swarm credentials`` and ``swarm list``."""
    for name, (_, helptext) in PASSTHROUGH.items():
        q = sub.add_parser(name, help=helptext, add_help=False)
        q.set_defaults(func=lambda a, _name=name: run_passthrough(_name, []), passthrough=True)

    c = sub.add_parser("credentials", help="write per-run credentials for a run spread over hosts")
    c.add_argument("scenario")
    c.add_argument("--run", required=True, help="the run id the world will serve")
    c.add_argument(
        "--out", required=True, help="directory for run.json, recorder.json, viewer.json, drone-<id>.json"
    )
    c.set_defaults(func=cmd_credentials)

    ls = sub.add_parser("list", help="list the built-in scenarios")
    ls.add_argument("--json", action="store_true")
    ls.set_defaults(func=cmd_list)
