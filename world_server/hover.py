"""Why a drone hovers in a realtime tick: the whole machine stalled, or its agent was slow.

In ``realtime`` a drone hovers when its newest command answers detections older than ``stale_after``.
That has two causes, told apart here from the world's own clock alone:

* **a stall**: the world itself was late by more than ``stale_after``. At the end of tick k's period
  (``now``), the newest tick whose detections went out at least one period ``dt`` before ``now`` went out
  more than ``stale_after`` ago: even an agent that answers every tick within one period would hover. The
  world (and with it the machine: the world is the process that runs on time when anything does) did not
  run for that long. Every drone that hovers at such a tick hovers for the stall.
* **a slow agent**: otherwise. The world gave the agent a tick recent enough, a full period before, and
  its answer had not come.

Pure (no Zenoh): the world's tick loop calls :func:`world_stalled` each realtime tick.
"""

from __future__ import annotations

from collections.abc import Sequence

__all__ = ["world_stalled"]


def world_stalled(now: float, tick_sent: Sequence[float], tick: int, dt: float, stale_after: float) -> bool:
    """Whether the world itself was late by more than ``stale_after`` when it took tick ``tick``'s commands.

    Parameters
    ----------
    now : float
        When the world took the commands (``time.monotonic()``, s).
    tick_sent : sequence of float
        When each tick's detections went out (index = tick; increasing), s.
    tick : int
        The tick being applied (``tick_sent[tick]`` is known).
    dt : float
        The period, s (the time an agent is given to answer).
    stale_after : float
        A command older than this is replaced by hover, s.

    Returns
    -------
    bool
        True when the newest tick sent at least ``dt`` before ``now`` was sent more than ``stale_after``
        before it (no agent answering within one period could have flown); False otherwise, and at the
        start, when no tick is a period old yet.
    """
    j = tick
    while j >= 0 and tick_sent[j] > now - dt:  # at most a few steps: ticks go out every dt or faster
        j -= 1
    return j >= 0 and now - tick_sent[j] > stale_after
