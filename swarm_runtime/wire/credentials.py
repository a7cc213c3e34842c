"""Zenoh credentials: one process's user and password, a run's set of them, and 0600 files to hold them.

Every process of a run gets its own user (``world-<run>``, ``recorder-<run>``, ``drone-<id>-<run>``, ...)
and a random password; the router authenticates them (``transport/auth/usrpwd``) and :mod:`.access` says
what each may do. A child process gets its credentials from the environment (:meth:`Credentials.to_env`)
or from a file (:meth:`Credentials.from_file`); files holding secrets are written mode 0600, atomically.
"""

from __future__ import annotations

import atexit
import contextlib
import json
import os
import secrets
import tempfile
import threading
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

from swarm_runtime.errors import TransportError
from swarm_runtime.wire import keys

_T = TypeVar("_T")

__all__ = [
    "ENV_PASSWORD",
    "ENV_USER",
    "Credentials",
    "RunCredentials",
    "dictionary_file",
    "write_private",
]

#: Environment variable holding a process's Zenoh user name.
ENV_USER = "SWARM_ZENOH_USER"
#: Environment variable holding a process's Zenoh password.
ENV_PASSWORD = "SWARM_ZENOH_PASSWORD"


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

    @classmethod
    def from_file(cls, path: str | os.PathLike[str]) -> Credentials:
        """Read one process's credentials from a JSON file with ``user`` and ``password`` (e.g. the
        ``drone-<id>.json`` or ``recorder.json`` of ``swarm credentials``).

        Raises
        ------
        TransportError
            If the file cannot be read or does not hold credentials.
        """
        return _read_file(path, cls.from_dict)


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
    operator : Credentials or None
        Optional operator of a hardware flight: may put only ``swarm/<run>/world/ctl`` (``swarm stop`` /
        ``swarm estop``).
    """

    run: str
    world: Credentials
    recorder: Credentials
    drones: dict[int, Credentials]
    monitor: Credentials | None = None
    viewer: Credentials | None = None
    operator: Credentials | None = None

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
            Users ``world-<run>``, ``recorder-<run>``, ``monitor-<run>``, ``viewer-<run>``, ``operator-<run>``,
            ``drone-<id>-<run>``;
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
            operator=Credentials(f"operator-{run}", _new_secret()),
        )

    def all(self) -> list[Credentials]:
        """Every credential of the run (world, recorder, monitor, viewer and operator if any, drones by id)."""
        out = [self.world, self.recorder]
        for extra in (self.monitor, self.viewer, self.operator):
            if extra is not None:
                out.append(extra)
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
        if self.operator is not None:
            out["operator"] = self.operator.to_dict()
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
            operator = data.get("operator")
            return cls(
                run=str(data["run"]),
                world=Credentials.from_dict(data["world"]),
                recorder=Credentials.from_dict(data["recorder"]),
                drones={int(k): Credentials.from_dict(v) for k, v in dict(data["drones"]).items()},
                monitor=Credentials.from_dict(monitor) if monitor is not None else None,
                viewer=Credentials.from_dict(viewer) if viewer is not None else None,
                operator=Credentials.from_dict(operator) if operator is not None else None,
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
        return write_private(path, text)

    @classmethod
    def from_file(cls, path: str | os.PathLike[str]) -> RunCredentials:
        """Read a file written by :meth:`to_file`.

        Raises
        ------
        TransportError
            If the file cannot be read or does not hold run credentials.
        """
        return _read_file(path, cls.from_dict)


def _read_file(path: str | os.PathLike[str], parse: Callable[[Mapping[str, Any]], _T]) -> _T:
    """``parse`` the JSON object in ``path``; any failure is one :class:`TransportError` naming the file."""
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
        if not isinstance(data, dict):
            raise ValueError("not a JSON object")
        return parse(data)
    except (OSError, ValueError, TypeError) as exc:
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
    tmp = _write_0600_temp(text, prefix=f".{path.name}.", suffix=".tmp", directory=path.parent or Path("."))
    try:
        os.replace(tmp, path)
    except BaseException:
        _remove_quietly(tmp)
        raise
    return path


def _write_0600_temp(text: str, *, prefix: str, suffix: str, directory: Path | None = None) -> Path:
    """A new temp file (``mkstemp``) made mode 0600 before ``text`` is written and synced into it."""
    fd, name = tempfile.mkstemp(prefix=prefix, suffix=suffix, dir=directory)
    try:
        os.fchmod(fd, 0o600)
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
    except BaseException:
        _remove_quietly(Path(name))
        raise
    return Path(name)


def _remove_quietly(path: Path) -> None:
    with contextlib.suppress(FileNotFoundError):
        path.unlink()


_process_files: list[Path] = []
_process_files_lock = threading.Lock()


def dictionary_file(creds: RunCredentials) -> Path:
    """Zenoh's usrpwd dictionary (``user:password`` lines) in a private 0600 temp file removed at exit.

    Parameters
    ----------
    creds : RunCredentials
        The run's credentials.

    Returns
    -------
    Path
        The file, for ``transport/auth/usrpwd/dictionary_file``.
    """
    text = "".join(f"{c.user}:{c.password}\n" for c in creds.all())
    path = _write_0600_temp(text, prefix=f"swarm-{creds.run}-usrpwd-", suffix=".txt")
    atexit.register(_remove_quietly, path)
    with _process_files_lock:
        _process_files.append(path)
    return path
