"""A progress bar for the recording tools on a terminal (``swarm plot``, ``swarm export``), else nothing."""

from __future__ import annotations

import sys
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

__all__ = ["LONG_TICKS", "NoProgress", "progress"]

#: A recording with at least this many world/state ticks counts as long (progress bar on a tty).
LONG_TICKS = 2000


class NoProgress:
    """What :func:`progress` yields when it shows nothing."""

    def advance(self, n: float = 1.0) -> None:
        pass

    def describe(self, text: str) -> None:
        pass


@contextmanager
def progress(total: float, description: str, *, enabled: bool = True) -> Iterator[Any]:
    """A rich progress bar on stderr, only if ``enabled`` and stderr is a terminal; else a no-op.

    Yields an object with ``advance(n=1)`` and ``describe(text)``.
    """
    if not (enabled and sys.stderr.isatty()):
        yield NoProgress()
        return
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    bar = Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        TextColumn("{task.percentage:>3.0f}%"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        console=Console(stderr=True),
        transient=True,
    )

    class _Bar:
        def __init__(self) -> None:
            self.task = bar.add_task(description, total=total)

        def advance(self, n: float = 1.0) -> None:
            bar.advance(self.task, n)

        def describe(self, text: str) -> None:
            bar.update(self.task, description=text)

    with bar:
        yield _Bar()
