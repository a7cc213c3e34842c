"""What the replay writes on stderr: one-line messages and, on a terminal, a progress bar."""

from __future__ import annotations

import sys
import time

__all__ = ["ProgressBar", "err", "say"]


def say(msg: str) -> None:
    """A note of the replay (``swarm replay: ...``)."""
    print(f"swarm replay: {msg}", file=sys.stderr, flush=True)


def err(msg: str) -> None:
    """An error, as every swarm verb reports one (``swarm: ...``)."""
    print(f"swarm: {msg}", file=sys.stderr, flush=True)


class ProgressBar:
    """A rich progress bar on stderr, only when stderr is a terminal."""

    def __init__(self, total: int, label: str) -> None:
        self.progress = None
        self.task = None
        self.total = total
        self._next = 0.0
        if sys.stderr.isatty():
            from rich.console import Console
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

            self.progress = Progress(
                TextColumn("[bold]{task.description}"),
                BarColumn(),
                MofNCompleteColumn(),
                TextColumn("{task.fields[extra]}"),
                TimeElapsedColumn(),
                console=Console(stderr=True, highlight=False),
                transient=True,
            )
            self.task = self.progress.add_task(label, total=total, extra="")
            self.progress.start()

    def update(self, done: int, extra: str = "", force: bool = False) -> None:
        if self.progress is None:
            return
        now = time.monotonic()
        if force or now >= self._next:
            self._next = now + 0.1
            self.progress.update(self.task, completed=done, extra=extra)

    def close(self) -> None:
        if self.progress is not None:
            self.progress.stop()
            self.progress = None
