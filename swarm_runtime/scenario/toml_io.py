"""Scenario TOML text: reading it (a built-in by name or a file by path) with errors that say where, and
writing it back compactly."""

from __future__ import annotations

import contextlib
import math
import pathlib
import re
import tomllib
from collections.abc import Callable, Iterator, Mapping, Sequence
from typing import Any

import tomli_w

from swarm_runtime.errors import ScenarioError

__all__ = ["dumps_toml", "loads_toml", "naming_source", "plain", "read_named_or_file"]


def read_named_or_file(
    name_or_path: str,
    *,
    field: str,
    noun: str,
    file_noun: str,
    names: Sequence[str],
    builtin: Callable[[str], Any],
    max_bytes: int,
) -> tuple[str, str, str]:
    """The text of a built-in by name or of a file by path (scenarios, hardware files).

    A string without a path separator that does not end in ``.toml`` and names a built-in is that
    built-in; anything else is a file path.

    Parameters
    ----------
    name_or_path : str
        A built-in's name or a file's path.
    field : str
        The error's field (``"scenario"``, ``"hardware"``).
    noun, file_noun : str
        The kind's words in messages: ``"scenario"`` and ``"scenario file"``; ``"hardware file"`` twice.
    names : sequence of str
        The built-ins' names.
    builtin : callable
        A built-in's name to its resource (``read_text`` is called on it).
    max_bytes : int
        Largest file read, bytes.

    Returns
    -------
    (text, source, default_name)
        ``source`` is ``"built-in NAME"`` or the path; ``default_name`` the built-in's name or the file's stem.

    Raises
    ------
    ScenarioError
        ``field`` if no such built-in or file exists, the file is too large, cannot be read or is not UTF-8.
    """
    text = str(name_or_path)
    looks_like_path = "/" in text or "\\" in text or text.endswith(".toml")
    if not looks_like_path and text in names and re.fullmatch(r"[A-Za-z0-9_.-]+", text):
        return builtin(text).read_text(encoding="utf-8"), f"built-in {text}", text
    path = pathlib.Path(text)
    if not path.is_file():
        if looks_like_path or path.exists():
            reason = f"no {file_noun} {text!r}" + (" (not a regular file)" if path.exists() else "")
        else:
            reason = f"no built-in {noun} or file named {text!r}; built-ins: {', '.join(names)}"
        raise ScenarioError(field, reason)
    try:
        if path.stat().st_size > max_bytes:
            raise ScenarioError(field, f"{text}: file larger than {max_bytes} bytes")
        raw = path.read_bytes()
    except OSError as exc:
        raise ScenarioError(field, f"cannot read {text}: {exc.strerror or exc}") from None
    try:
        content = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(field, f"{text} is not UTF-8 text: {exc}") from None
    return content, str(path), path.stem


@contextlib.contextmanager
def naming_source(source: str) -> Iterator[None]:
    """Append ``(in SOURCE)`` to the reason of a :class:`ScenarioError` raised inside, when ``source`` is a
    real file name or built-in (not ``<...>``, not empty)."""
    try:
        yield
    except ScenarioError as exc:
        if source and not source.startswith("<"):
            raise ScenarioError(exc.field, f"{exc.reason} (in {source})") from None
        raise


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
