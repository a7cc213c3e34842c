"""``swarm replay FILE``: its options, their checks, and the exit codes (the run itself: :mod:`.driver`)."""

from __future__ import annotations

import argparse
import contextlib
import math
import signal
import threading
from collections.abc import Iterator
from typing import Any

from swarm_runtime.bag.recording import Recording
from swarm_runtime.bag.replay.console import err, say
from swarm_runtime.bag.replay.driver import (
    DEFAULT_SETTLE,
    DEFAULT_START_DELAY,
    DEFAULT_WAIT_TIMEOUT,
    EXIT_FAIL,
    EXIT_OK,
    EXIT_USAGE,
    replay,
)
from swarm_runtime.bag.replay.plan import plan_replay
from swarm_runtime.errors import RecordingError, SwarmError, TransportError

__all__ = ["EXIT_FAIL", "EXIT_OK", "EXIT_USAGE", "add_arguments", "build_parser", "cmd_replay", "main"]


@contextlib.contextmanager
def _interrupts(stop: threading.Event) -> Iterator[None]:
    """SIGINT/SIGTERM set ``stop`` and raise KeyboardInterrupt once (later ones only set ``stop``)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    fired = {"n": 0}

    def handler(signum: int, _frame: Any) -> None:
        fired["n"] += 1
        stop.set()
        if fired["n"] == 1:
            raise KeyboardInterrupt

    old = {sig: signal.signal(sig, handler) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for sig, h in old.items():
            signal.signal(sig, h)


def cmd_replay(args: argparse.Namespace) -> int:
    """``swarm replay FILE``: 0 done, 1 a runtime failure, 2 bad input, 130 interrupted."""
    path = str(args.file)
    rate = float(args.rate)
    if not (rate > 0 and math.isfinite(rate)):
        err(f"--rate must be a finite number > 0, got {args.rate!r}")
        return EXIT_USAGE
    for name in ("start_delay", "wait_timeout", "settle"):
        value = getattr(args, name, None)
        if value is not None and not (float(value) >= 0 and math.isfinite(float(value))):
            err(f"--{name.replace('_', '-')} must be a finite number >= 0, got {value!r}")
            return EXIT_USAGE
    if bool(args.connect) == bool(args.listen):
        err(
            "replay: give exactly one of --connect ENDPOINT (a router to publish to) or --listen ENDPOINT (serve one)"
        )
        return EXIT_USAGE
    try:
        rec = Recording.open(path)
        plan = plan_replay(rec, args.topics)
    except RecordingError as exc:
        err(str(exc) if path in str(exc) else f"{path}: {exc}")
        return EXIT_USAGE
    if rec.truncated:
        say(f"warning: {path} is truncated: replaying its readable part")
    stop = threading.Event()
    try:
        with _interrupts(stop):
            return replay(args, plan, rec, stop)
    except KeyboardInterrupt:
        return 130
    except TransportError as exc:
        err(str(exc))
        return EXIT_FAIL
    except SwarmError as exc:
        err(f"replay failed: {exc}")
        return EXIT_FAIL


def add_arguments(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Add every ``swarm replay`` option to ``p`` (for ``cli.py`` to adopt the full set)."""
    p.add_argument("file", help="the recording (MCAP)")
    p.add_argument(
        "--rate",
        type=float,
        default=1.0,
        help="speed factor (10 = ten times faster; 1000: as fast as possible)",
    )
    p.add_argument("--connect", help="router endpoint to publish to")
    p.add_argument("--listen", help="serve as the run's router at this endpoint instead")
    p.add_argument("--topics", nargs="+", metavar="PATTERN", help="only keys matching these glob patterns")
    p.add_argument("--loop", action="store_true", help="start over at the end, until Ctrl-C")
    p.add_argument("--credentials", help="credentials file (default: $SWARM_ZENOH_USER/PASSWORD)")
    p.add_argument(
        "--start-delay",
        type=float,
        default=DEFAULT_START_DELAY,
        help=f"seconds to wait after subscribers matched, before the first message (default {DEFAULT_START_DELAY:g})",
    )
    p.add_argument(
        "--wait-timeout",
        type=float,
        default=DEFAULT_WAIT_TIMEOUT,
        help=f"bound on the wait for subscribers / tokens, s (default {DEFAULT_WAIT_TIMEOUT:g})",
    )
    p.add_argument(
        "--wait-agents",
        action="store_true",
        help="first wait for the agents (liveliness) of every drone whose detections are replayed",
    )
    p.add_argument("--wait-recorder", action="store_true", help="first wait for a recorder (liveliness)")
    p.add_argument(
        "--lockstep",
        action="store_true",
        help="re-driving agents: send a drone its next detections only once it answered the last ones",
    )
    p.add_argument(
        "--answer-timeout",
        type=float,
        default=2.0,
        help="with --lockstep: how long to wait for a drone's answer before going on, s (default 2)",
    )
    p.add_argument(
        "--settle",
        type=float,
        default=DEFAULT_SETTLE,
        help=f"at the end, wait until the run is quiet this long before withdrawing the world (default {DEFAULT_SETTLE:g})",
    )
    return p


def build_parser() -> argparse.ArgumentParser:
    return add_arguments(
        argparse.ArgumentParser(prog="swarm replay", description="Publish a recording back onto Zenoh.")
    )


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``python -m swarm_runtime.bag.replay`` (every option, including those ``swarm replay`` may lack)."""
    return cmd_replay(build_parser().parse_args(argv))
