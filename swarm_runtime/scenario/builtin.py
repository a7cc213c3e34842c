"""The built-in scenarios (package data ``swarm_runtime/scenarios/*.toml``) and :func:`load_scenario`, which
takes a built-in's name or a scenario file's path."""

from __future__ import annotations

import pathlib
import re
from importlib import resources
from typing import Any

from swarm_runtime.errors import ScenarioError

from .schema import Scenario
from .toml_io import read_named_or_file
from .validate import scenario_from_toml

__all__ = ["builtin_names", "builtin_path", "builtin_summary", "load_scenario"]

#: Largest scenario file read, bytes.
_MAX_FILE_BYTES = 4 * 1024 * 1024


def load_scenario(name_or_path: str) -> Scenario:
    """Load a built-in scenario by name or a scenario file by path.

    A string without a path separator that does not end in ``.toml`` and names a built-in is that built-in;
    anything else is a file path. A file without ``name`` is named after its stem.

    Parameters
    ----------
    name_or_path : str
        ``"paper-coverage"`` or ``"path/to/file.toml"``.

    Returns
    -------
    Scenario

    Raises
    ------
    ScenarioError
        ``field="scenario"`` if no such built-in or file exists or the file cannot be read; otherwise as
        :func:`scenario_from_toml`.
    """
    content, source, default_name = read_named_or_file(
        name_or_path,
        field="scenario",
        noun="scenario",
        file_noun="scenario file",
        names=builtin_names(),
        builtin=_builtin_resource,
        max_bytes=_MAX_FILE_BYTES,
    )
    return scenario_from_toml(content, source, default_name=default_name)


def _builtin_dir() -> Any:
    return resources.files("swarm_runtime").joinpath("scenarios")


def _builtin_resource(name: str) -> Any:
    if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9_.-]+", name) or name not in builtin_names():
        raise ScenarioError(
            "scenario", f"no built-in scenario {name!r}; built-ins: {', '.join(builtin_names())}"
        )
    return _builtin_dir().joinpath(f"{name}.toml")


def builtin_names() -> list[str]:
    """Names of the built-in scenarios, sorted.

    Returns
    -------
    list of str
    """
    directory = _builtin_dir()
    if not directory.is_dir():
        return []
    return sorted(p.name[: -len(".toml")] for p in directory.iterdir() if p.name.endswith(".toml"))


def builtin_path(name: str) -> pathlib.Path:
    """File system path of a built-in scenario.

    Parameters
    ----------
    name : str
        A name from :func:`builtin_names`.

    Returns
    -------
    pathlib.Path

    Raises
    ------
    ScenarioError
        ``field="scenario"`` if there is no such built-in (or the package is not on a file system).
    """
    resource = _builtin_resource(name)
    path = pathlib.Path(str(resource))
    if not path.is_file():
        raise ScenarioError("scenario", f"built-in scenario {name!r} is not available as a file")
    return path


def builtin_summary() -> list[tuple[str, int, str, str]]:
    """One row per built-in scenario, for ``swarm list``.

    Returns
    -------
    list of (name, number of drones, task kind, description)
        The task kind is the drones' resolved task kind, or the distinct kinds in drone order joined by
        ``+`` (e.g. ``"waypoint+hold"``) when they differ. The description is its first line.
    """
    rows = []
    for name in builtin_names():
        sc = load_scenario(name)
        kinds = list(dict.fromkeys(d.task.kind for d in sc.drones))
        description = sc.description.strip().splitlines()[0] if sc.description.strip() else ""
        rows.append((name, len(sc.drones), "+".join(kinds), description))
    return rows
