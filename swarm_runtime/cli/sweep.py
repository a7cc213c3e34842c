"""``swarm sweep``: registered here, run by :mod:`swarm_runtime.sweep.cli` (its arguments and its verb)."""

from __future__ import annotations

import argparse

from .common import add_set_argument, lazy

__all__ = ["add_parsers"]


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Register ``swarm sweep`` (with ``--set``, applied to every run)."""
    from swarm_runtime.sweep.cli import add_arguments as add_sweep_arguments

    sw = sub.add_parser("sweep", help="many randomized lockstep runs, one table (results.csv) and plots")
    add_sweep_arguments(sw)
    add_set_argument(sw, "every run's scenario (after its variant and level)")
    sw.set_defaults(func=lambda a: lazy("sweep.cli", "cmd_sweep", a))
