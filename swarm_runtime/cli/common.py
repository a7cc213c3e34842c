"""What every verb family of the command line shares: exit codes, error lines, the run summary, the
``--set`` argument and the lazy call into the library."""

from __future__ import annotations

import argparse
import importlib
import json
import sys
from pathlib import Path
from typing import Any

from swarm_runtime.errors import SwarmError
from swarm_runtime.scenario.overrides import add_set_argument

__all__ = [
    "EXIT_FAIL",
    "EXIT_LOSSY",
    "EXIT_OK",
    "EXIT_USAGE",
    "add_set_argument",
    "console",
    "err",
    "lazy",
    "overrides_row",
    "positive_int",
    "print_metrics",
    "stopped_and_metrics",
]

EXIT_OK, EXIT_FAIL, EXIT_USAGE, EXIT_LOSSY = 0, 1, 2, 3


def err(msg: str) -> None:
    """One ``swarm: ...`` line on stderr."""
    print(f"swarm: {msg}", file=sys.stderr)


def console(stderr: bool = True):
    """A rich console (no syntax highlighting), on stderr by default."""
    from rich.console import Console

    return Console(stderr=stderr, highlight=False)


def positive_int(text: str) -> int:
    """argparse type: an integer >= 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def overrides_row(args: argparse.Namespace) -> dict[str, str]:
    """The summary's ``overrides`` header row, or nothing without ``--set``."""
    from swarm_runtime.scenario.overrides import settings_label

    settings = getattr(args, "settings", None) or []
    return {"overrides": settings_label(settings)} if settings else {}


def print_metrics(
    metrics,
    as_json: bool,
    extra: dict[str, Any] | None = None,
    skip: tuple[str, ...] = (),
    header: dict[str, Any] | None = None,
) -> None:
    """The run summary: one JSON object, or a table (without the rows labelled in ``skip``).

    ``header`` rows come first (the ``overrides`` of ``--set``), ``extra`` rows last.
    """
    from swarm_runtime.bag.metrics import summary_rows

    if as_json:
        out = metrics.to_dict()
        out.update(header or {})
        out.update(extra or {})
        print(json.dumps(out, sort_keys=True))
        return
    from rich.table import Table

    table = Table(show_header=False, box=None, pad_edge=False)
    table.add_column(style="bold")
    table.add_column()
    for label, value in (header or {}).items():
        table.add_row(label, str(value))
    for label, value in summary_rows(metrics):
        if label not in skip:
            table.add_row(label, value)
    for label, value in (extra or {}).items():
        table.add_row(label, str(value))
    console(stderr=False).print(table)


def stopped_and_metrics(outcome: Any, out: Path, what_stopped: str) -> Any:
    """Say why a run or flight stopped (with the failed child's last stderr lines), then the recording's
    metrics; ``None`` (after saying why) if there is no recording or it cannot be read."""
    from swarm_runtime.bag.metrics import compute
    from swarm_runtime.bag.recording import Recording

    if not outcome.ok:
        what = f"{outcome.failed_child} failed: " if outcome.failed_child else ""
        err(f"{what_stopped} stopped: {what}{outcome.reason}")
        if outcome.failed_tail:
            print(
                f"--- last lines of {outcome.failed_child}'s stderr ---\n{outcome.failed_tail}",
                file=sys.stderr,
            )
    if not out.exists():
        err(f"no recording was written at {out}")
        return None
    try:
        return compute(Recording.open(out))
    except (SwarmError, ValueError) as exc:
        err(f"cannot read the recording {out}: {exc}")
        return None


def lazy(module: str, func: str, args: argparse.Namespace) -> int:
    """Call ``swarm_runtime.<module>.<func>(args)``, importing the module only now."""
    return getattr(importlib.import_module(f"swarm_runtime.{module}"), func)(args)
