"""The detections message: what one drone senses at a tick."""

from __future__ import annotations

from typing import Any

from swarm_runtime.control.types import Detections
from swarm_runtime.errors import DecodeError
from swarm_runtime.wire.messages.codec import _f, _float, _get, _int, _list, _pack, _stamp, _vec, unpack
from swarm_runtime.wire.messages.fast import _fast_detections


def encode_detections(msg: Detections) -> bytes:
    """Encode a detections message (``captured`` / ``proximity_captured`` / ``twist`` only when set)."""
    obj = {
        "tick": int(msg.tick),
        "t": _f(msg.t),
        "pose": [_f(v) for v in msg.pose],
        "neighbors": [[int(j), _f(x), _f(y)] for j, x, y in msg.neighbors],
        "proximity": [[int(j), _f(x), _f(y)] for j, x, y in msg.proximity],
    }
    if msg.captured is not None:
        obj["captured"] = int(msg.captured)
    if msg.proximity_captured is not None:
        obj["proximity_captured"] = int(msg.proximity_captured)
    if msg.twist is not None:
        obj["twist"] = [_f(v) for v in msg.twist]
    return _pack(obj)


def detections_from_map(obj: dict[str, Any]) -> Detections:
    """Validate a decoded detections map."""
    fast = _fast_detections(obj)
    return fast if fast is not None else _checked_detections_from_map(obj)


def _checked_detections_from_map(obj: dict[str, Any]) -> Detections:
    kind = "detections"
    tick, t = _stamp(kind, obj)
    pose = _vec(kind, _get(kind, obj, "pose"), "pose", 3)
    neighbors = _body_points(kind, _get(kind, obj, "neighbors"), "neighbors")
    # Recordings from before the proximity sensor have no such field: nothing sensed.
    proximity = _body_points(kind, obj["proximity"], "proximity") if "proximity" in obj else ()
    # A sensor model's frame ticks: absent with perfect sensing (and in older recordings), no later than now.
    captured = [
        None if key not in obj else _int(kind, obj[key], key, 0) for key in ("captured", "proximity_captured")
    ]
    for key, value in zip(("captured", "proximity_captured"), captured, strict=True):
        if value is not None and value > tick:
            raise DecodeError(kind, f"frame captured at tick {value}, after the message's tick {tick}", key)
    # The drone's measured twist: absent with the kinematic plant and in older recordings.
    twist = _vec(kind, obj["twist"], "twist", 3) if "twist" in obj else None
    return Detections(tick, t, pose, neighbors, proximity, *captured, twist)  # type: ignore[arg-type]


def _body_points(kind: str, value: Any, name: str) -> tuple[tuple[int, float, float], ...]:
    """A list of ``[id, x, y]`` body-frame points."""
    out = []
    for n, item in enumerate(_list(kind, value, name)):
        row = _list(kind, item, f"{name}[{n}]", 3)
        out.append(
            (
                _int(kind, row[0], f"{name}[{n}][0]", minimum=0),
                _float(kind, row[1], f"{name}[{n}][1]"),
                _float(kind, row[2], f"{name}[{n}][2]"),
            )
        )
    return tuple(out)


def decode_detections(payload: bytes | bytearray | memoryview) -> Detections:
    """Decode and validate a detections payload; raise :class:`DecodeError` on any defect."""
    return detections_from_map(unpack("detections", payload))
