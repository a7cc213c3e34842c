"""The one progress bar of every verb (``swarm run``, ``sweep``, ``plot``, ``export``, ``verify``,
``replay``): a transient rich bar on stderr when stderr is a terminal, otherwise nothing.

Every bar has the same columns in the same order, each verb picking the ones it shows::

    description  bar  [count: "12%" or "12/100"]  [fields...]  elapsed  [remaining]
"""

from __future__ import annotations

import sys
import time
from typing import Any, Literal

__all__ = ["LONG_TICKS", "ProgressBar", "on_terminal", "recording_bar"]

#: A recording with at least this many world/state ticks counts as long (``swarm plot`` and ``swarm
#: export`` show a bar on a terminal only then).
LONG_TICKS = 2000


def on_terminal() -> bool:
    """Whether stderr is a terminal (where a bar is drawn)."""
    return sys.stderr.isatty()


class ProgressBar:
    """A transient progress bar on stderr, started at once; a no-op when it is not shown.

    Parameters
    ----------
    description : str
        The bold label on the left.
    total : float or None
        The task's size (``None``: not known yet; :meth:`update` may set it).
    count : {"percent", "of"}, optional
        A count column: ``12%`` or ``12/100``.
    fields : tuple of str
        Extra text columns, in order, set by keyword in :meth:`update` (empty at the start).
    remaining : bool
        Show the time remaining after the time elapsed.
    enabled : bool
        ``False``: show nothing whatever stderr is.
    every : float
        Redraw at most this often, s (:meth:`update` with ``force`` draws anyway).
    console : rich.console.Console, optional
        Draw there instead (and even if stderr is no terminal); the default is stderr, no highlighting.
    """

    def __init__(
        self,
        description: str,
        total: float | None,
        *,
        count: Literal["percent", "of"] | None = None,
        fields: tuple[str, ...] = (),
        remaining: bool = False,
        enabled: bool = True,
        every: float = 0.0,
        console: Any = None,
    ) -> None:
        self.every = every
        self._next = 0.0
        self._bar: Any = None
        self._task: Any = None
        if not enabled or (console is None and not on_terminal()):
            return
        from rich.console import Console
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            ProgressColumn,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )

        columns: list[ProgressColumn] = [TextColumn("[bold]{task.description}"), BarColumn()]
        if count == "percent":
            columns.append(TextColumn("{task.percentage:>3.0f}%"))
        elif count == "of":
            columns.append(MofNCompleteColumn())
        columns += [TextColumn(f"{{task.fields[{name}]}}") for name in fields]
        columns.append(TimeElapsedColumn())
        if remaining:
            columns.append(TimeRemainingColumn())
        console = console if console is not None else Console(stderr=True, highlight=False)
        self._bar = Progress(*columns, console=console, transient=True)
        self._task = self._bar.add_task(description, total=total, **dict.fromkeys(fields, ""))
        self._bar.start()

    @property
    def shown(self) -> bool:
        """Whether the bar is drawn (and not closed)."""
        return self._bar is not None

    def update(
        self,
        completed: float | None = None,
        *,
        total: float | None = None,
        force: bool = False,
        **fields: str,
    ) -> None:
        """Set how much is done (and the total, and the text of ``fields``); throttled by ``every``."""
        if self._bar is None:
            return
        if self.every > 0 and not force:
            now = time.monotonic()
            if now < self._next:
                return
            self._next = now + self.every
        changes: dict[str, Any] = dict(fields)
        if completed is not None:
            changes["completed"] = completed
        if total is not None:
            changes["total"] = total
        self._bar.update(self._task, **changes)

    def advance(self, n: float = 1.0) -> None:
        """``n`` more done."""
        if self._bar is not None:
            self._bar.advance(self._task, n)

    def describe(self, text: str) -> None:
        """A new label."""
        if self._bar is not None:
            self._bar.update(self._task, description=text)

    def close(self) -> None:
        """Stop drawing (the bar is transient: it leaves nothing on the terminal). Idempotent."""
        if self._bar is not None:
            self._bar.stop()
            self._bar = None

    def __enter__(self) -> ProgressBar:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()


def recording_bar(total: float, description: str, *, enabled: bool = True) -> ProgressBar:
    """The bar of the tools over a recording (``swarm plot``, ``swarm export``): percent, elapsed,
    remaining."""
    return ProgressBar(description, total, count="percent", remaining=True, enabled=enabled)
