"""The wire format of DESIGN.md: msgpack maps, validated on decode; the only module that knows msgpack.

Every message is a map with ``tick`` (int) and ``t`` (sim time, s). Floats are float64. Decoding never
lets a non-finite number, a wrong type or a missing field through: it raises :class:`DecodeError`
naming the field, and the caller logs and drops the sample.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import msgpack

from swarm_runtime.control.types import Command, Detections, QpReport
from swarm_runtime.errors import DecodeError

#: QP status values of the cmd message.
QP_STATUSES = ("optimal", "unconstrained", "relaxed", "hold")

#: Upper bound on list lengths accepted on the wire (a hostile payload cannot make us allocate more).
MAX_ITEMS = 4096
#: Upper bound on payload size accepted on the wire, bytes.
MAX_PAYLOAD = 4 * 1024 * 1024


@dataclass(frozen=True)
class WorldState:
    """Ground truth of tick ``tick``: poses and directed detection edges ``(i, j)`` (i detects j)."""

    tick: int
    t: float
    poses: tuple[tuple[int, float, float, float], ...]
    edges: tuple[tuple[int, int], ...]
    extra: dict[str, Any] = field(default_factory=dict)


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


# ---------------------------------------------------------------------------------------------- encode


def _pack(obj: dict[str, Any]) -> bytes:
    return msgpack.packb(obj, use_bin_type=True)


def _f(x: float) -> float:
    return float(x)


def encode_detections(msg: Detections) -> bytes:
    """Encode a detections message (``captured`` / ``proximity_captured`` only when set)."""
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
    return _pack(obj)


def cmd_to_map(msg: Command) -> dict[str, Any]:
    """The cmd message as a plain map (what goes on the wire); ``qp.inputs`` only with tracks."""
    out = {
        "tick": int(msg.tick),
        "t": _f(msg.t),
        "u": [_f(v) for v in msg.u],
        "u_des": [_f(v) for v in msg.u_des],
        "qp": {
            "status": str(msg.qp.status),
            "solve_us": _f(msg.qp.solve_us),
            "used": [int(j) for j in msg.qp.used],
            "h": [[int(row[0]), *map(_f, row[1:])] for row in msg.qp.h],  # h1-h3, and h4 with the range row
            "proximity": [int(j) for j in msg.qp.proximity],
            "slack": {"fov": _f(msg.qp.slack_fov), "distance": _f(msg.qp.slack_distance)},
        },
    }
    if msg.qp.inputs is not None:
        out["qp"]["inputs"] = [[int(row[0]), *(_f(v) for v in row[1:])] for row in msg.qp.inputs]
    return out


def encode_cmd(msg: Command) -> bytes:
    """Encode a cmd message."""
    return _pack(cmd_to_map(msg))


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


def encode_config(scenario_map: dict[str, Any]) -> bytes:
    """Encode the config message (the resolved scenario as a map)."""
    return _pack(scenario_map)


# ---------------------------------------------------------------------------------------------- decode


def unpack(kind: str, payload: bytes | bytearray | memoryview) -> dict[str, Any]:
    """msgpack-decode ``payload`` into a map, or raise :class:`DecodeError`."""
    data = bytes(payload)
    if len(data) > MAX_PAYLOAD:
        raise DecodeError(kind, f"payload of {len(data)} bytes exceeds {MAX_PAYLOAD}")
    try:
        obj = msgpack.unpackb(
            data, raw=False, strict_map_key=False, max_array_len=MAX_ITEMS * 4, max_map_len=MAX_ITEMS
        )
    except Exception as exc:  # msgpack raises several unrelated types on garbage
        raise DecodeError(kind, f"not msgpack ({type(exc).__name__}: {exc})") from None
    if not isinstance(obj, dict):
        raise DecodeError(kind, f"expected a map, got {type(obj).__name__}")
    return obj


def _get(kind: str, obj: dict[str, Any], name: str, where: str | None = None) -> Any:
    if name not in obj:
        raise DecodeError(kind, "missing field", where or name)
    return obj[name]


def _int(kind: str, value: Any, name: str, minimum: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise DecodeError(kind, f"expected int, got {type(value).__name__}", name)
    if minimum is not None and value < minimum:
        raise DecodeError(kind, f"must be >= {minimum}, got {value}", name)
    if abs(value) > 2**62:
        raise DecodeError(kind, "integer out of range", name)
    return value


def _float(kind: str, value: Any, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise DecodeError(kind, f"expected a number, got {type(value).__name__}", name)
    out = float(value)
    if not math.isfinite(out):
        raise DecodeError(kind, f"non-finite number {out}", name)
    return out


def _list(kind: str, value: Any, name: str, length: int | None = None) -> list[Any]:
    if not isinstance(value, list | tuple):
        raise DecodeError(kind, f"expected a list, got {type(value).__name__}", name)
    if length is not None and len(value) != length:
        raise DecodeError(kind, f"expected {length} items, got {len(value)}", name)
    if len(value) > MAX_ITEMS:
        raise DecodeError(kind, f"{len(value)} items exceed {MAX_ITEMS}", name)
    return list(value)


def _vec(kind: str, value: Any, name: str, length: int) -> tuple[float, ...]:
    return tuple(_float(kind, v, f"{name}[{i}]") for i, v in enumerate(_list(kind, value, name, length)))


def _stamp(kind: str, obj: dict[str, Any]) -> tuple[int, float]:
    tick = _int(kind, _get(kind, obj, "tick"), "tick", minimum=0)
    t = _float(kind, _get(kind, obj, "t"), "t")
    if t < 0:
        raise DecodeError(kind, f"must be >= 0, got {t}", "t")
    return tick, t


def _check_finite(kind: str, extra: dict[Any, Any]) -> None:
    """Reject a non-finite float anywhere inside the pass-through fields (iteratively: no recursion limit)."""
    stack: list[tuple[str, Any]] = [(str(k), v) for k, v in extra.items()]
    while stack:
        where, value = stack.pop()
        if isinstance(value, float) and not math.isfinite(value):
            raise DecodeError(kind, f"non-finite number {value}", where)
        if isinstance(value, list | tuple):
            stack.extend((f"{where}[{i}]", v) for i, v in enumerate(value))
        elif isinstance(value, dict):
            stack.extend((f"{where}.{k}", v) for k, v in value.items())


def detections_from_map(obj: dict[str, Any]) -> Detections:
    """Validate a decoded detections map."""
    fast = _fast_detections(obj)
    return fast if fast is not None else _checked_detections_from_map(obj)


def _fast_detections(obj: dict[str, Any]) -> Detections | None:
    """The shapes an encoder writes, exact types only (see the fast paths below); else None."""
    tick, t, pose = obj.get("tick"), _fast_float(obj.get("t")), _fast_vec3(obj.get("pose"))
    if not _fast_id(tick) or t is None or t < 0.0 or pose is None:
        return None
    neighbors = _fast_points(obj.get("neighbors"))
    proximity = _fast_points(obj["proximity"]) if "proximity" in obj else ()
    if neighbors is None or proximity is None:
        return None
    if "captured" in obj or "proximity_captured" in obj:  # a sensor model's frame ticks: the checked path
        return None
    return Detections(tick, t, pose, neighbors, proximity)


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
    return Detections(tick, t, pose, neighbors, proximity, *captured)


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


# The fast paths below accept a subset of what the checked decoders accept (exact types, the shapes an
# encoder writes) and give the same value for it; anything else goes to the checked decoder, which is the
# one that names the defect. The world decodes N commands a tick: the checked path's per-field names
# (f-strings built whether or not they are needed) were most of its cost.
_INT_LIMIT = 2**62
_NO_SLACK = {"fov": 0.0, "distance": 0.0}


def _fast_float(v: Any) -> float | None:
    t = type(v)
    if t is float:
        return v if v - v == 0.0 else None  # inf - inf and nan - nan are nan
    if t is int:
        return float(v)  # msgpack integers are within 64 bits: always a finite float
    return None


def _fast_vec3(v: Any) -> tuple[float, float, float] | None:
    if type(v) is not list or len(v) != 3:
        return None
    a, b, c = _fast_float(v[0]), _fast_float(v[1]), _fast_float(v[2])
    if a is None or b is None or c is None:
        return None
    return (a, b, c)


def _fast_id(v: Any) -> bool:
    return type(v) is int and 0 <= v <= _INT_LIMIT


def _fast_points(v: Any) -> tuple[tuple[int, float, float], ...] | None:
    if type(v) is not list or len(v) > MAX_ITEMS:
        return None
    out = []
    for row in v:
        if type(row) is not list or len(row) != 3 or not _fast_id(row[0]):
            return None
        x, y = _fast_float(row[1]), _fast_float(row[2])
        if x is None or y is None:
            return None
        out.append((row[0], x, y))
    return tuple(out)


def _fast_cmd(obj: dict[str, Any]) -> Command | None:
    tick, t, qp = obj.get("tick"), _fast_float(obj.get("t")), obj.get("qp")
    if not _fast_id(tick) or t is None or t < 0.0 or type(qp) is not dict:
        return None
    u, u_des = _fast_vec3(obj.get("u")), _fast_vec3(obj.get("u_des"))
    status, solve_us = qp.get("status"), _fast_float(qp.get("solve_us"))
    used, h = qp.get("used"), qp.get("h")
    if u is None or u_des is None or solve_us is None or type(status) is not str or status not in QP_STATUSES:
        return None
    if "inputs" in qp:  # tracks' row inputs: the checked path
        return None
    if type(used) is not list or type(h) is not list or len(used) > MAX_ITEMS or len(h) > MAX_ITEMS:
        return None
    if not all(_fast_id(j) for j in used):
        return None
    rows = []
    for row in h:
        if type(row) is not list or not 4 <= len(row) <= 5 or not _fast_id(row[0]):
            return None
        values = tuple(_fast_float(v) for v in row[1:])  # h1, h2, h3 (and h4 with the range row)
        if None in values:
            return None
        rows.append((row[0], *values))
    # The proximity sensor's fields: absent in older recordings (nothing sensed, nothing loosened).
    proximity, slack = qp.get("proximity", []), qp.get("slack", _NO_SLACK)
    if type(proximity) is not list or len(proximity) > MAX_ITEMS or not all(_fast_id(j) for j in proximity):
        return None
    if type(slack) is not dict or len(slack) != 2:
        return None
    slack_fov, slack_distance = _fast_float(slack.get("fov")), _fast_float(slack.get("distance"))
    if slack_fov is None or slack_distance is None or slack_fov < 0.0 or slack_distance < 0.0:
        return None
    report = QpReport(status, solve_us, tuple(used), tuple(rows), tuple(proximity), slack_fov, slack_distance)
    return Command(tick, t, u, u_des, report)


def cmd_from_map(obj: dict[str, Any]) -> Command:
    """Validate a decoded cmd map."""
    fast = _fast_cmd(obj)
    return fast if fast is not None else _checked_cmd_from_map(obj)


def _checked_cmd_from_map(obj: dict[str, Any]) -> Command:
    kind = "cmd"
    tick, t = _stamp(kind, obj)
    u = _vec(kind, _get(kind, obj, "u"), "u", 3)
    u_des = _vec(kind, _get(kind, obj, "u_des"), "u_des", 3)
    qp = _get(kind, obj, "qp")
    if not isinstance(qp, dict):
        raise DecodeError(kind, f"expected a map, got {type(qp).__name__}", "qp")
    status = _get(kind, qp, "status", "qp.status")
    if status not in QP_STATUSES:
        raise DecodeError(kind, f"unknown status {status!r}", "qp.status")
    solve_us = _float(kind, _get(kind, qp, "solve_us", "qp.solve_us"), "qp.solve_us")
    used = tuple(
        _int(kind, j, f"qp.used[{n}]", minimum=0)
        for n, j in enumerate(_list(kind, _get(kind, qp, "used", "qp.used"), "qp.used"))
    )
    h = []
    for n, item in enumerate(_list(kind, _get(kind, qp, "h", "qp.h"), "qp.h")):
        row = _list(kind, item, f"qp.h[{n}]")
        if not 4 <= len(row) <= 5:  # [id, h1, h2, h3], and h4 with the range row
            raise DecodeError(kind, f"expected 4 or 5 items, got {len(row)}", f"qp.h[{n}]")
        h.append(
            (_int(kind, row[0], f"qp.h[{n}][0]", minimum=0),)
            + tuple(_float(kind, v, f"qp.h[{n}][{k + 1}]") for k, v in enumerate(row[1:]))
        )
    # Absent in recordings from before the proximity sensor: nothing sensed, nothing loosened.
    proximity = tuple(
        _int(kind, j, f"qp.proximity[{n}]", minimum=0)
        for n, j in enumerate(_list(kind, qp.get("proximity", []), "qp.proximity"))
    )
    slack = qp.get("slack", _NO_SLACK)
    if not isinstance(slack, dict):
        raise DecodeError(kind, f"expected a map, got {type(slack).__name__}", "qp.slack")
    slacks = []
    for name in ("fov", "distance"):
        value = _float(kind, _get(kind, slack, name, f"qp.slack.{name}"), f"qp.slack.{name}")
        if value < 0.0:
            raise DecodeError(kind, f"must be >= 0, got {value}", f"qp.slack.{name}")
        slacks.append(value)
    inputs = _qp_inputs(kind, qp["inputs"]) if "inputs" in qp else None
    report = QpReport(status, solve_us, used, tuple(h), proximity, slacks[0], slacks[1], inputs)  # type: ignore[arg-type]
    return Command(tick, t, u, u_des, report)


def _qp_inputs(kind: str, value: Any) -> tuple[tuple[int, float, float, float, float, float, float], ...]:
    """``qp.inputs``: ``[id, x, y, r, vx, vy, e]`` rows, finite, ``r >= 0`` and ``e >= 0``."""
    rows = []
    for n, item in enumerate(_list(kind, value, "qp.inputs")):
        row = _list(kind, item, f"qp.inputs[{n}]", 7)
        j = _int(kind, row[0], f"qp.inputs[{n}][0]", minimum=0)
        x, y, r, vx, vy, e = (_float(kind, v, f"qp.inputs[{n}][{k + 1}]") for k, v in enumerate(row[1:]))
        for k, v in ((3, r), (6, e)):
            if v < 0.0:
                raise DecodeError(kind, f"must be >= 0, got {v}", f"qp.inputs[{n}][{k}]")
        rows.append((j, x, y, r, vx, vy, e))
    return tuple(rows)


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


def _str(kind: str, value: Any, name: str, max_len: int = 4096) -> str:
    if not isinstance(value, str):
        raise DecodeError(kind, f"expected a string, got {type(value).__name__}", name)
    if len(value) > max_len:
        raise DecodeError(kind, f"string of {len(value)} characters exceeds {max_len}", name)
    return value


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


def decode_detections(payload: bytes | bytearray | memoryview) -> Detections:
    """Decode and validate a detections payload; raise :class:`DecodeError` on any defect."""
    return detections_from_map(unpack("detections", payload))


def decode_cmd(payload: bytes | bytearray | memoryview) -> Command:
    """Decode and validate a cmd payload; raise :class:`DecodeError` on any defect."""
    return cmd_from_map(unpack("cmd", payload))


def decode_world_state(payload: bytes | bytearray | memoryview) -> WorldState:
    """Decode and validate a world/state payload; raise :class:`DecodeError` on any defect."""
    return world_state_from_map(unpack("world_state", payload))


def decode_config(payload: bytes | bytearray | memoryview) -> dict[str, Any]:
    """Decode a config payload into the scenario map (validated later by :mod:`scenario`)."""
    return unpack("config", payload)


# ------------------------------------------------------------------------- the round trip, without bytes
# What ``decode_x(encode_x(msg))`` gives, for a process that makes a message and reads it back itself (the
# sweep engine, each message of every tick). msgpack float64 is lossless and the decoders return the very
# values they were given, so a message whose every field already has the type and range a decoder returns
# (exact ``int`` / ``float`` / ``str`` / ``tuple``, finite, within the limits) comes back equal to itself,
# with the same types. These return it as it is, or None when they cannot tell: then the caller takes the
# real round trip, which raises DecodeError where the wire would. tests/test_messages.py checks both
# against the real round trip.


def _plain_id(v: Any) -> bool:
    return type(v) is int and 0 <= v <= _INT_LIMIT


def _plain_floats(values: Any, length: int) -> bool:
    if type(values) is not tuple or len(values) != length:
        return False
    for v in values:  # noqa: SIM110 - a loop: all() over a generator costs twice as much here
        if type(v) is not float or v - v:  # v - v is 0.0 when finite, nan for inf and nan
            return False
    return True


def _plain_stamp(tick: Any, t: Any) -> bool:
    return _plain_id(tick) and type(t) is float and t - t == 0.0 and t >= 0.0


def _plain_points(points: Any, width: int) -> bool:
    """A tuple of ``(id, float, ..., float)`` tuples of ``width`` (3, 4 or 5) items (unrolled: this runs for
    every message of every tick)."""
    if type(points) is not tuple or len(points) > MAX_ITEMS:
        return False
    float_ = float
    for item in points:
        if type(item) is not tuple or len(item) != width:
            return False
        if width == 3:
            j, x, y = item
            z = 0.0
        elif width == 4:
            j, x, y, z = item
        else:  # an h entry with the range row: (id, h1, h2, h3, h4)
            j, x, y, z, w = item
            if type(w) is not float_ or w - w:
                return False
        if type(j) is not int or type(x) is not float_ or type(y) is not float_ or type(z) is not float_:
            return False
        if not 0 <= j <= _INT_LIMIT or x - x or y - y or z - z:
            return False
    return True


def _plain_ids(ids: Any) -> bool:
    return type(ids) is tuple and len(ids) <= MAX_ITEMS and all(_plain_id(j) for j in ids)


def lossless_detections(msg: Detections) -> Detections | None:
    """``msg`` if ``decode_detections(encode_detections(msg))`` is equal to it with the same types, else None."""
    if (
        type(msg) is Detections
        and _plain_stamp(msg.tick, msg.t)
        and _plain_floats(msg.pose, 3)
        and _plain_points(msg.neighbors, 3)
        and _plain_points(msg.proximity, 3)
        and _plain_captured(msg.captured, msg.tick)
        and _plain_captured(msg.proximity_captured, msg.tick)
    ):
        return msg
    return None


def _plain_captured(captured: Any, tick: int) -> bool:
    """A frame's capture tick as the decoder gives it back: absent, or an int no later than the message."""
    return captured is None or (_plain_id(captured) and captured <= tick)


