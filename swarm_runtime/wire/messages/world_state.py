"""The world/state message: ground truth of a tick (poses and directed detection edges)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from swarm_runtime.wire.messages.codec import (
    _check_finite,
    _f,
    _float,
    _get,
    _int,
    _list,
    _pack,
    _stamp,
    unpack,
)


@dataclass(frozen=True)
class WorldState:
    """Ground truth of tick ``tick``: poses and directed detection edges ``(i, j)`` (i detects j)."""

    tick: int
    t: float
    poses: tuple[tuple[int, float, float, float], ...]
    edges: tuple[tuple[int, int], ...]
    extra: dict[str, Any] = field(default_factory=dict)


def encode_world_state(msg: WorldState) -> bytes:
    """Encode a world/state message (``extra`` keys are merged in, e.g. the world's counters)."""
    body: dict[str, Any] = dict(msg.extra)
    body.update(
        {
            "tick": int(msg.tick),
            "t": _f(msg.t),
            "poses": [[int(i), _f(x), _f(y), _f(th)] for i, x, y, th in msg.poses],
            "edges": [[int(i), int(j)] for i, j in msg.edges],
        }
    )
    return _pack(body)


def world_state_from_map(obj: dict[str, Any]) -> WorldState:
    """Validate a decoded world/state map."""
    kind = "world_state"
    tick, t = _stamp(kind, obj)
    poses = []
    for n, item in enumerate(_list(kind, _get(kind, obj, "poses"), "poses")):
        row = _list(kind, item, f"poses[{n}]", 4)
        poses.append(
            (_int(kind, row[0], f"poses[{n}][0]", minimum=0),)
            + tuple(_float(kind, v, f"poses[{n}][{k + 1}]") for k, v in enumerate(row[1:]))
        )
    edges = []
    for n, item in enumerate(_list(kind, _get(kind, obj, "edges"), "edges")):
        row = _list(kind, item, f"edges[{n}]", 2)
        edges.append((_int(kind, row[0], f"edges[{n}][0]", 0), _int(kind, row[1], f"edges[{n}][1]", 0)))
    extra = {k: v for k, v in obj.items() if k not in ("tick", "t", "poses", "edges")}
    _check_finite(kind, extra)
    return WorldState(tick, t, tuple(poses), tuple(edges), extra)  # type: ignore[arg-type]


def decode_world_state(payload: bytes | bytearray | memoryview) -> WorldState:
    """Decode and validate a world/state payload; raise :class:`DecodeError` on any defect."""
    return world_state_from_map(unpack("world_state", payload))
