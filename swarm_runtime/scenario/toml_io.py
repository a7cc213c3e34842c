"""Scenario TOML text: reading it with errors that say where, and writing it back compactly."""

from __future__ import annotations

import math
import re
import tomllib
from collections.abc import Mapping
from typing import Any

import tomli_w

from swarm_runtime.errors import ScenarioError

__all__ = ["dumps_toml", "loads_toml", "plain"]


def loads_toml(text: str, source: str) -> dict[str, Any]:
    """Parse a TOML document.

    Parameters
    ----------
    text : str
        The TOML document.
    source : str
        Where the text came from; a real file name (not ``<...>``) is named in the error.

    Returns
    -------
    dict

    Raises
    ------
    ScenarioError
        ``field="<toml>"`` on a syntax error (the reason gives line and column).
    """
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        where = "" if source.startswith("<") else f" in {source}"
        raise ScenarioError("<toml>", f"invalid TOML{where}: {exc}") from None


def plain(value: Any) -> Any:
    """Tuples to lists, recursively (for msgpack / TOML writers)."""
    if isinstance(value, tuple | list):
        return [plain(v) for v in value]
    if isinstance(value, Mapping):
        return {k: plain(v) for k, v in value.items()}
    return value


def _toml_key(key: str) -> str:
    return key if re.fullmatch(r"[A-Za-z0-9_-]+", key) else _toml_value(key)


def _toml_value(value: Any) -> str:
    """One TOML value on one line; strings and non-finite floats are formatted by tomli_w."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float) and math.isfinite(value):
        return repr(value)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, Mapping):
        if not value:
            return "{}"
        return "{ " + ", ".join(f"{_toml_key(k)} = {_toml_value(v)}" for k, v in value.items()) + " }"
    return tomli_w.dumps({"v": value})[len("v = ") :].rstrip("\n")


def _toml_body(table: Mapping[str, Any]) -> str:
    """The ``key = value`` lines of one table, values nested below it written inline."""
    return "".join(f"{_toml_key(k)} = {_toml_value(v)}\n" for k, v in table.items())


def dumps_toml(data: Mapping[str, Any]) -> str:
    """A compact, readable TOML document: scalars, then tables, then arrays of tables.

    Values nested below a table (e.g. ``density``, a drone's ``task``) are written inline.

    Parameters
    ----------
    data : Mapping
        Plain values (lists, not tuples: see :func:`plain`).

    Returns
    -------
    str
    """
    scalars: list[str] = []
    sections: list[str] = []
    for key, value in data.items():
        if isinstance(value, Mapping):
            sections.append(f"[{_toml_key(key)}]\n{_toml_body(value)}")
        elif isinstance(value, list) and value and all(isinstance(v, Mapping) for v in value):
            sections.extend(f"[[{_toml_key(key)}]]\n{_toml_body(item)}" for item in value)
        else:
            scalars.append(f"{_toml_key(key)} = {_toml_value(value)}\n")
    return "\n".join(["".join(scalars), *sections])
