"""Zenoh configuration, sessions, access-control rules and credentials.

The world server's session is the run's router: it listens, and every other process connects to it in
client mode (a star). With credentials, the router authenticates every client by user name and password
(``transport/auth/usrpwd``) and enforces, per run, what each may declare, send and receive
(``access_control``, default deny):

* the world may do anything under ``swarm/<run>/**``;
* drone ``<id>`` may subscribe only to ``swarm/<run>/config`` and ``swarm/<run>/drone/<id>/**``, query the
  config (also ``swarm/*/config``, to find the run), put only ``swarm/<run>/drone/<id>/cmd``, declare its
  liveliness token ``swarm/<run>/drone/<id>/alive`` and watch ``swarm/<run>/world/alive``;
* the recorder (and a monitor) may read everything of the run and write nothing but the recorder's own
  liveliness token ``swarm/<run>/recorder/alive``;
* the viewer (``swarm view``) may read everything of the run and write nothing at all: no put, no
  token, no queryable, no reply.

What the router denies it drops silently; the sender gets no error. A drone that puts another drone's
command, or the world state, raises nothing: the sample goes nowhere. A subscriber on a key its owner may
not read (or wider than its grant, e.g. ``swarm/<run>/**`` for a drone) is accepted locally and refused by
the router as a whole: it receives only what its session gets anyway for its allowed subscribers. A
liveliness token on another's key is never seen; a query on a key not granted gets no reply.
A wrong password, an unknown user or no credentials at all make :func:`open_session` fail at once (the
router refuses the session); so do credentials offered to an open router (one started without them).

A declared publisher of a client (:func:`block_publisher`) sends only while it knows of a matching
subscriber, and it learns of one only through the router's ``declare_subscriber`` egress rule, which
matches the subscriber's key expression as declared. A drone is told of subscribers declared on
``swarm/<run>/drone/*/cmd`` (:func:`keys.cmd_all`) or on a key within it (``keys.cmd(run, i)``), so the
world must subscribe to commands with one of these: with only ``swarm/<run>/**`` the drone's publisher
stays silent, and so does ``session.put`` on a key for which the session has declared a publisher
(``session.put`` on a key without one always sends). Likewise a drone's declared
querier is told of a config queryable declared on ``swarm/<run>/config``.

Without credentials the router is open (anyone who reaches the endpoint may do anything); callers warn.
"""

from __future__ import annotations

import atexit
import contextlib
import json
import os
import re
import secrets
import socket
import tempfile
import threading
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zenoh

from swarm_runtime.errors import TransportError
from swarm_runtime.wire import keys

__all__ = [
    "AGENT_RUNTIME_ENV",
    "ENV_PASSWORD",
    "ENV_USER",
    "Credentials",
    "RunCredentials",
    "acl_config",
    "block_publisher",
    "client_config",
    "free_tcp_endpoint",
    "open_session",
    "router_config",
    "write_private",
]

#: Environment variable holding a process's Zenoh user name.
ENV_USER = "SWARM_ZENOH_USER"
#: Environment variable holding a process's Zenoh password.
ENV_PASSWORD = "SWARM_ZENOH_PASSWORD"

#: Environment for drone agents only: fewer Zenoh runtime threads per agent (+5-20 % ticks/s at 30 drones).
#: Do NOT give it to the world/router: with a recorder connected it stalls at start.
AGENT_RUNTIME_ENV: dict[str, str] = {
    "ZENOH_RUNTIME": (
        "(rx: (handover: app), tx: (handover: app), acc: (handover: app), net: (handover: app), "
        "app: (worker_threads: 1))"
    )
}

#: Every message kind Zenoh 1.x access control filters.
ALL_MESSAGES: tuple[str, ...] = (
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "declare_queryable",
    "reply",
    "liveliness_token",
    "declare_liveliness_subscriber",
    "liveliness_query",
)


