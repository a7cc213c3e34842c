"""The cmd message: one drone's body-frame velocity command and its QP's report."""

from __future__ import annotations

from typing import Any

from swarm_runtime.control.types import Command, QpReport
from swarm_runtime.errors import DecodeError
from swarm_runtime.wire.messages.codec import (
    QP_STATUSES,
    _f,
    _float,
    _get,
    _int,
    _list,
    _pack,
    _stamp,
    _vec,
    unpack,
)
from swarm_runtime.wire.messages.fast import _NO_SLACK, _fast_cmd


def cmd_to_map(msg: Command) -> dict[str, Any]:
    """The cmd message as a plain map (what goes on the wire); ``qp.inputs`` only with tracks (and the lag
    rows), ``qp.twist`` only with ``cbf.dynamics = "lag"``."""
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
    if msg.qp.twist is not None:
        out["qp"]["twist"] = [_f(v) for v in msg.qp.twist]
    return out


def encode_cmd(msg: Command) -> bytes:
    """Encode a cmd message."""
    return _pack(cmd_to_map(msg))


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
    # The own velocity the lag rows were built on (cbf.dynamics = "lag" only).
    twist = _vec(kind, qp["twist"], "qp.twist", 3) if "twist" in qp else None
    report = QpReport(status, solve_us, used, tuple(h), proximity, slacks[0], slacks[1], inputs, twist)  # type: ignore[arg-type]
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


def decode_cmd(payload: bytes | bytearray | memoryview) -> Command:
    """Decode and validate a cmd payload; raise :class:`DecodeError` on any defect."""
    return cmd_from_map(unpack("cmd", payload))
