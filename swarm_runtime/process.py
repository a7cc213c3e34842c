"""What every swarm process shares: logging, signals, rejected-payload accounting, status lines."""

from __future__ import annotations

import contextlib
import json
import logging
import signal
import sys
import threading
import time
from collections import Counter
from collections.abc import Iterator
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


#: Critical sections open on the main thread, and a stop signal that arrived inside one.
_deferred: dict[str, Any] = {"depth": 0, "pending": None}


@contextlib.contextmanager
def stop_signals_deferred() -> Iterator[None]:
    """Hold back the SystemExit of :func:`install_signal_handlers`' SIGINT / SIGTERM handler until the
    block ends (main thread).

    The handler raises wherever the main thread is; inside the world's recording queue write, between taking
    a sample off the queue and writing it, that sample was lost (an interrupted run's recording missed one
    command so). A signal inside the block is raised as SystemExit as soon as the block is left.
    """
    _deferred["depth"] += 1
    try:
        yield
    finally:
        _deferred["depth"] -= 1
        signum = _deferred["pending"]
        if _deferred["depth"] == 0 and signum is not None:
            _deferred["pending"] = None
            raise SystemExit(128 + signum)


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
            if _deferred["depth"]:
                _deferred["pending"] = signum  # raised when the critical section ends
                return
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