# --------------------------------------------------------------------------------------------- credentials


def _check_token(value: str, what: str) -> str:
    """Reject what cannot live in a ``user:password`` line of Zenoh's dictionary file."""
    if not isinstance(value, str) or not value:
        raise ValueError(f"{what} must be a non-empty string")
    if any(c in value for c in ":\r\n\0") or value != value.strip():
        raise ValueError(f"{what} {value!r} may not contain ':', line breaks, NUL or surrounding blanks")
    return value


@dataclass(frozen=True)
class Credentials:
    """A Zenoh user name and password (``transport/auth/usrpwd``).

    Parameters
    ----------
    user : str
        User name; no ``:``, line break or surrounding blank (it is one field of a ``user:password`` line).
    password : str
        Password, same restrictions.
    """

    user: str
    password: str = field(repr=False)

    def __post_init__(self) -> None:
        _check_token(self.user, "user")
        _check_token(self.password, "password")

    def to_env(self) -> dict[str, str]:
        """The environment variables that hand these credentials to a child process.

        Returns
        -------
        dict of str to str
            ``{"SWARM_ZENOH_USER": user, "SWARM_ZENOH_PASSWORD": password}``.
        """
        return {ENV_USER: self.user, ENV_PASSWORD: self.password}

    @classmethod
    def from_env(cls, env: Mapping[str, str] = os.environ) -> Credentials | None:
        """Read credentials from ``SWARM_ZENOH_USER`` / ``SWARM_ZENOH_PASSWORD``.

        Parameters
        ----------
        env : mapping, optional
            The environment to read (default ``os.environ``).

        Returns
        -------
        Credentials or None
            None when neither variable is set (or both are empty).

        Raises
        ------
        TransportError
            If only one of the two is set, or a value is not usable.
        """
        user, password = env.get(ENV_USER, ""), env.get(ENV_PASSWORD, "")
        if not user and not password:
            return None
        if not user or not password:
            missing = ENV_USER if not user else ENV_PASSWORD
            raise TransportError(f"{missing} is not set but its partner is: set both or neither")
        try:
            return cls(user, password)
        except ValueError as exc:
            raise TransportError(f"credentials from the environment: {exc}") from exc

    def to_dict(self) -> dict[str, str]:
        """``{"user": ..., "password": ...}``."""
        return {"user": self.user, "password": self.password}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Credentials:
        """Inverse of :meth:`to_dict` (extra keys, e.g. ``run``, are ignored).

        Raises
        ------
        ValueError
            If ``user`` or ``password`` is missing or unusable.
        """
        try:
            return cls(str(data["user"]), str(data["password"]))
        except KeyError as exc:
            raise ValueError(f"credentials lack {exc.args[0]!r}") from exc


def _new_secret() -> str:
    return secrets.token_urlsafe(24)


