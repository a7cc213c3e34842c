"""``--set KEY=VALUE``: one scenario field set from the command line, validated like the file.

``KEY`` is a dotted scenario key as the file's tables spell it (``cbf.range_row``, ``world.proximity_range``,
``sensor.camera.latency_ticks``, ``drones[1].pose``); ``VALUE`` is a TOML value (``true``, ``1.0``, ``"lag"``,
``[2.0, 3.0, 0.0]``, ``{ kind = "uniform" }``). A bare word that is not valid TOML (``lag``, ``realtime``)
is taken as a string, so ``--set plant.kind=lag`` and ``--set plant.kind='"lag"'`` are the same.

The settings are applied, in order, to the scenario's resolved map (every default filled in), and the map
goes through the one validator (:func:`~swarm_runtime.scenario.scenario_from_map`): an unknown key or a bad
value raises :class:`~swarm_runtime.errors.ScenarioError` naming the key, exactly as the same line in a
file would. The resolved scenario, which every recording holds, then shows the new value.
"""

from __future__ import annotations

import argparse
import copy
import re
import tomllib
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

from swarm_runtime.errors import ScenarioError

from .schema import Scenario
from .validate import scenario_from_map

__all__ = [
    "Setting",
    "add_set_argument",
    "apply_settings",
    "parse_setting",
    "set_in_map",
    "settings_label",
]

#: One key segment: a TOML bare key, optionally indexed into an array of tables (``drones[1]``).
_SEGMENT = re.compile(r"([A-Za-z0-9_-]+)(?:\[(\d+)\])?")
#: A bare word taken as a string when it is not TOML (``lag``, ``safety-first``, ``realtime``).
_BARE_WORD = re.compile(r"[A-Za-z_][A-Za-z0-9_.+-]*")


@dataclass(frozen=True)
class Setting:
    """One ``--set KEY=VALUE``.

    Parameters
    ----------
    key : str
        The dotted scenario key, e.g. ``cbf.range_row``.
    value : Any
        The parsed value (TOML types: bool, int, float, str, list, dict).
    text : str
        The argument as given (``cbf.range_row=true``), for messages and the summary.
    """

    key: str
    value: Any
    text: str


def parse_setting(text: str) -> Setting:
    """Parse one ``KEY=VALUE`` argument.

    Parameters
    ----------
    text : str
        ``cbf.range_row=true``, ``plant.kind="lag"``, ``plant.kind=lag``...

    Returns
    -------
    Setting

    Raises
    ------
    ScenarioError
        ``field="--set"`` when there is no ``=`` or the key is not dotted bare keys; ``field=KEY`` when the
        value is neither TOML nor a bare word.
    """
    key, sep, raw = str(text).partition("=")
    key, raw = key.strip(), raw.strip()
    if not sep or not key:
        raise ScenarioError("--set", f"expected KEY=VALUE (e.g. cbf.range_row=true), got {text!r}")
    _split_key(key)
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        if not _BARE_WORD.fullmatch(raw):
            raise ScenarioError(key, f"not a TOML value: {raw!r} (quote a string: {key}='\"...\"')") from None
        value = raw
    return Setting(key=key, value=value, text=f"{key}={raw}")


def _split_key(key: str) -> list[tuple[str, int | None]]:
    """``drones[1].pose`` -> ``[("drones", 1), ("pose", None)]``; ScenarioError on a malformed key."""
    parts = []
    for segment in key.split("."):
        match = _SEGMENT.fullmatch(segment)
        if match is None:
            raise ScenarioError(
                "--set", f"bad key {key!r}: dotted bare keys, e.g. cbf.range_row or drones[0].pose"
            )
        parts.append((match.group(1), None if match.group(2) is None else int(match.group(2))))
    return parts


def set_in_map(data: dict[str, Any], key: str, value: Any) -> None:
    """Set the dotted ``key`` of a scenario map in place, creating the tables on the way.

    Raises
    ------
    ScenarioError
        ``field`` = the part of the key that is not a table (or an index out of range).
    """
    parts = _split_key(key)
    node: Any = data
    path = ""
    for depth, (name, index) in enumerate(parts):
        last = depth == len(parts) - 1
        path = f"{path}.{name}" if path else name
        if not isinstance(node, dict):
            raise ScenarioError(path.rsplit(".", 1)[0], f"is not a table, cannot set {key}")
        if index is None:
            if last:
                node[name] = copy.deepcopy(value)
            else:
                node = node.setdefault(name, {})
            continue
        array = node.get(name)
        if not isinstance(array, list) or not 0 <= index < len(array):
            size = len(array) if isinstance(array, list) else 0
            raise ScenarioError(f"{path}[{index}]", f"no such entry ({path} has {size})")
        path = f"{path}[{index}]"
        if last:
            array[index] = copy.deepcopy(value)
        else:
            node = array[index]


def apply_settings(scenario: Scenario, settings: Iterable[Setting]) -> Scenario:
    """A copy of ``scenario`` with the settings applied in order, validated again.

    Parameters
    ----------
    scenario : Scenario
        The scenario as loaded.
    settings : iterable of Setting
        From :func:`parse_setting`.

    Returns
    -------
    Scenario
        ``scenario`` itself when there are no settings.

    Raises
    ------
    ScenarioError
        Naming the field as the file would (``cbf.range_row``), the reason saying which ``--set`` it came from.
    """
    settings = list(settings)
    if not settings:
        return scenario
    data = scenario.to_map()
    for setting in settings:
        try:
            set_in_map(data, setting.key, setting.value)
        except ScenarioError as exc:
            raise ScenarioError(exc.field, f"{exc.reason} (from --set {setting.text})") from None
    try:
        return scenario_from_map(data, source="<--set>")
    except ScenarioError as exc:
        given = ", ".join(s.text for s in _culprits(settings, exc.field))
        raise ScenarioError(exc.field, f"{exc.reason} (from --set {given})") from None


def _culprits(settings: list[Setting], field: str) -> list[Setting]:
    """The settings at, above or below ``field`` (all of them if none is: the error is elsewhere)."""

    def related(key: str) -> bool:
        return field == key or field.startswith(f"{key}.") or key.startswith(f"{field}.") or not field

    return [s for s in settings if related(s.key)] or settings


def settings_label(settings: Sequence[Setting]) -> str:
    """The settings as the summary's ``overrides`` row shows them: ``cbf.range_row=true world.x=1.0``."""
    return " ".join(s.text for s in settings)


def _setting_arg(text: str) -> Setting:
    """argparse type of ``--set``: a malformed argument is a usage error (exit 2) naming it."""
    try:
        return parse_setting(text)
    except ScenarioError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_set_argument(parser: argparse.ArgumentParser, what: str = "the scenario") -> None:
    """Add the repeatable ``--set KEY=VALUE`` (into ``args.settings``, a list of :class:`Setting`) to a
    parser of a verb that loads a scenario (``swarm run``, ``fly``, ``sweep``, ``world``...).

    The key is checked against the scenario's fields later, with the whole scenario
    (:func:`apply_settings`).
    """
    parser.add_argument(
        "--set",
        dest="settings",
        action="append",
        default=[],
        type=_setting_arg,
        metavar="KEY=VALUE",
        help=f"set a field of {what}: a dotted key and a TOML value, e.g. cbf.range_row=true "
        "(repeatable; a bare word is taken as a string; checked like the file)",
    )