def lossless_cmd(msg: Command) -> Command | None:
    """``msg`` if ``decode_cmd(encode_cmd(msg))`` is equal to it with the same types, else None."""
    qp = msg.qp
    if not (
        type(msg) is Command
        and type(qp) is QpReport
        and _plain_stamp(msg.tick, msg.t)
        and _plain_floats(msg.u, 3)
        and _plain_floats(msg.u_des, 3)
        and type(qp.status) is str
        and qp.status in QP_STATUSES
        and type(qp.solve_us) is float
        and qp.solve_us - qp.solve_us == 0.0
        and _plain_ids(qp.used)
        and (_plain_points(qp.h, 4) or _plain_points(qp.h, 5))
        and _plain_ids(qp.proximity)
    ):
        return None
    fov, distance = qp.slack_fov, qp.slack_distance
    if (
        type(fov) is not float
        or type(distance) is not float
        or not (0.0 <= fov < math.inf and 0.0 <= distance < math.inf)
    ):
        return None
    if qp.inputs is not None and not _plain_inputs(qp.inputs):
        return None
    return msg


def _plain_inputs(rows: Any) -> bool:
    """``qp.inputs`` as the decoder gives it back: a tuple of ``(id, x, y, r, vx, vy, e)`` tuples, every value
    a finite float of the right type, ``r`` and ``e`` not negative."""
    if type(rows) is not tuple or len(rows) > MAX_ITEMS:
        return False
    for row in rows:
        if type(row) is not tuple or len(row) != 7 or not _plain_id(row[0]):
            return False
        for v in row[1:]:
            if type(v) is not float or v - v:
                return False
        if row[3] < 0.0 or row[6] < 0.0:
            return False
    return True


