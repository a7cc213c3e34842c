"""Zenoh sessions of a run: the router's and the clients' configs, opening a session, publishers, ports.

The world server's session is the run's router: it listens, and every other process connects to it in
client mode (a star). With credentials (:mod:`.credentials`) the router authenticates every client and
enforces the run's access rules (:mod:`.access`); a wrong password, an unknown user or no credentials at
all make :func:`open_session` fail at once (the router refuses the session); so do credentials offered to
an open router (one started without them). Without credentials the router is open (anyone who reaches
the endpoint may do anything); callers warn.
"""

from __future__ import annotations

import json
import os
import re
import socket
from collections.abc import Iterable
from typing import Any

import zenoh

from swarm_runtime.errors import TransportError
from swarm_runtime.wire.access import acl_config
from swarm_runtime.wire.credentials import Credentials, RunCredentials, dictionary_file

__all__ = [
    "AGENT_RUNTIME_ENV",
    "LOWLATENCY_ENV",
    "LOWLATENCY_MAX_DRONES",
    "block_publisher",
    "client_config",
    "free_tcp_endpoint",
    "lowlatency_fits",
    "open_session",
    "router_config",
]

#: Environment for drone agents only: fewer Zenoh runtime threads per agent (+5-20 % ticks/s at 30 drones).
#: Do NOT give it to the world/router: with a recorder connected it stalls at start.
AGENT_RUNTIME_ENV: dict[str, str] = {
    "ZENOH_RUNTIME": (
        "(rx: (handover: app), tx: (handover: app), acc: (handover: app), net: (handover: app), "
        "app: (worker_threads: 1))"
    )
}


#: Environment switch of a client's low-latency offer ("1": offer it; see :func:`client_config`).
LOWLATENCY_ENV = "SWARM_ZENOH_LOWLATENCY"
#: Zenoh's low-latency transport does not fragment: a message over ~40-60 KB is lost, and the link with it
#: (measured with 1.10.2: 40,000 B delivered, 60,000 B lost together with the next sample). The largest
#: message of a simulated run is ``world/state``, whose edges grow as N^2: at 60 drones, every drone
#: seeing every other, it is 12.5 KB (``tests/test_lockstep_transport.py`` checks the bound).
LOWLATENCY_MAX_DRONES = 60


def lowlatency_fits(n_drones: int, *, hardware: bool = False) -> bool:
    """Whether a run may use Zenoh's low-latency transport: a simulation of at most
    :data:`LOWLATENCY_MAX_DRONES` drones (its every message far below the transport's unfragmented limit).
    A hardware flight keeps the default transport (its links and messages are not bounded here)."""
    return not hardware and 0 < n_drones <= LOWLATENCY_MAX_DRONES


def _lowlatency(config: zenoh.Config) -> None:
    # No tx pipeline: a put writes the link on the caller's thread (no hand-over to a tx thread and back),
    # measured -20 % of the world's CPU a lockstep tick and -10 % of an agent's. It needs QoS off (priorities
    # are not used here). Both ends must ask for it; if either does not, the link is the default one.
    _insert(config, "transport/unicast/lowlatency", True)
    _insert(config, "transport/unicast/qos/enabled", False)


def _endpoints(value: str | Iterable[str], what: str) -> list[str]:
    eps = [value] if isinstance(value, str) else list(value)
    if not eps or not all(isinstance(e, str) and "/" in e for e in eps):
        raise TransportError(f"{what}: expected endpoints like 'tcp/127.0.0.1:7447', got {value!r}")
    return eps


def _insert(config: zenoh.Config, key: str, value: Any) -> None:
    try:
        config.insert_json5(key, json.dumps(value))
    except Exception as exc:  # zenoh.ZError: a value zenoh rejects
        raise TransportError(f"Zenoh config {key} = {value!r} rejected: {exc}") from exc


def router_config(
    listen: str | Iterable[str],
    creds: RunCredentials | None = None,
    *,
    timestamping: bool = True,
    lowlatency: bool = False,
) -> zenoh.Config:
    """The config of the run's router (the world server's session).

    Parameters
    ----------
    listen : str or list of str
        Endpoints to listen on, e.g. ``"tcp/0.0.0.0:7447"``.
    creds : RunCredentials, optional
        With them, clients must authenticate (the usrpwd dictionary is written to a private 0600 temp file
        removed at exit) and :func:`acl_config` is enforced. Without them the router is open: the caller
        should warn.
    timestamping : bool, optional
        Stamp every sample routed (default True), so receivers see the sender-side time.
    lowlatency : bool, optional
        Zenoh's low-latency unicast transport with the clients that offer it too (see
        :func:`lowlatency_fits` for when every message of a run fits it); default off.

    Returns
    -------
    zenoh.Config
        Mode router, the listen endpoints, multicast and gossip scouting off.
    """
    config = zenoh.Config()
    _insert(config, "mode", "router")
    _insert(config, "listen/endpoints", _endpoints(listen, "router listen"))
    _insert(config, "connect/endpoints", [])
    _insert(config, "scouting/multicast/enabled", False)
    _insert(config, "scouting/gossip/enabled", False)
    _insert(config, "timestamping/enabled", bool(timestamping))
    # Each tick the router sends a burst of 2N+1 express samples to the recorder; the default queue (2
    # batches) makes the world's puts wait on it (13 puts: 1139 -> 67 us measured). 32 breaks clients.
    _insert(config, "transport/link/tx/queue/size/data", 16)
    if lowlatency:
        _lowlatency(config)
    if creds is not None:
        _insert(config, "transport/auth/usrpwd/dictionary_file", str(dictionary_file(creds)))
        _insert(config, "access_control", acl_config(creds))
    return config


