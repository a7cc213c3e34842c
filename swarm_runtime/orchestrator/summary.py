"""How ``swarm run`` ended: :class:`RunOutcome`, :class:`RunError`, and the viewer's closing line."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from swarm_runtime.errors import SwarmError


@dataclass
class RunOutcome:
    """How ``swarm run`` ended."""

    ok: bool
    out: Path
    reason: str
    wall_time: float
    failed_child: str | None = None
    failed_tail: str = ""
    world_done: dict = field(default_factory=dict)


class RunError(SwarmError):
    """A child failed to start or died (``args[1]``, when present, is the :class:`Child`)."""


def viewer_summary(events: list[dict]) -> str | None:
    """The viewer's counts from its last ``closed`` status line, or ``None`` when it sent none."""
    closed = [e for e in events if e.get("event") == "closed"]
    if not closed:
        return None
    c = closed[-1]
    return (
        f"swarm view: received {c.get('received')} samples, published {c.get('published')} "
        f"({c.get('scenes')} scenes), superseded {c.get('superseded')}, dropped {c.get('dropped_queue')}; "
        f"{c.get('cpu_s')} s of CPU"
    )