def _plain_extra(value: Any) -> bool:
    """An ``extra`` value that msgpack gives back as it is: an int, a finite float, a short str, or a list
    of those (a tuple would come back a list)."""
    kind = type(value)
    if kind is int:
        return abs(value) <= _INT_LIMIT
    if kind is float:
        return value - value == 0.0
    if kind is str:
        return len(value) <= 256
    if kind is list:
        return len(value) <= MAX_ITEMS and all(type(v) is not list and _plain_extra(v) for v in value)
    return False


def lossless_world_state(msg: WorldState) -> WorldState | None:
    """``msg`` if ``decode_world_state(encode_world_state(msg))`` is equal to it with the same types, else
    None (``extra`` must be a dict of str keys other than the message's own fields, with plain values)."""
    if not (
        type(msg) is WorldState
        and _plain_stamp(msg.tick, msg.t)
        and _plain_points(msg.poses, 4)
        and type(msg.edges) is tuple
        and len(msg.edges) <= MAX_ITEMS
        and type(msg.extra) is dict
        and len(msg.extra) <= 64
    ):
        return None
    for edge in msg.edges:
        if type(edge) is not tuple or len(edge) != 2 or not (_plain_id(edge[0]) and _plain_id(edge[1])):
            return None
    for key, value in msg.extra.items():
        if type(key) is not str or key in ("tick", "t", "poses", "edges") or len(key) > 256:
            return None
        if not _plain_extra(value):
            return None
    return msg


