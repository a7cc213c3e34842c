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


# Finiteness without a call per value: ``v - v`` is 0.0 for a finite float and nan for inf and nan, and a sum
# with a nan term is nan, so a sum of such differences is 0.0 exactly when every value is finite.


def _plain_floats(values: Any, length: int) -> bool:
    if type(values) is not tuple or len(values) != length:
        return False
    spread = 0.0
    for v in values:
        if type(v) is not float:
            return False
        spread += v - v
    return spread == 0.0


def _plain_triple(values: Any) -> bool:
    """:func:`_plain_floats` of length 3, unrolled (a pose, a command: every message of every tick)."""
    if type(values) is not tuple or len(values) != 3:
        return False
    a, b, c = values
    return type(a) is float and type(b) is float and type(c) is float and (a - a) + (b - b) + (c - c) == 0.0


def _plain_stamp(tick: Any, t: Any) -> bool:
    return type(tick) is int and 0 <= tick <= _INT_LIMIT and type(t) is float and t - t == 0.0 and t >= 0.0


def _plain_points(points: Any, width: int) -> bool:
    """A tuple of ``(id, float, ..., float)`` tuples of ``width`` (3, 4 or 5) items, or of ``(id, id)`` pairs
    (``width`` 2, the edges): unrolled per width, since this runs for every message of every tick."""
    if type(points) is not tuple or len(points) > MAX_ITEMS:
        return False
    float_, limit = float, _INT_LIMIT
    if width == 3:
        for item in points:
            if type(item) is not tuple or len(item) != 3:
                return False
            j, x, y = item
            if type(j) is not int or type(x) is not float_ or type(y) is not float_:
                return False
            if not 0 <= j <= limit or (x - x) + (y - y) != 0.0:
                return False
        return True
    if width == 4:
        for item in points:
            if type(item) is not tuple or len(item) != 4:
                return False
            j, x, y, z = item
            if type(j) is not int or type(x) is not float_ or type(y) is not float_ or type(z) is not float_:
                return False
            if not 0 <= j <= limit or (x - x) + (y - y) + (z - z) != 0.0:
                return False
        return True
    if width == 2:
        for item in points:
            if type(item) is not tuple or len(item) != 2:
                return False
            i, j = item
            if type(i) is not int or type(j) is not int or not (0 <= i <= limit and 0 <= j <= limit):
                return False
        return True
    for item in points:  # an h entry with the range row: (id, h1, h2, h3, h4)
        if type(item) is not tuple or len(item) != width:
            return False
        j = item[0]
        if type(j) is not int or not 0 <= j <= limit:
            return False
        spread = 0.0
        for v in item[1:]:
            if type(v) is not float_:
                return False
            spread += v - v
        if spread != 0.0:
            return False
    return True


def _plain_ids(ids: Any) -> bool:
    if type(ids) is not tuple or len(ids) > MAX_ITEMS:
        return False
    limit = _INT_LIMIT
    for j in ids:  # noqa: SIM110 - a loop: all() over a generator costs twice as much here
        if type(j) is not int or not 0 <= j <= limit:
            return False
    return True


def lossless_detections(msg: Detections) -> Detections | None:
    """``msg`` if ``decode_detections(encode_detections(msg))`` is equal to it with the same types, else None."""
    if type(msg) is not Detections:
        return None
    tick, t, pose = msg.tick, msg.t, msg.pose
    if type(tick) is not int or type(t) is not float or type(pose) is not tuple or len(pose) != 3:
        return None
    x, y, theta = pose  # the stamp and the pose inline (every message of every tick)
    if type(x) is not float or type(y) is not float or type(theta) is not float:
        return None
    if not (0 <= tick <= _INT_LIMIT and t >= 0.0 and (t - t) + (x - x) + (y - y) + (theta - theta) == 0.0):
        return None
    if (
        _plain_points(msg.neighbors, 3)
        and _plain_points(msg.proximity, 3)
        and (msg.captured is None or _plain_captured(msg.captured, tick))
        and (msg.proximity_captured is None or _plain_captured(msg.proximity_captured, tick))
        and (msg.twist is None or _plain_triple(msg.twist))
    ):
        return msg
    return None


def _plain_captured(captured: Any, tick: int) -> bool:
    """A frame's capture tick as the decoder gives it back: absent, or an int no later than the message."""
    return captured is None or (_plain_id(captured) and captured <= tick)


def lossless_cmd(msg: Command) -> Command | None:
    """``msg`` if ``decode_cmd(encode_cmd(msg))`` is equal to it with the same types, else None."""
    if type(msg) is not Command:
        return None
    qp, tick, t, u, u_des = msg.qp, msg.tick, msg.t, msg.u, msg.u_des
    if (
        type(qp) is not QpReport
        or type(tick) is not int
        or type(t) is not float
        or type(u) is not tuple
        or type(u_des) is not tuple
        or len(u) != 3
        or len(u_des) != 3
    ):
        return None
    # The stamp, the two commands and the report's scalars inline (every command of every tick).
    (ux, uy, uw), (dx, dy, dw) = u, u_des
    status, solve_us, fov, distance = qp.status, qp.solve_us, qp.slack_fov, qp.slack_distance
    float_ = float
    if not (
        type(ux) is float_
        and type(uy) is float_
        and type(uw) is float_
        and type(dx) is float_
        and type(dy) is float_
        and type(dw) is float_
        and type(solve_us) is float_
        and type(fov) is float_
        and type(distance) is float_
        and type(status) is str
    ):
        return None
    spread = (t - t) + (ux - ux) + (uy - uy) + (uw - uw) + (dx - dx) + (dy - dy) + (dw - dw)
    if not (
        spread + (solve_us - solve_us) == 0.0
        and 0 <= tick <= _INT_LIMIT
        and t >= 0.0
        and 0.0 <= fov < math.inf
        and 0.0 <= distance < math.inf
        and status in QP_STATUSES
    ):
        return None
    if not (_plain_ids(qp.used) and _plain_h(qp.h) and _plain_ids(qp.proximity)):
        return None
    if qp.inputs is not None and not _plain_inputs(qp.inputs):
        return None
    if qp.twist is not None and not _plain_triple(qp.twist):
        return None
    return msg


def _plain_h(h: Any) -> bool:
    """``qp.h``: a tuple of ``(id, h1, h2, h3)`` items, or of ``(id, h1, h2, h3, h4)`` with the range row."""
    if type(h) is not tuple or not h:
        return type(h) is tuple
    first = h[0]
    width = len(first) if type(first) is tuple else 0
    return (width == 4 or width == 5) and _plain_points(h, width)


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
    if not _plain_points(msg.edges, 2):
        return None
    for key, value in msg.extra.items():
        if type(key) is not str or key in ("tick", "t", "poses", "edges") or len(key) > 256:
            return None
        if not _plain_extra(value):
            return None
    return msg
