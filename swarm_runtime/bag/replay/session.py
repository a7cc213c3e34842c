"""The replay on Zenoh: its session (a client of a router, or the run's router itself), and the waits for
the run's other processes (subscribers matching, liveliness tokens, quiet traffic)."""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from swarm_runtime.bag.replay.console import say
from swarm_runtime.errors import TransportError

__all__ = ["LastSample", "Tokens", "open_session", "wait_for", "wait_matching", "wait_tokens"]


def wait_for(
    cond: threading.Condition, done: Callable[[], bool], timeout: float, stop: threading.Event, poll: float
) -> bool:
    """With ``cond`` held, wait until ``done()`` or ``stop`` is set (True), or ``timeout`` s pass (False).

    ``poll`` bounds each wait on ``cond``, so a ``stop`` set without a notify is seen.
    """
    deadline = time.monotonic() + timeout
    while not done() and not stop.is_set():
        left = deadline - time.monotonic()
        if left <= 0:
            return False
        cond.wait(min(left, poll))
    return True


class LastSample:
    """Time of the last sample seen from elsewhere on the run (agents answering, ...)."""

    def __init__(self) -> None:
        self.last = time.monotonic()

    def on_sample(self, _sample: Any) -> None:
        self.last = time.monotonic()


class Tokens:
    """Liveliness tokens present under a key expression (followed with history)."""

    def __init__(self) -> None:
        self.present: set[str] = set()
        self.cond = threading.Condition()

    def on_sample(self, sample: Any) -> None:
        import zenoh

        key = str(sample.key_expr)
        with self.cond:
            if sample.kind == zenoh.SampleKind.PUT:
                self.present.add(key)
            else:
                self.present.discard(key)
            self.cond.notify_all()


def _load_client_credentials(path: str | None):
    from swarm_runtime.wire import discovery
    from swarm_runtime.wire.credentials import Credentials

    if path:
        try:
            data = json.loads(Path(path).read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise TransportError(f"credentials file {path}: {exc}") from exc
        if isinstance(data, dict) and "world" in data and "user" not in data:
            # A run credentials file: the replay stands in for the world.
            try:
                return Credentials.from_dict(data["world"])
            except (ValueError, TypeError) as exc:
                raise TransportError(f"credentials file {path}: {exc}") from exc
    return discovery.load_credentials(path)


def open_session(
    run: str, *, connect: str | None, listen: str | None, credentials: str | None, timeout: float
):
    """The replay's session: a client of ``connect``, or the run's router at ``listen`` (open, or with
    ``credentials`` a run credentials file, as ``swarm world``).

    Raises
    ------
    TransportError
        Unreadable credentials, credentials of another run, or no session.
    """
    from swarm_runtime.wire import discovery, transport
    from swarm_runtime.wire.credentials import RunCredentials

    if listen:
        run_creds = None
        if credentials:
            run_creds = RunCredentials.from_file(credentials)
            if run_creds.run != run:
                raise TransportError(
                    f"credentials file {credentials} is for run {run_creds.run!r}, the recording's run is {run!r}"
                )
        else:
            say(f"warning: serving an OPEN router at {listen} (no --credentials): anyone may connect")
        return transport.open_session(transport.router_config(listen, run_creds), what="replay")
    creds = _load_client_credentials(credentials)
    return discovery.connect(connect, creds, what="replay", timeout=max(timeout, 1.0))


def wait_matching(pubs: dict[str, Any], timeout: float, stop: threading.Event) -> list[str]:
    """Wait until every publisher has a matching subscriber; return the keys still without one."""
    t0 = time.monotonic()
    told = False
    while True:
        missing = [k for k, p in pubs.items() if not p.matching_status.matching]
        if not missing or stop.is_set():
            return missing
        waited = time.monotonic() - t0
        if waited >= timeout:
            return missing
        if not told and waited > 0.5:
            told = True
            say(f"waiting up to {timeout:g} s for subscribers on {len(missing)} key(s)")
        time.sleep(0.01)


def wait_tokens(tokens: Tokens, wanted: set[str], timeout: float, stop: threading.Event) -> set[str]:
    """Wait until every key of ``wanted`` holds a liveliness token; return those still missing."""
    with tokens.cond:
        wait_for(tokens.cond, lambda: wanted <= tokens.present, timeout, stop, poll=0.2)
        return wanted - tokens.present