DECODERS = {
    "detections": decode_detections,
    "cmd": decode_cmd,
    "world_state": decode_world_state,
    "config": decode_config,
    "world_events": decode_world_event,
    "world_poses": decode_pose_report,
    "world_ctl": decode_ctl,
}


def decode(kind: str, payload: bytes | bytearray | memoryview) -> Any:
    """Decode a payload of message kind ``kind`` (``detections``, ``cmd``, ``world_state``, ``config``,
    ``world_events``, ``world_poses``, ``world_ctl``)."""
    try:
        decoder = DECODERS[kind]
    except KeyError:
        raise DecodeError(kind, "unknown message kind") from None
    return decoder(payload)


# ---------------------------------------------------------------------------------------------- schemas

_NUM = {"type": "number"}
_ID = {"type": "integer", "minimum": 0}
_STAMP = {"tick": {"type": "integer", "minimum": 0}, "t": {"type": "number", "minimum": 0}}


_NON_NEG = {"type": "number", "minimum": 0}


def _vec_schema(n: int, items: dict[str, Any] = _NUM) -> dict[str, Any]:
    return {"type": "array", "items": items, "minItems": n, "maxItems": n}


def _tuple_schema(*items: dict[str, Any]) -> dict[str, Any]:
    return {"type": "array", "prefixItems": list(items), "minItems": len(items), "maxItems": len(items)}


