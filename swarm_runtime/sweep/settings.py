"""``swarm sweep --set KEY=VALUE``: settings applied to every run of a sweep, after its variant and level."""

from __future__ import annotations

import dataclasses

from swarm_runtime.errors import ScenarioError
from swarm_runtime.scenario import scenario_from_map
from swarm_runtime.scenario.overrides import Setting

from .spec import SWEEP_OWNED, Sweep

__all__ = ["with_settings"]


def with_settings(sweep: Sweep, settings: tuple[Setting, ...] | list[Setting]) -> Sweep:
    """``sweep`` with ``--set`` settings applied to every run (after its variant and level), each variant at
    each level checked by the scenario validator.

    Raises
    ------
    ScenarioError
        Naming the key, when a setting is bad for some variant or level (which is said), or sets a field
        the sweep owns (``name``, ``seed``, ``drones``, ``description``).
    """
    settings = tuple(settings)
    if not settings:
        return sweep
    for setting in settings:
        top = setting.key.split(".")[0].split("[")[0]
        if top in SWEEP_OWNED:
            raise ScenarioError(setting.key, f"the sweep sets {top} for each run (from --set {setting.text})")
    out = dataclasses.replace(sweep, settings=sweep.settings + settings)
    room = out.room
    centre = (sum(p[0] for p in room) / len(room), sum(p[1] for p in room) / len(room))
    given = " ".join(s.text for s in settings)
    for vname in out.variants:
        for level in out.level_names:
            where = f"variant {vname}" + (f", level {level}" if level else "")
            try:
                trial = {**out._base_map(vname, level), "name": "probe"}
                scenario_from_map({**trial, "drones": [{"id": 0, "pose": [*centre, 0.0]}]})
            except ScenarioError as exc:
                raise ScenarioError(exc.field, f"{exc.reason} (from --set {given}, in {where})") from None
    return out