def client_config(
    connect: str | Iterable[str], creds: Credentials | None = None, *, lowlatency: bool | None = None
) -> zenoh.Config:
    """The config of a client of the run's router (agent, recorder, monitor).

    Parameters
    ----------
    connect : str or list of str
        The router's endpoint(s).
    creds : Credentials, optional
        This process's user and password; None to connect unauthenticated (an open router).
    lowlatency : bool, optional
        Offer Zenoh's low-latency transport: the link is low-latency only if the router asks for it too
        (else the default transport, as without the offer). None (default): offer it when
        ``$SWARM_ZENOH_LOWLATENCY`` is ``1`` (``swarm run`` sets it for the processes it starts).

    Returns
    -------
    zenoh.Config
        Mode client, the connect endpoints, multicast scouting off.
    """
    config = zenoh.Config()
    _insert(config, "mode", "client")
    _insert(config, "connect/endpoints", _endpoints(connect, "client connect"))
    _insert(config, "scouting/multicast/enabled", False)
    if lowlatency is None:
        lowlatency = os.environ.get(LOWLATENCY_ENV, "") == "1"
    if lowlatency:
        _lowlatency(config)
    if creds is not None:
        _insert(config, "transport/auth/usrpwd/user", creds.user)
        _insert(config, "transport/auth/usrpwd/password", creds.password)
    return config


def _describe(config: zenoh.Config) -> str:
    try:
        mode = json.loads(config.get_json("mode")) or "peer"
        if mode == "router":
            return f"router listening on {', '.join(json.loads(config.get_json('listen/endpoints')))}"
        text = f"{mode} connecting to {', '.join(json.loads(config.get_json('connect/endpoints')))}"
        user = json.loads(config.get_json("transport/auth/usrpwd/user"))
        return text + (f" as user {user!r}" if user else " without credentials")
    except Exception:  # only a description for an error message
        return "session"


_RUST_LOCATION = re.compile(r"\s+at \S+\.rs:\d+\.?\s*$")


def open_session(config: zenoh.Config, *, what: str) -> zenoh.Session:
    """Open a Zenoh session, turning a failure into one clear :class:`TransportError`.

    Parameters
    ----------
    config : zenoh.Config
        From :func:`router_config` or :func:`client_config`.
    what : str
        Who is opening it, for the message (e.g. ``"drone 3"``).

    Returns
    -------
    zenoh.Session
        Close it (``with`` or ``close()``): a session left open with a callback subscriber hangs the
        interpreter at exit.

    Raises
    ------
    TransportError
        ``"<what>: cannot open Zenoh session (<mode and endpoints>): <reason>"``; a client whose router is
        unreachable, or whose password is wrong, gets this.
    """
    where = _describe(config)
    try:
        return zenoh.open(config)
    except Exception as exc:  # zenoh.ZError, and whatever the binding raises
        reason = _RUST_LOCATION.sub("", str(exc)).strip() or type(exc).__name__
        if "Unable to connect" in reason:
            reason += " (is the router up at that endpoint, and do its credentials and ours match?)"
        raise TransportError(f"{what}: cannot open Zenoh session ({where}): {reason}") from exc


def free_tcp_endpoint(host: str = "127.0.0.1") -> str:
    """A TCP endpoint on a port free right now (the OS picks it; another process could take it later).

    Returns
    -------
    str
        ``"tcp/<host>:<port>"``.
    """
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        port = s.getsockname()[1]
    return f"tcp/{host}:{port}"


def block_publisher(session: zenoh.Session, key: str) -> zenoh.Publisher:
    """A publisher that never drops: congestion control BLOCK, reliability RELIABLE, express.

    Parameters
    ----------
    session : zenoh.Session
        An open session.
    key : str
        The key to publish on.

    Returns
    -------
    zenoh.Publisher
    """
    return session.declare_publisher(
        key,
        congestion_control=zenoh.CongestionControl.BLOCK,
        reliability=zenoh.Reliability.RELIABLE,
        express=True,
    )
