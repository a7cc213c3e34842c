"""The world server's command line (``python -m world_server``, ``swarm world``): the scenario and its
overrides, the run id, the router session, then :meth:`WorldServer.serve`."""

from __future__ import annotations

import argparse
import logging
import time

from swarm_runtime.errors import RecordingError, ScenarioError, SwarmError, TransportError
from swarm_runtime.process import install_signal_handlers, setup_logging
from swarm_runtime.scenario import load_scenario
from swarm_runtime.wire import credentials, keys, transport

from .server import EXIT_ERROR, EXIT_USAGE, WorldServer

log = logging.getLogger("world")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="swarm world", description="Run the world server (the run's router).")
    p.add_argument("scenario", help="built-in scenario name or TOML file")
    p.add_argument("--listen", required=True, help="Zenoh endpoint to listen on, e.g. tcp/0.0.0.0:7447")
    p.add_argument("--run", help="run id (default: <scenario>-<time>)")
    p.add_argument("--wait-recorder", action="store_true", help="wait for a recorder before tick 0")
    p.add_argument("--record", metavar="FILE", help="write the run to this MCAP file (the world records)")
    p.add_argument("--duration", type=float, help="override the scenario's duration, s")
    p.add_argument("--mode", choices=("lockstep", "realtime"), help="override the clock mode")
    p.add_argument("--no-cbf", action="store_true", help="run the task controllers without the CBF")
    p.add_argument("--seed", type=int, help="override the seed")
    p.add_argument("--credentials", help="run credentials file (from `swarm credentials`); none: open router")
    p.add_argument("--start-timeout", type=float, default=60.0, help="bound on the wait for agents, s")
    return p


def default_run_id(name: str) -> str:
    """``<name>-<YYYYmmdd-HHMMSS>``, a valid run id."""
    safe = "".join(ch if ch.isalnum() or ch in "-_" else "-" for ch in name)
    return f"{safe}-{time.strftime('%Y%m%d-%H%M%S')}"


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``python -m world_server`` and ``swarm world``."""
    args = build_parser().parse_args(argv)
    setup_logging("world")
    install_signal_handlers()
    try:
        scenario = load_scenario(args.scenario).with_overrides(
            duration=args.duration, mode=args.mode, cbf_enabled=False if args.no_cbf else None, seed=args.seed
        )
    except ScenarioError as exc:
        log.error("bad scenario: %s", exc)
        return EXIT_USAGE
    creds = None
    try:
        if args.credentials:
            creds = credentials.RunCredentials.from_file(args.credentials)
            run = creds.run
            if args.run and args.run != run:
                log.error("--run %s does not match the credentials' run %s", args.run, run)
                return EXIT_USAGE
        else:
            run = keys.check_run_id(args.run) if args.run else default_run_id(scenario.name)
            log.warning(
                "no --credentials: the router is OPEN, anyone who reaches %s can steer any drone", args.listen
            )
        config = transport.router_config(args.listen, creds)
        session = transport.open_session(config, what="world")
    except (SwarmError, ValueError, OSError) as exc:
        log.error("%s", exc)
        return EXIT_USAGE if isinstance(exc, ValueError) else EXIT_ERROR
    try:
        log.info(
            "run %s: %s, %d drones, %s, %d ticks",
            run,
            scenario.name,
            len(scenario.drones),
            scenario.mode,
            scenario.ticks,
        )
        server = WorldServer(
            scenario,
            run,
            session,
            wait_recorder=args.wait_recorder,
            start_timeout=args.start_timeout,
            record=args.record,
        )
        return server.serve()
    except RecordingError as exc:
        log.error("%s", exc)
        return EXIT_USAGE
    except TransportError as exc:
        log.error("%s", exc)
        return EXIT_ERROR
    finally:
        session.close()
