"""The hardware mode's messages: the supervisor's decisions (world/events), the raw poses received
(world/poses) and the operator's requests (world/ctl)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from swarm_runtime.errors import DecodeError
from swarm_runtime.wire.messages.codec import _f, _float, _get, _int, _list, _pack, _stamp, _str, unpack

#: Operator requests on ``world/ctl``: land everyone, or motors off now.
CTL_COMMANDS = ("stop", "estop")


@dataclass(frozen=True)
class WorldEvent:
    """One decision of the world's safety supervisor (hardware mode, ``world/events``).

    ``kind`` says what (``phase``, ``land``, ``hold``, ``landed``, ``estop``, ``reject``, ``request``,
    ``preflight``), ``phase`` the flight's phase after it, ``drones`` whom it concerns (empty: the whole
    flight), ``reason`` why, in words.
    """

    tick: int
    t: float
    kind: str
    phase: str
    drones: tuple[int, ...]
    reason: str


@dataclass(frozen=True)
class PoseReport:
    """The raw poses the world received, as of tick ``tick`` (hardware mode, ``world/poses``).

    ``poses`` rows are ``(id, x, y, theta, age)`` in the room frame, age in s at the tick; ``heights``
    ``(id, z)`` for the drones whose source measures a height; ``source`` the pose source's name.
    """

    tick: int
    t: float
    source: str
    poses: tuple[tuple[int, float, float, float, float], ...]
    heights: tuple[tuple[int, float], ...] = ()


def encode_world_event(msg: WorldEvent) -> bytes:
    """Encode a world/events message."""
    return _pack(
        {
            "tick": int(msg.tick),
            "t": _f(msg.t),
            "kind": str(msg.kind),
            "phase": str(msg.phase),
            "drones": [int(i) for i in msg.drones],
            "reason": str(msg.reason),
        }
    )


def encode_pose_report(msg: PoseReport) -> bytes:
    """Encode a world/poses message."""
    return _pack(
        {
            "tick": int(msg.tick),
            "t": _f(msg.t),
            "source": str(msg.source),
            "poses": [[int(i), _f(x), _f(y), _f(th), _f(age)] for i, x, y, th, age in msg.poses],
            "z": [[int(i), _f(z)] for i, z in msg.heights],
        }
    )


def encode_ctl(cmd: str) -> bytes:
    """Encode a world/ctl request (``"stop"`` or ``"estop"``)."""
    if cmd not in CTL_COMMANDS:
        raise ValueError(f"ctl cmd must be one of {CTL_COMMANDS}, got {cmd!r}")
    return _pack({"cmd": cmd})


def world_event_from_map(obj: dict[str, Any]) -> WorldEvent:
    """Validate a decoded world/events map."""
    kind = "world_events"
    tick, t = _stamp(kind, obj)
    drones = tuple(
        _int(kind, j, f"drones[{n}]", minimum=0)
        for n, j in enumerate(_list(kind, _get(kind, obj, "drones"), "drones"))
    )
    return WorldEvent(
        tick,
        t,
        _str(kind, _get(kind, obj, "kind"), "kind", 64),
        _str(kind, _get(kind, obj, "phase"), "phase", 64),
        drones,
        _str(kind, _get(kind, obj, "reason"), "reason"),
    )


def pose_report_from_map(obj: dict[str, Any]) -> PoseReport:
    """Validate a decoded world/poses map."""
    kind = "world_poses"
    tick, t = _stamp(kind, obj)
    source = _str(kind, _get(kind, obj, "source"), "source", 64)
    poses = []
    for n, item in enumerate(_list(kind, _get(kind, obj, "poses"), "poses")):
        row = _list(kind, item, f"poses[{n}]", 5)
        poses.append(
            (_int(kind, row[0], f"poses[{n}][0]", minimum=0),)
            + tuple(_float(kind, v, f"poses[{n}][{k + 1}]") for k, v in enumerate(row[1:]))
        )
    heights = []
    for n, item in enumerate(_list(kind, obj.get("z", []), "z")):
        row = _list(kind, item, f"z[{n}]", 2)
        heights.append((_int(kind, row[0], f"z[{n}][0]", minimum=0), _float(kind, row[1], f"z[{n}][1]")))
    return PoseReport(tick, t, source, tuple(poses), tuple(heights))  # type: ignore[arg-type]


def ctl_from_map(obj: dict[str, Any]) -> str:
    """Validate a decoded world/ctl map; return its command (``"stop"`` or ``"estop"``)."""
    cmd = _get("world_ctl", obj, "cmd")
    if cmd not in CTL_COMMANDS:
        raise DecodeError("world_ctl", f"unknown command {cmd!r}; one of {', '.join(CTL_COMMANDS)}", "cmd")
    return cmd


def decode_world_event(payload: bytes | bytearray | memoryview) -> WorldEvent:
    """Decode and validate a world/events payload; raise :class:`DecodeError` on any defect."""
    return world_event_from_map(unpack("world_events", payload))


def decode_pose_report(payload: bytes | bytearray | memoryview) -> PoseReport:
    """Decode and validate a world/poses payload; raise :class:`DecodeError` on any defect."""
    return pose_report_from_map(unpack("world_poses", payload))


def decode_ctl(payload: bytes | bytearray | memoryview) -> str:
    """Decode and validate a world/ctl payload; return ``"stop"`` or ``"estop"``."""
    return ctl_from_map(unpack("world_ctl", payload))
