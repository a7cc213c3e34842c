"""Which backend a hardware file's ``kind`` names, and building it: the one place that knows the backends.

qpsolvers-style, lazily: :data:`SOURCES` and :data:`SINKS` map each kind to the dotted path of its backend
class (``module:Class``, with a ``from_config(hw)`` class method); the module is imported only when that
kind is built, so an optional extra (cflib for ``crazyflie``) is needed only by the files that fly it. A
kind that is unknown, or whose backend cannot be imported, raises :class:`~.base.HardwareError`: ``sink
'crazyflie': unknown or not installed: No module named 'cflib'; available: ...``.

Imports run one way: the CLI and the world -> this registry -> the backends (``mocap``, ``mavlink``,
``crazyflie``) -> the leaves (``base``, ``conversions``, ``config``'s types). The hardware file
(:mod:`.config`) imports no backend and not this module.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from .base import CommandSink, DryRunSink, HardwareError, PoseSource

if TYPE_CHECKING:
    from swarm_runtime.scenario import Scenario

    from .config import HardwareConfig

__all__ = ["SINKS", "SOURCES", "available", "backend", "build_sink", "build_source"]

#: ``[source] kind`` -> its backend class.
SOURCES: dict[str, str] = {
    "mocap": "swarm_runtime.hardware.mocap:MocapSource",
    "mavlink": "swarm_runtime.hardware.mavlink:MavlinkVehicles",
}
#: ``[sink] kind`` -> its backend class.
SINKS: dict[str, str] = {
    "mavlink": "swarm_runtime.hardware.mavlink:MavlinkVehicles",
    "crazyflie": "swarm_runtime.hardware.crazyflie:CrazyflieSink",
}


def backend(role: str, kind: str) -> Any:
    """The backend class of a ``source`` or ``sink`` kind, imported now.

    Raises
    ------
    HardwareError
        ``<role> '<kind>': unknown or not installed: <why>; available: <the kinds that import>``.
    """
    table = SOURCES if role == "source" else SINKS
    path = table.get(kind)
    try:
        if path is None:
            raise ImportError(f"no {role} kind {kind!r}")
        module, _, name = path.partition(":")
        return getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError) as exc:
        raise HardwareError(
            f"{role} {kind!r}: unknown or not installed: {exc}; available: {', '.join(available(role))}"
        ) from None


def available(role: str) -> list[str]:
    """The ``source`` or ``sink`` kinds whose backend imports here (an optional extra may be missing)."""
    table = SOURCES if role == "source" else SINKS
    out = []
    for kind, path in table.items():
        try:
            importlib.import_module(path.partition(":")[0])
        except ImportError:
            continue
        out.append(kind)
    return out


def build_source(hw: HardwareConfig, scenario: Scenario | None = None) -> PoseSource:
    """The pose source the file names, for its drones (not started).

    Raises
    ------
    ScenarioError
        As :meth:`~.config.HardwareConfig.check_against`, when a scenario is given.
    HardwareError
        Its backend is unknown or not installed.
    """
    if scenario is not None:
        hw.check_against(scenario)
    return backend("source", hw.source.kind).from_config(hw)


def build_sink(
    hw: HardwareConfig,
    scenario: Scenario | None = None,
    source: PoseSource | None = None,
    *,
    dry_run: bool = False,
) -> CommandSink:
    """The command sink the file names (not started).

    When the source is already an object of the sink's backend (MAVLink vehicles as both), the source
    itself is returned: one connection per vehicle serves both. With ``dry_run`` a
    :class:`~.base.DryRunSink` (nothing is sent; a mavlink source still sends its ground-station
    HEARTBEAT, which it needs to hear the vehicles).

    Raises
    ------
    ScenarioError
        As :meth:`~.config.HardwareConfig.check_against`, when a scenario is given.
    HardwareError
        Its backend is unknown or not installed.
    """
    if scenario is not None:
        hw.check_against(scenario)
    if dry_run:
        return DryRunSink(hw.drone_ids)
    cls = backend("sink", hw.sink.kind)
    if isinstance(source, cls):
        return source
    return cls.from_config(hw)