@dataclass(frozen=True)
class RunCredentials:
    """Everything the router needs to authenticate and police the processes of one run.

    Parameters
    ----------
    run : str
        The run id.
    world : Credentials
        The world server's (everything under ``swarm/<run>/**``).
    recorder : Credentials
        The recorder's (reads everything of the run, writes only its liveliness token).
    drones : dict of int to Credentials
        One per drone id.
    monitor : Credentials or None
        Optional read-only observer (``swarm replay`` reading back, a test).
    viewer : Credentials or None
        Optional read-only ``swarm view`` (the monitor's rights, its own user).
    """

    run: str
    world: Credentials
    recorder: Credentials
    drones: dict[int, Credentials]
    monitor: Credentials | None = None
    viewer: Credentials | None = None

    def __post_init__(self) -> None:
        keys.check_run_id(self.run)
        users = [c.user for c in self.all()]
        if len(set(users)) != len(users):
            raise ValueError("every process of a run needs its own user name")

    @classmethod
    def generate(cls, run: str, drone_ids: Iterable[int]) -> RunCredentials:
        """Fresh random credentials for one run.

        Parameters
        ----------
        run : str
            The run id (letters, digits, ``_``, ``-``).
        drone_ids : iterable of int
            The drone ids of the run.

        Returns
        -------
        RunCredentials
            Users ``world-<run>``, ``recorder-<run>``, ``monitor-<run>``, ``viewer-<run>``, ``drone-<id>-<run>``;
            each password
            is ``secrets.token_urlsafe(24)``.
        """
        keys.check_run_id(run)
        return cls(
            run=run,
            world=Credentials(f"world-{run}", _new_secret()),
            recorder=Credentials(f"recorder-{run}", _new_secret()),
            drones={int(i): Credentials(f"drone-{int(i)}-{run}", _new_secret()) for i in drone_ids},
            monitor=Credentials(f"monitor-{run}", _new_secret()),
            viewer=Credentials(f"viewer-{run}", _new_secret()),
        )

    def all(self) -> list[Credentials]:
        """Every credential of the run (world, recorder, monitor and viewer if any, drones by id)."""
        out = [self.world, self.recorder]
        if self.monitor is not None:
            out.append(self.monitor)
        if self.viewer is not None:
            out.append(self.viewer)
        out.extend(self.drones[i] for i in sorted(self.drones))
        return out

    def drone(self, drone_id: int) -> Credentials:
        """Drone ``drone_id``'s credentials.

        Raises
        ------
        KeyError
            If the run has no such drone.
        """
        try:
            return self.drones[int(drone_id)]
        except KeyError:
            raise KeyError(f"run {self.run!r} has no credentials for drone {drone_id}") from None

    def for_drone(self, drone_id: int) -> dict[str, Any]:
        """Only drone ``drone_id``'s part, as a small JSON-able map to hand to the host that runs it.

        Returns
        -------
        dict
            ``{"run": run, "drone": id, "user": ..., "password": ...}``; :meth:`Credentials.from_dict`
            reads it back.
        """
        c = self.drone(drone_id)
        return {"run": self.run, "drone": int(drone_id), "user": c.user, "password": c.password}

    def to_dict(self) -> dict[str, Any]:
        """A JSON-able map (drone ids become string keys)."""
        out: dict[str, Any] = {
            "run": self.run,
            "world": self.world.to_dict(),
            "recorder": self.recorder.to_dict(),
            "drones": {str(i): self.drones[i].to_dict() for i in sorted(self.drones)},
        }
        if self.monitor is not None:
            out["monitor"] = self.monitor.to_dict()
        if self.viewer is not None:
            out["viewer"] = self.viewer.to_dict()
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> RunCredentials:
        """Inverse of :meth:`to_dict`.

        Raises
        ------
        ValueError
            If a field is missing or malformed.
        """
        try:
            monitor = data.get("monitor")
            viewer = data.get("viewer")
            return cls(
                run=str(data["run"]),
                world=Credentials.from_dict(data["world"]),
                recorder=Credentials.from_dict(data["recorder"]),
                drones={int(k): Credentials.from_dict(v) for k, v in dict(data["drones"]).items()},
                monitor=Credentials.from_dict(monitor) if monitor is not None else None,
                viewer=Credentials.from_dict(viewer) if viewer is not None else None,
            )
        except KeyError as exc:
            raise ValueError(f"run credentials lack {exc.args[0]!r}") from exc
        except (TypeError, AttributeError) as exc:
            raise ValueError(f"run credentials are malformed: {exc}") from exc

    def to_file(self, path: str | os.PathLike[str]) -> Path:
        """Write the credentials as JSON, readable by the owner only (mode 0600).

        The file is written beside its destination and renamed into place, so a reader never sees half a
        file and the secret is never world-readable, not even briefly.

        Parameters
        ----------
        path : str or path-like
            Destination.

        Returns
        -------
        Path
            ``path``.
        """
        path = Path(path)
        text = json.dumps(self.to_dict(), indent=2) + "\n"
        _write_private(path, text)
        return path

    @classmethod
    def from_file(cls, path: str | os.PathLike[str]) -> RunCredentials:
        """Read a file written by :meth:`to_file`.

        Raises
        ------
        TransportError
            If the file cannot be read or does not hold run credentials.
        """
        try:
            data = json.loads(Path(path).read_text(encoding="utf-8"))
            return cls.from_dict(data)
        except (OSError, ValueError) as exc:
            raise TransportError(f"credentials file {path}: {exc}") from exc


