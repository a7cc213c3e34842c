"""What the replay writes on stderr: one-line messages and, on a terminal, a progress bar."""

from __future__ import annotations

import sys

from swarm_runtime.progress import ProgressBar

__all__ = ["err", "progress_bar", "say"]


def say(msg: str) -> None:
    """A note of the replay (``swarm replay: ...``)."""
    print(f"swarm replay: {msg}", file=sys.stderr, flush=True)


def err(msg: str) -> None:
    """An error, as every swarm verb reports one (``swarm: ...``)."""
    print(f"swarm: {msg}", file=sys.stderr, flush=True)


def progress_bar(total: int, label: str) -> ProgressBar:
    """The replay's bar: messages put of ``total``, the pass, redrawn at most every 0.1 s."""
    return ProgressBar(label, total, count="of", fields=("extra",), every=0.1)
