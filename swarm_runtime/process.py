"""What every swarm process shares: logging, signals, rejected-payload accounting, status lines."""

from __future__ import annotations

import json
import logging
import signal
import sys
import threading
import time
from collections import Counter
from typing import Any

from swarm_runtime.errors import ScenarioError, SwarmError

STATUS_PREFIX = "@swarm "


def setup_logging(name: str, level: str | int = "INFO") -> logging.Logger:
    """Log to stderr as ``<time> <name> <level> <message>``; stdout is kept for status lines."""
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(
        logging.Formatter("%(asctime)s.%(msecs)03d %(name)s %(levelname)s %(message)s", "%H:%M:%S")
    )
    root = logging.getLogger()
    root.handlers[:] = [handler]
    root.setLevel(level)
    return logging.getLogger(name)


def install_signal_handlers(stop: threading.Event | None = None) -> None:
    """SIGTERM and SIGINT raise SystemExit in the main thread (so ``with`` blocks close Zenoh and files).

    A second signal while shutting down is ignored: cleanup must finish for the recording to be whole.
    """
    fired = {"n": 0}

    def handler(signum: int, _frame: Any) -> None:
        fired["n"] += 1
        if stop is not None:
            stop.set()
        if fired["n"] == 1:
            raise SystemExit(128 + signum)

    signal.signal(signal.SIGTERM, handler)
    signal.signal(signal.SIGINT, handler)


def client_exit_code(log: logging.Logger, exc: SwarmError) -> int:
    """Log the error that ends a client process (agent, recorder, viewer) and return its exit code: 2 when
    the run's config is not a valid scenario (bad input), 1 otherwise."""
    if isinstance(exc, ScenarioError):
        log.error("the run's config is not a valid scenario: %s", exc)
        return 2
    log.error("%s", exc)
    return 1


def emit_status(event: str, **fields: Any) -> None:
    """Write one machine-readable status line to stdout (read by ``swarm run``)."""
    sys.stdout.write(STATUS_PREFIX + json.dumps({"event": event, **fields}, separators=(",", ":")) + "\n")
    sys.stdout.flush()


def parse_status(line: str) -> dict[str, Any] | None:
    """The status map of a line written by :func:`emit_status`, or None for any other line."""
    if not line.startswith(STATUS_PREFIX):
        return None
    try:
        obj = json.loads(line[len(STATUS_PREFIX) :])
    except ValueError:
        return None
    return obj if isinstance(obj, dict) else None


class RejectLog:
    """Counts rejected payloads per key and logs the first reason per key, then at most every ``every_s``.

    A flood of garbage on one key costs one log line per interval, not one per sample.
    """

    def __init__(self, logger: logging.Logger, every_s: float = 10.0) -> None:
        self.logger = logger
        self.every_s = every_s
        self.counts: Counter[str] = Counter()
        self._last: dict[str, float] = {}
        self._lock = threading.Lock()

    def reject(self, key: str, reason: object) -> None:
        """Count one rejected sample on ``key``; log it when due."""
        now = time.monotonic()
        with self._lock:
            self.counts[key] += 1
            n = self.counts[key]
            last = self._last.get(key)
            due = last is None or now - last >= self.every_s
            if due:
                self._last[key] = now
        if due:
            more = f" ({n} rejected on this key so far)" if n > 1 else ""
            self.logger.warning("dropped a sample on %s: %s%s", key, reason, more)

    @property
    def total(self) -> int:
        """All rejected samples so far."""
        with self._lock:
            return sum(self.counts.values())
