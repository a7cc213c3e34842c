"""Client-side plumbing shared by agents, the recorder, the viewer and replay: connect, find the run, get
its config (and its initial state, for a client joining mid-run)."""

from __future__ import annotations

import logging
import threading
import time
from typing import Any

import zenoh

from swarm_runtime.errors import DecodeError, TransportError
from swarm_runtime.wire import keys, messages, transport
from swarm_runtime.wire.credentials import Credentials

log = logging.getLogger("discovery")


def load_credentials(path: str | None) -> Credentials | None:
    """This process's credentials: from ``path`` (a JSON file with ``user``/``password``, e.g. the part of
    ``swarm credentials`` for one drone) or else from the environment; None when neither is given."""
    return Credentials.from_file(path) if path else Credentials.from_env()


def connect(endpoint: str, creds: Credentials | None, *, what: str, timeout: float) -> zenoh.Session:
    """Open a client session to the router at ``endpoint``, retrying until ``timeout`` (the world may
    start after us when parts are started by hand)."""
    deadline = time.monotonic() + timeout
    config = transport.client_config(endpoint, creds)
    while True:
        try:
            return transport.open_session(config, what=what)
        except TransportError:
            if time.monotonic() >= deadline:
                raise
            time.sleep(0.25)


def discover_run(session: zenoh.Session, *, timeout: float) -> str:
    """The one run served at our endpoint, found by querying ``swarm/*/config``."""
    deadline = time.monotonic() + timeout
    while True:
        runs = set()
        for reply in session.get(keys.config_any(), timeout=1.0):
            if reply.ok is not None:
                try:
                    runs.add(keys.parse(str(reply.ok.key_expr))[0])
                except ValueError:
                    continue
        if len(runs) == 1:
            return runs.pop()
        if len(runs) > 1:
            raise TransportError(f"several runs are served here ({', '.join(sorted(runs))}): pass --run")
        if time.monotonic() >= deadline:
            raise TransportError(
                f"no run found at this endpoint within {timeout:.0f} s (is a world server up?)"
            )
        time.sleep(0.2)


def join_run(session: zenoh.Session, run: str | None, *, timeout: float) -> tuple[str, dict[str, Any]]:
    """The run to join and its scenario map: ``run`` if given (checked), else the one run served here.

    What every client that is not told the scenario does first (agent, recorder, viewer).

    Parameters
    ----------
    session : zenoh.Session
        A client session to the run's router.
    run : str or None
        The run id (``--run``), or None to discover it (:func:`discover_run`).
    timeout : float
        Bound on each of finding the run and fetching its config, s.

    Returns
    -------
    tuple of (str, dict)
        The run id and its config (:func:`fetch_config`).

    Raises
    ------
    TransportError
        No run, several runs, or no config within ``timeout``.
    ValueError
        ``run`` is not a valid run id.
    """
    run = keys.check_run_id(run) if run else discover_run(session, timeout=timeout)
    return run, fetch_config(session, run, timeout=timeout)


def fetch_config(session: zenoh.Session, run: str, *, timeout: float) -> dict[str, Any]:
    """The scenario map of ``run``, queried from the world's config queryable (retried until ``timeout``)."""
    deadline = time.monotonic() + timeout
    while True:
        for reply in session.get(keys.config(run), timeout=1.0):
            if reply.ok is not None:
                try:
                    return messages.decode_config(reply.ok.payload.to_bytes())
                except DecodeError as exc:
                    raise TransportError(f"run {run}: the world's config does not decode: {exc}") from exc
        if time.monotonic() >= deadline:
            raise TransportError(f"run {run}: no world answered its config within {timeout:.0f} s")
        time.sleep(0.2)


def initial_state(session: zenoh.Session, run: str, *, timeout: float = 2.0) -> messages.WorldState | None:
    """Tick 0's world state of ``run`` (its initial poses and edges) from the world's queryable
    (:func:`keys.world_initial`), or None: the run has not started yet (or its world predates it).

    Raises nothing on a bad reply: it is logged and None returned (the caller falls back on what it sees).
    """
    for reply in session.get(keys.world_initial(run), timeout=timeout):
        if reply.ok is not None:
            try:
                return messages.decode_world_state(reply.ok.payload.to_bytes())
            except DecodeError as exc:
                log.warning("run %s: the world's initial state does not decode: %s", run, exc)
                return None
    return None


class WorldWatch:
    """Follows the world's liveliness token: ``seen`` once it is up, ``gone`` once it has gone again.

    Use as a context manager (it holds a liveliness subscriber that must be undeclared).
    """

    def __init__(self, session: zenoh.Session, run: str) -> None:
        self.seen = threading.Event()
        self.gone = threading.Event()
        self._sub = session.liveliness().declare_subscriber(keys.world_alive(run), self._on, history=True)

    def _on(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            self.seen.set()
        else:
            self.gone.set()

    def wait_gone(self, stop: threading.Event | None = None, poll: float = 0.2) -> None:
        """Block until the world is gone (or ``stop`` is set), waking every ``poll`` s for signals."""
        while not self.gone.wait(poll):
            if stop is not None and stop.is_set():
                return

    def close(self) -> None:
        self._sub.undeclare()

    def __enter__(self) -> WorldWatch:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