def write_private(path: str | os.PathLike[str], text: str) -> Path:
    """Write ``text`` to ``path`` readable by the owner only (mode 0600), atomically.

    The text goes to a 0600 temp file in the same directory, is synced, and is renamed into place: a
    reader never sees half a file and the content is never readable by others, not even briefly.

    Parameters
    ----------
    path : str or path-like
        Destination (its directory must exist).
    text : str
        Content, written as UTF-8.

    Returns
    -------
    Path
        ``path``.
    """
    path = Path(path)
    _write_private(path, text)
    return path


def _write_private(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` with mode 0600, atomically (temp file in the same directory + rename)."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent or ".")
    try:
        os.fchmod(fd, 0o600)
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


# ------------------------------------------------------------------------------------------ access control


def _rule(rid: str, flow: str, messages: Iterable[str], key_exprs: Iterable[str]) -> dict[str, Any]:
    return {
        "id": rid,
        "permission": "allow",
        "flows": [flow],
        "messages": list(messages),
        "key_exprs": list(key_exprs),
    }


def acl_config(creds: RunCredentials) -> dict[str, Any]:
    """The router's ``access_control`` section for one run (default deny, allow rules per process).

    Flows are the router's: ``ingress`` is what a client sends to the router (its puts, its declarations
    of subscribers, queryables and tokens, its queries and replies), ``egress`` what the router sends to it
    (samples it receives, tokens it sees, replies to its queries, the declarations that let it know where
    to send).

    Parameters
    ----------
    creds : RunCredentials
        The run's credentials; subjects are matched by user name.

    Returns
    -------
    dict
        A JSON-able map for ``config.insert_json5("access_control", json.dumps(...))``.
    """
    run = creds.run
    everything = keys.run_all(run)
    config = keys.config(run)
    config_any = keys.config_any()
    world_alive = keys.world_alive(run)

    rules: list[dict[str, Any]] = []
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []

    def principal(name: str, cred: Credentials, its_rules: list[dict[str, Any]]) -> None:
        rules.extend(its_rules)
        subjects.append({"id": name, "usernames": [cred.user]})
        policies.append({"id": f"{name}-policy", "rules": [r["id"] for r in its_rules], "subjects": [name]})

    # The world: everything of the run, both ways (and the discovery query of others, forwarded to it).
    principal(
        "world",
        creds.world,
        [
            _rule("world-in", "ingress", ALL_MESSAGES, [everything]),
            _rule("world-out", "egress", ALL_MESSAGES, [everything]),
            _rule("world-out-discovery", "egress", ["query"], [config_any]),
        ],
    )

    # Readers: the recorder (with its own token), the monitor and the viewer (nothing to write at all).
    read_in = ["declare_subscriber", "query", "declare_liveliness_subscriber", "liveliness_query"]
    read_out = ["put", "delete", "reply", "liveliness_token", "declare_queryable"]
    readers = [("recorder", creds.recorder, True)]
    if creds.monitor is not None:
        readers.append(("monitor", creds.monitor, False))
    if creds.viewer is not None:
        readers.append(("viewer", creds.viewer, False))
    for name, cred, has_token in readers:
        its = [
            _rule(f"{name}-read-in", "ingress", read_in, [everything]),
            _rule(f"{name}-discovery-in", "ingress", ["query"], [config_any]),
            _rule(f"{name}-read-out", "egress", read_out, [everything]),
        ]
        if has_token:
            its.append(_rule(f"{name}-token-in", "ingress", ["liveliness_token"], [keys.recorder_alive(run)]))
        principal(name, cred, its)

    # Drones: their own detections and the config in, their own command out, their own token.
    for i in sorted(creds.drones):
        mine = f"{keys.drone_root(run, i)}/**"
        cmd = keys.cmd(run, i)
        principal(
            f"drone-{i}",
            creds.drones[i],
            [
                _rule(f"drone-{i}-sub-in", "ingress", ["declare_subscriber"], [config, mine]),
                _rule(f"drone-{i}-query-in", "ingress", ["query"], [config, config_any]),
                _rule(f"drone-{i}-put-in", "ingress", ["put"], [cmd]),
                _rule(f"drone-{i}-token-in", "ingress", ["liveliness_token"], [keys.drone_alive(run, i)]),
                _rule(
                    f"drone-{i}-world-alive-in",
                    "ingress",
                    ["declare_liveliness_subscriber", "liveliness_query"],
                    [world_alive],
                ),
                _rule(f"drone-{i}-data-out", "egress", ["put", "delete"], [config, mine]),
                _rule(f"drone-{i}-reply-out", "egress", ["reply"], [config]),
                # A declared publisher (or querier) of a client sends only once it has been told of a
                # matching subscriber (queryable): let the world's declarations through, as declared.
                _rule(f"drone-{i}-cmd-sub-out", "egress", ["declare_subscriber"], [keys.cmd_all(run)]),
                _rule(f"drone-{i}-queryable-out", "egress", ["declare_queryable"], [config]),
                _rule(f"drone-{i}-world-alive-out", "egress", ["liveliness_token"], [world_alive]),
            ],
        )

    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


# ------------------------------------------------------------------------------------------------- configs


class _PrivateFile:
    """A 0600 temp file that lives until :meth:`remove` or interpreter exit."""

    def __init__(self, text: str, prefix: str) -> None:
        fd, name = tempfile.mkstemp(prefix=prefix, suffix=".txt")
        self.path = Path(name)
        try:
            os.fchmod(fd, 0o600)
            with os.fdopen(fd, "w", encoding="utf-8") as f:
                f.write(text)
        except BaseException:
            self.remove()
            raise
        atexit.register(self.remove)

    def remove(self) -> None:
        """Delete the file (idempotent)."""
        with contextlib.suppress(FileNotFoundError):
            self.path.unlink()


_private_files: list[_PrivateFile] = []
_private_lock = threading.Lock()


def _dictionary_file(creds: RunCredentials) -> Path:
    """Write Zenoh's usrpwd dictionary (``user:password`` lines) to a private temp file kept for the process."""
    text = "".join(f"{c.user}:{c.password}\n" for c in creds.all())
    f = _PrivateFile(text, prefix=f"swarm-{creds.run}-usrpwd-")
    with _private_lock:
        _private_files.append(f)
    return f.path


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
    if creds is not None:
        _insert(config, "transport/auth/usrpwd/dictionary_file", str(_dictionary_file(creds)))
        _insert(config, "access_control", acl_config(creds))
    return config


def client_config(connect: str | Iterable[str], creds: Credentials | None = None) -> zenoh.Config:
    """The config of a client of the run's router (agent, recorder, monitor).

    Parameters
    ----------
    connect : str or list of str
        The router's endpoint(s).
    creds : Credentials, optional
        This process's user and password; None to connect unauthenticated (an open router).

    Returns
    -------
    zenoh.Config
        Mode client, the connect endpoints, multicast scouting off.
    """
    config = zenoh.Config()
    _insert(config, "mode", "client")
    _insert(config, "connect/endpoints", _endpoints(connect, "client connect"))
    _insert(config, "scouting/multicast/enabled", False)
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
