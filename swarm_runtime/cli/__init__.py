"""``swarm``: the command line. Thin: each verb parses, calls the library, prints, returns an exit code.

One verb family a module: :mod:`.run` (``swarm run``), :mod:`.hardware` (``fly``, ``hardware``, ``stop``,
``estop``), :mod:`.parts` (``world``, ``agent``, ``record``, ``view`` started by hand, ``credentials``,
``list``), :mod:`.recordings` (``info``, ``replay``, ``verify``, ``plot``, ``export``, ``recover``) and
:mod:`.sweep`; :mod:`.common` holds what they share. :func:`build_parser` has no side effects (the
documentation's command-line reference is generated from it).

Exit codes: 0 success; 1 failure of the run or the check; 2 bad input (scenario, file, arguments, a bad
``--set``); 3 lossy recovery (``swarm recover``); 130 interrupted.
"""

from __future__ import annotations

import argparse
import logging
import sys

from swarm_runtime.errors import SwarmError

from . import hardware, parts, recordings, run, sweep
from .common import EXIT_FAIL, EXIT_LOSSY, EXIT_OK, EXIT_USAGE, err, print_metrics

__all__ = ["EXIT_FAIL", "EXIT_LOSSY", "EXIT_OK", "EXIT_USAGE", "build_parser", "main", "print_metrics"]


def build_parser() -> argparse.ArgumentParser:
    """The ``swarm`` parser with every verb (the forwarded ones have their own: see
    :func:`swarm_runtime.cli.parts.passthrough_parser`).

    Returns
    -------
    argparse.ArgumentParser
    """
    p = argparse.ArgumentParser(
        prog="swarm", description="FOV-CBF drone swarm runtime over Zenoh, recorded to MCAP."
    )
    p.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = p.add_subparsers(dest="verb", required=True, metavar="VERB")
    for family in (run, parts, hardware, recordings, sweep):
        family.add_parsers(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    """Run ``swarm ARGV``; return the exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    # world/agent/record/view forward their arguments to the process's own parser.
    if argv and argv[0] in parts.PASSTHROUGH:
        return parts.run_passthrough(argv[0], argv[1:])
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.WARNING, stream=sys.stderr)
    try:
        return args.func(args)
    except KeyboardInterrupt:
        return 130
    except SwarmError as exc:
        err(str(exc))
        return EXIT_FAIL
