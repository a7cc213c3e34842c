"""The config message: the resolved scenario as a map (validated later by :mod:`swarm_runtime.scenario`)."""

from __future__ import annotations

from typing import Any

from swarm_runtime.wire.messages.codec import _pack, unpack


def encode_config(scenario_map: dict[str, Any]) -> bytes:
    """Encode the config message (the resolved scenario as a map)."""
    return _pack(scenario_map)


def decode_config(payload: bytes | bytearray | memoryview) -> dict[str, Any]:
    """Decode a config payload into the scenario map (validated later by :mod:`scenario`)."""
    return unpack("config", payload)
