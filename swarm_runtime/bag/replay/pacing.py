"""One pass over the messages, each put at its recorded offset divided by the rate: sleeps to absolute
deadlines, no busy wait, no drift."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

from swarm_runtime.bag.recording import RecordedMessage

__all__ = ["MIN_SLEEP", "ReplayStats", "pace"]

#: Deadlines closer than this are not slept for (a sleep costs about as much), s.
MIN_SLEEP = 100e-6


@dataclass
class ReplayStats:
    """What a replay did.

    Attributes
    ----------
    published : int
        Messages put, all passes.
    passes : int
        Complete passes over the file.
    span_ns : int
        Log-time span of one pass (first to last replayed message), ns.
    first_put, last_put : float or None
        ``time.monotonic()`` of the first and last put.
    behind_max_s : float
        Largest lateness of a put against its deadline, s (large at high rates: no time to sleep).
    """

    published: int = 0
    passes: int = 0
    span_ns: int = 0
    first_put: float | None = None
    last_put: float | None = None
    behind_max_s: float = 0.0
    per_key: dict[str, int] = field(default_factory=dict)

    @property
    def publish_s(self) -> float:
        """Wall time from the first put to the last, s."""
        if self.first_put is None or self.last_put is None:
            return 0.0
        return self.last_put - self.first_put

    def to_dict(self, rate: float) -> dict[str, Any]:
        span_s = self.span_ns / 1e9
        pub = self.publish_s
        return {
            "published": self.published,
            "passes": self.passes,
            "keys": len(self.per_key),
            "span_s": round(span_s, 6),
            "publish_s": round(pub, 6),
            "rate": rate,
            "speed": round(self.passes * span_s / pub, 3) if pub > 0 and self.passes else None,
            "behind_max_s": round(self.behind_max_s, 6),
        }


def pace(
    msgs: Iterable[RecordedMessage],
    rate: float,
    put: Callable[[RecordedMessage], None],
    stats: ReplayStats,
    *,
    stop: threading.Event | None = None,
    clock: Callable[[], float] = time.monotonic,
    sleep: Callable[[float], None] = time.sleep,
    on_put: Callable[[int], None] | None = None,
) -> bool:
    """One pass: call ``put`` for each message at its recorded offset divided by ``rate``.

    Deadlines are absolute (``pass start + offset / rate``): a late message is put at once and the ones
    after it are not shifted, so lateness never accumulates.

    Returns
    -------
    bool
        True if the pass completed, False if ``stop`` was set.
    """
    start = None
    base = 0
    last_log = 0
    for n, msg in enumerate(msgs, start=1):
        if stop is not None and stop.is_set():
            return False
        if start is None:
            start = clock()
            base = msg.log_time_ns
        deadline = start + (msg.log_time_ns - base) / 1e9 / rate
        ahead = deadline - clock()
        if ahead > MIN_SLEEP:
            sleep(ahead)
        now = clock()
        put(msg)
        if stats.first_put is None:
            stats.first_put = now
        stats.last_put = now
        stats.behind_max_s = max(stats.behind_max_s, now - deadline)
        stats.published += 1
        stats.per_key[msg.topic] = stats.per_key.get(msg.topic, 0) + 1
        last_log = msg.log_time_ns
        if on_put is not None:
            on_put(n)
    stats.span_ns = max(stats.span_ns, last_log - base)
    stats.passes += 1
    return True
