"""A recording's scenario read back with the defaults it was made under (fields it predates)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from .schema import Scenario
from .toml_io import loads_toml
from .validate import scenario_from_map

__all__ = ["RECORDED_DEFAULTS", "scenario_as_recorded"]

#: What a field absent from a recorded scenario meant before the field existed (a recording made since
#: holds every field): the relaxation of an infeasible QP was the uniform one.
RECORDED_DEFAULTS: dict[str, dict[str, Any]] = {"cbf": {"relaxation": "uniform"}}


def scenario_as_recorded(data: Mapping[str, Any] | str, source: str = "<recording>") -> Scenario:
    """Validate a scenario map read back from a recording: as :func:`scenario_from_map`, except that a field
    the recording predates takes the value it had then (:data:`RECORDED_DEFAULTS`), so that re-running
    the controllers on an old recording (``swarm verify``) runs the controllers that made it.

    Parameters
    ----------
    data : Mapping or str
        The recorded scenario: its TOML text, or the config message's map.
    source : str
        Where it came from (for messages).

    Returns
    -------
    Scenario

    Raises
    ------
    ScenarioError
        As :func:`~swarm_runtime.scenario.scenario_from_toml` / :func:`scenario_from_map`.
    """
    if isinstance(data, str):
        data = loads_toml(data, source)
    filled = dict(data)
    for table, defaults in RECORDED_DEFAULTS.items():
        section = filled.get(table, {})
        if isinstance(section, Mapping):
            filled[table] = {**defaults, **section}
    return scenario_from_map(filled, source)
