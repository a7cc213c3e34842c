"""The fast decoder of the two messages of every tick (detections and cmd).

The fast paths below accept a subset of what the checked decoders accept (exact types, the shapes an
encoder writes) and give the same value for it; anything else goes to the checked decoder, which is the
one that names the defect. The world decodes N commands a tick: the checked path's per-field names
(f-strings built whether or not they are needed) were most of its cost.
"""

from __future__ import annotations

from typing import Any

from swarm_runtime.control.types import Command, Detections, QpReport
from swarm_runtime.wire.messages.codec import _INT_LIMIT, MAX_ITEMS, QP_STATUSES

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
    if "twist" in obj:  # a plant with dynamics: the drone's measured twist
        twist = _fast_vec3(obj["twist"])
        if twist is None:
            return None
        return Detections(tick, t, pose, neighbors, proximity, None, None, twist)
    return Detections(tick, t, pose, neighbors, proximity)


def _fast_cmd(obj: dict[str, Any]) -> Command | None:
    tick, t, qp = obj.get("tick"), _fast_float(obj.get("t")), obj.get("qp")
    if not _fast_id(tick) or t is None or t < 0.0 or type(qp) is not dict:
        return None
    u, u_des = _fast_vec3(obj.get("u")), _fast_vec3(obj.get("u_des"))
    status, solve_us = qp.get("status"), _fast_float(qp.get("solve_us"))
    used, h = qp.get("used"), qp.get("h")
    if u is None or u_des is None or solve_us is None or type(status) is not str or status not in QP_STATUSES:
        return None
    if "inputs" in qp or "twist" in qp:  # tracks' row inputs, the lag rows' twist: the checked path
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