SCHEMAS: dict[str, dict[str, Any]] = {
    "detections": {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "swarm.Detections",
        "description": "What one drone senses at a tick: own world pose; the camera's neighbours and the "
        "proximity sensor's drones in its body frame.",
        "type": "object",
        "required": ["tick", "t", "pose", "neighbors"],
        "properties": {
            **_STAMP,
            "pose": _vec_schema(3),
            "neighbors": {"type": "array", "items": _tuple_schema(_ID, _NUM, _NUM)},
            "proximity": {"type": "array", "items": _tuple_schema(_ID, _NUM, _NUM)},
            "captured": {
                "type": "integer",
                "minimum": 0,
                "description": "tick the camera frame was taken (absent: this tick's); body-frame "
                "positions are relative to the drone's pose then",
            },
            "proximity_captured": {"type": "integer", "minimum": 0, "description": "the same, proximity"},
        },
    },
    "cmd": {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "swarm.Command",
        "description": "One drone's body-frame velocity command and its CBF QP diagnostics.",
        "type": "object",
        "required": ["tick", "t", "u", "u_des", "qp"],
        "properties": {
            **_STAMP,
            "u": _vec_schema(3),
            "u_des": _vec_schema(3),
            "qp": {
                "type": "object",
                "required": ["status", "solve_us", "used", "h"],
                "properties": {
                    "status": {"type": "string", "enum": list(QP_STATUSES)},
                    "solve_us": _NUM,
                    "used": {"type": "array", "items": _ID},
                    "h": {
                        "type": "array",
                        "items": {**_tuple_schema(_ID, _NUM, _NUM, _NUM, _NUM), "minItems": 4},
                    },
                    "proximity": {"type": "array", "items": _ID},
                    "inputs": {
                        "description": "with tracks: [id, x, y, r, vx, vy, e] per used neighbour, body frame",
                        "type": "array",
                        "items": _tuple_schema(_ID, _NUM, _NUM, _NON_NEG, _NUM, _NUM, _NON_NEG),
                    },
                    "slack": {
                        "type": "object",
                        "required": ["fov", "distance"],
                        "properties": {
                            "fov": {"type": "number", "minimum": 0},
                            "distance": {"type": "number", "minimum": 0},
                        },
                    },
                },
            },
        },
    },
    "world_state": {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "swarm.WorldState",
        "description": "Ground truth of a tick: poses [id, x, y, theta] and directed edges [i, j] (i detects j).",
        "type": "object",
        "required": ["tick", "t", "poses", "edges"],
        "properties": {
            **_STAMP,
            "poses": {"type": "array", "items": _tuple_schema(_ID, _NUM, _NUM, _NUM)},
            "edges": {"type": "array", "items": _tuple_schema(_ID, _ID)},
        },
    },
    "world_events": {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "swarm.WorldEvent",
        "description": "Hardware mode: one decision of the world's safety supervisor (a phase change, a drone "
        "landed or held and why, an estop, a refused command).",
        "type": "object",
        "required": ["tick", "t", "kind", "phase", "drones", "reason"],
        "properties": {
            **_STAMP,
            "kind": {"type": "string"},
            "phase": {"type": "string"},
            "drones": {"type": "array", "items": _ID},
            "reason": {"type": "string"},
        },
    },
    "world_poses": {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "swarm.PoseReport",
        "description": "Hardware mode: the raw poses received, [id, x, y, theta, age] in the room frame "
        "(age in s at the tick), and the measured heights [id, z].",
        "type": "object",
        "required": ["tick", "t", "source", "poses"],
        "properties": {
            **_STAMP,
            "source": {"type": "string"},
            "poses": {"type": "array", "items": _tuple_schema(_ID, _NUM, _NUM, _NUM, _NUM)},
            "z": {"type": "array", "items": _tuple_schema(_ID, _NUM)},
        },
    },
    "world_ctl": {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "swarm.WorldCtl",
        "description": "Hardware mode: an operator's request to the world: stop (everyone lands) or estop "
        "(motors off now).",
        "type": "object",
        "required": ["cmd"],
        "properties": {"cmd": {"type": "string", "enum": list(CTL_COMMANDS)}},
    },
    "config": {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "swarm.Config",
        "description": "The resolved scenario of the run, as a map (the TOML file's structure).",
        "type": "object",
        "required": ["name", "dt", "duration", "seed", "mode", "world", "cbf", "task", "drones"],
    },
}
