"""The world server's command line (``python -m world_server``, ``swarm world``): the scenario and its
overrides, the run id, the router session, then :meth:`WorldServer.serve`."""

from __future__ import annotations

import argparse
import logging
import signal
import time

from swarm_runtime.dynamics import PlantError
from swarm_runtime.errors import RecordingError, ScenarioError, SwarmError, TransportError
from swarm_runtime.hardware.base import HardwareError
from swarm_runtime.process import install_signal_handlers, setup_logging
from swarm_runtime.scenario import apply_settings, load_scenario, with_overrides
from swarm_runtime.scenario.overrides import add_set_argument
from swarm_runtime.wire import credentials, keys, transport

from .plant import HardwarePlant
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
    add_set_argument(p)
    p.add_argument("--credentials", help="run credentials file (from `swarm credentials`); none: open router")
    p.add_argument("--start-timeout", type=float, default=60.0, help="bound on the wait for agents, s")
    p.add_argument(
        "--hardware",
        metavar="HW",
        help="fly real drones (what `swarm fly` starts): poses and commands from this hardware file; realtime only",
    )
    p.add_argument("--dry-run", action="store_true", help="with --hardware: real poses in, nothing sent")
    return p


def _hardware(args: argparse.Namespace, scenario):
    """The pose source, sink and limits of ``--hardware`` (ScenarioError on a bad file), or None."""
    if not args.hardware:
        if args.dry_run:
            raise ScenarioError("dry-run", "only with --hardware")
        return None
    from swarm_runtime.hardware.config import load_hardware
    from swarm_runtime.hardware.registry import build_sink, build_source

    if scenario.mode != "realtime":
        raise ScenarioError(
            "mode", "a hardware flight is realtime only (real drones do not wait): pass --mode realtime"
        )
    hw = load_hardware(args.hardware)
    hw.check_against(scenario)
    source = build_source(hw, scenario)
    sink = build_sink(hw, scenario, source, dry_run=args.dry_run)
    return source, sink, hw.supervisor, bool(args.dry_run)


def _fly_signals(server: WorldServer) -> None:
    """A flight's SIGINT / SIGTERM: the first lands everyone, the second stops the motors, a third ends
    the world at once (the vehicles' own failsafes take over). Before the first tick: end at once."""
    fired = {"n": 0}

    def handler(signum: int, _frame) -> None:
        plant = server.plant
        fired["n"] += 1
        if server.stats.ticks == 0 or fired["n"] > 2 or not isinstance(plant, HardwarePlant):
            raise SystemExit(128 + signum)
        plant.request("stop" if fired["n"] == 1 else "estop", f"operator ({signal.Signals(signum).name})")

    signal.signal(signal.SIGTERM, handler)
    signal.signal(signal.SIGINT, handler)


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
        scenario = with_overrides(
            apply_settings(load_scenario(args.scenario), args.settings),
            duration=args.duration,
            mode=args.mode,
            cbf_enabled=False if args.no_cbf else None,
            seed=args.seed,
        )
    except ScenarioError as exc:
        log.error("bad scenario: %s", exc)
        return EXIT_USAGE
    try:
        hardware = _hardware(args, scenario)
    except (ScenarioError, HardwareError) as exc:
        log.error("bad hardware: %s", exc)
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
        lowlatency = transport.lowlatency_fits(len(scenario.drones), hardware=hardware is not None)
        config = transport.router_config(args.listen, creds, lowlatency=lowlatency)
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
            hardware=hardware,
        )
        if hardware is not None:
            _fly_signals(server)
        return server.serve()
    except RecordingError as exc:
        log.error("%s", exc)
        return EXIT_USAGE
    except PlantError as exc:  # the scenario's [plant] cannot be built here (e.g. its extra is missing)
        log.error("plant.kind: %s", exc)
        return EXIT_USAGE
    except TransportError as exc:
        log.error("%s", exc)
        return EXIT_ERROR
    finally:
        session.close()
