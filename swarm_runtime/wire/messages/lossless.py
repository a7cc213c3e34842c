"""The round trip, without bytes: ``lossless_x(msg)`` is ``msg`` when ``decode_x(encode_x(msg))`` is equal to
it with the same types, else None.

What ``decode_x(encode_x(msg))`` gives, for a process that makes a message and reads it back itself (the
sweep engine, each message of every tick). msgpack float64 is lossless and the decoders return the very
values they were given, so a message whose every field already has the type and range a decoder returns
(exact ``int`` / ``float`` / ``str`` / ``tuple``, finite, within the limits) comes back equal to itself,
with the same types. These return it as it is, or None when they cannot tell: then the caller takes the
real round trip, which raises DecodeError where the wire would. tests/test_messages.py checks both
against the real round trip.
"""

from __future__ import annotations

import math
from typing import Any

from swarm_runtime.control.types import Command, Detections, QpReport
from swarm_runtime.wire.messages.codec import _INT_LIMIT, MAX_ITEMS, QP_STATUSES
from swarm_runtime.wire.messages.world_state import WorldState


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
        and (msg.twist is None or _plain_floats(msg.twist, 3))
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
    twist = qp.twist
    if twist is not None and not (
        type(twist) is tuple and len(twist) == 3 and all(type(v) is float and not v - v for v in twist)
    ):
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
