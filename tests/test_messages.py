"""The wire format: round trips, one DecodeError per defect naming the field, a decoder fuzz, JSON Schemas.

Raw msgpack is used here only to craft payloads the encoders would never produce.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import time
from dataclasses import fields, is_dataclass
from typing import Any

import msgpack
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from swarm_runtime.errors import DecodeError
from swarm_runtime.wire import messages
from swarm_runtime.wire.messages import (
    MAX_ITEMS,
    MAX_PAYLOAD,
    QP_STATUSES,
    SCHEMAS,
    Command,
    Detections,
    QpReport,
    WorldState,
    decode,
    decode_cmd,
    decode_config,
    decode_detections,
    decode_world_state,
    encode_cmd,
    encode_config,
    encode_detections,
    encode_world_state,
)

KINDS = ("detections", "cmd", "world_state", "config")
DECODERS = {
    "detections": decode_detections,
    "cmd": decode_cmd,
    "world_state": decode_world_state,
    "config": decode_config,
}
TYPED = {"detections": Detections, "cmd": Command, "world_state": WorldState}


def pack(obj: Any) -> bytes:
    return msgpack.packb(obj, use_bin_type=True)


def unpack(data: bytes) -> Any:
    return msgpack.unpackb(data, raw=False, strict_map_key=False)


# ------------------------------------------------------------------------------------------- examples

DET = Detections(
    12, 0.24, (1.5, -2.0, 0.3), ((3, 1.2, 0.3), (9, 2.0, -0.8)), ((4, -0.6, 0.2), (9, 2.0, -0.8))
)
CMD = Command(
    12,
    0.24,
    (0.1, -0.02, 0.3),
    (0.1, 0.0, 0.0),
    QpReport("relaxed", 35.5, (3, 9), ((3, 0.5, 1.5, 2.2), (9, 0.1, 2.0, 4.0)), (4,), 0.25, 0.01),
)
WS = WorldState(
    12,
    0.24,
    ((0, 1.0, 2.0, 0.1), (3, 4.0, 5.0, -3.1)),
    ((0, 3), (3, 0)),
    {"hover": [3], "rejected": 2, "wait_us": 12.5},
)
CONFIG = {
    "name": "unit",
    "dt": 0.02,
    "duration": 1.0,
    "seed": 0,
    "mode": "lockstep",
    "world": {"bounds": [[0, 0], [10, 0], [10, 6], [0, 6]], "detection_range": 6.0},
    "cbf": {"enabled": True, "beta_deg": 100.0},
    "task": {"kind": "coverage", "density": {"kind": "gaussian", "mean": [7.0, 3.0], "sigma": 1.0}},
    "drones": [{"id": 0, "pose": [2.0, 3.0, 0.0]}],
}
VALID_MAPS = {
    "detections": lambda: unpack(encode_detections(DET)),
    "cmd": lambda: unpack(encode_cmd(CMD)),
    "world_state": lambda: unpack(encode_world_state(WS)),
    "config": lambda: unpack(encode_config(CONFIG)),
}


# ------------------------------------------------------------------------------------------ validity


def floats_in(value: Any, path: str = "") -> list[tuple[str, float]]:
    """Every float inside a decoded value (dataclasses, tuples, lists, dicts), with its path."""
    out: list[tuple[str, float]] = []
    stack = [(path, value)]
    while stack:
        where, v = stack.pop()
        if isinstance(v, bool):
            continue
        if isinstance(v, float):
            out.append((where, v))
        elif is_dataclass(v):
            stack.extend((f"{where}.{f.name}", getattr(v, f.name)) for f in fields(v))
        elif isinstance(v, list | tuple):
            stack.extend((f"{where}[{i}]", x) for i, x in enumerate(v))
        elif isinstance(v, dict):
            stack.extend((f"{where}.{k}", x) for k, x in v.items())
    return out


def is_int(v: Any, minimum: int | None = 0) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and (minimum is None or v >= minimum)


def is_float(v: Any) -> bool:
    return type(v) is float and math.isfinite(v)


def check_valid(kind: str, out: Any) -> None:
    """A decoded value: the right dataclass, well typed, every float finite."""
    if kind == "config":
        assert isinstance(out, dict)
        return
    assert isinstance(out, TYPED[kind])
    bad = [(where, v) for where, v in floats_in(out) if not math.isfinite(v)]
    assert not bad, f"non-finite floats let through: {bad}"
    assert is_int(out.tick) and is_float(out.t) and out.t >= 0
    if kind == "detections":
        assert isinstance(out.pose, tuple) and len(out.pose) == 3 and all(map(is_float, out.pose))
        assert isinstance(out.neighbors, tuple) and len(out.neighbors) <= MAX_ITEMS
        for n in out.neighbors + out.proximity:
            assert len(n) == 3 and is_int(n[0]) and is_float(n[1]) and is_float(n[2])
    elif kind == "cmd":
        for vec in (out.u, out.u_des):
            assert isinstance(vec, tuple) and len(vec) == 3 and all(map(is_float, vec))
        assert out.qp.status in QP_STATUSES and is_float(out.qp.solve_us)
        assert all(is_int(j) for j in out.qp.used) and len(out.qp.used) <= MAX_ITEMS
        assert all(is_int(j) for j in out.qp.proximity) and len(out.qp.proximity) <= MAX_ITEMS
        assert is_float(out.qp.slack_fov) and is_float(out.qp.slack_distance)
        assert out.qp.slack_fov >= 0.0 and out.qp.slack_distance >= 0.0
        for row in out.qp.h:  # [id, h1, h2, h3], and h4 with the range row
            assert 4 <= len(row) <= 5 and is_int(row[0]) and all(map(is_float, row[1:]))
    else:
        for row in out.poses:
            assert len(row) == 4 and is_int(row[0]) and all(map(is_float, row[1:]))
        for row in out.edges:
            assert len(row) == 2 and is_int(row[0]) and is_int(row[1])
        assert isinstance(out.extra, dict)
        assert not set(out.extra) & {"tick", "t", "poses", "edges"}


def decode_checked(kind: str, payload: bytes) -> Any:
    """Decode; the only exception allowed is DecodeError (of the right kind); a result must be valid."""
    try:
        out = DECODERS[kind](payload)
    except DecodeError as exc:
        assert exc.kind == kind
        assert isinstance(exc.reason, str) and exc.reason
        assert exc.field is None or isinstance(exc.field, str)
        return exc
    check_valid(kind, out)
    return out


# --------------------------------------------------------------------------------------------- round trips


def test_round_trip_examples():
    assert decode_detections(encode_detections(DET)) == DET
    assert decode_cmd(encode_cmd(CMD)) == CMD
    assert decode_world_state(encode_world_state(WS)) == WS
    assert decode_config(encode_config(CONFIG)) == CONFIG
    for kind, msg, enc in (
        ("detections", DET, encode_detections),
        ("cmd", CMD, encode_cmd),
        ("world_state", WS, encode_world_state),
    ):
        payload = enc(msg)
        assert decode(kind, payload) == msg
        assert decode(kind, bytearray(payload)) == msg
        assert decode(kind, memoryview(payload)) == msg
    assert decode("config", encode_config(CONFIG)) == CONFIG


def test_round_trip_edge_values():
    det = Detections(0, 0.0, (0.0, -0.0, 1e308), ())
    assert decode_detections(encode_detections(det)) == det
    det = Detections(
        2**62, 5e-324, (-1e308, 1e-300, math.pi), tuple((j, float(j), -float(j)) for j in range(MAX_ITEMS))
    )
    assert decode_detections(encode_detections(det)) == det
    for status in QP_STATUSES:
        cmd = Command(1, 0.5, (0, 0, 0), (1, 2, 3), QpReport(status, 0.0))
        out = decode_cmd(encode_cmd(cmd))
        assert out.qp.status == status and out.qp.used == () and out.qp.h == ()
        assert out.u == (0.0, 0.0, 0.0) and all(type(v) is float for v in out.u + out.u_des)
    ws = WorldState(3, 0.06, (), ())
    assert decode_world_state(encode_world_state(ws)) == ws


def test_messages_without_the_proximity_fields_decode():
    """Recordings from before the proximity sensor: detections without ``proximity``, commands without
    ``qp.proximity`` / ``qp.slack`` decode as nothing sensed, nothing loosened (both cmd decoders)."""
    det = unpack(encode_detections(DET))
    del det["proximity"]
    out = decode_detections(pack(det))
    assert out.proximity == () and out.neighbors == DET.neighbors
    cmd = unpack(encode_cmd(CMD))
    del cmd["qp"]["proximity"], cmd["qp"]["slack"]
    for decoder in (messages._fast_cmd, messages._checked_cmd_from_map):
        got = decoder(unpack(pack(cmd)))
        assert got is not None
        assert got.qp.proximity == () and got.qp.slack_fov == 0.0 and got.qp.slack_distance == 0.0
        assert got.qp.used == CMD.qp.used and got.u == CMD.u
    assert decode_cmd(pack(cmd)).qp.proximity == ()


def test_new_fields_on_the_wire():
    """The proximity and slack fields are spelled as DESIGN.md says."""
    det = unpack(encode_detections(DET))
    assert det["proximity"] == [[4, -0.6, 0.2], [9, 2.0, -0.8]]
    qp = unpack(encode_cmd(CMD))["qp"]
    assert qp["proximity"] == [4] and qp["slack"] == {"fov": 0.25, "distance": 0.01}


def test_the_twist_crosses_the_wire_only_when_set():
    """A plant with dynamics adds the drone's measured twist; the kinematic plant's messages lack it."""
    assert "twist" not in unpack(encode_detections(DET))
    assert decode_detections(encode_detections(DET)).twist is None
    moving = dataclasses.replace(DET, twist=(0.12, -0.03, 0.4))
    assert unpack(encode_detections(moving))["twist"] == [0.12, -0.03, 0.4]
    for decoder in (messages._fast_detections, messages._checked_detections_from_map):
        got = decoder(unpack(encode_detections(moving)))
        assert got == moving and type(got.twist) is tuple and all(type(v) is float for v in got.twist)
    assert messages.lossless_detections(moving) is moving
    assert messages.lossless_detections(dataclasses.replace(DET, twist=[0.1, 0.0, 0.0])) is None
    assert messages.lossless_detections(dataclasses.replace(DET, twist=(0.1, math.inf, 0.0))) is None
    assert satisfies(SCHEMAS["detections"], unpack(encode_detections(moving))) == []
    with pytest.raises(DecodeError) as info:
        decode_detections(pack({**unpack(encode_detections(DET)), "twist": [math.nan, 0.0, 0.0]}))
    assert info.value.field == "twist[0]"


def test_decoded_types_are_canonical():
    out = decode_detections(
        encode_detections(Detections(1, 1, (1, 2, 3), ((4, 5, 6),)))
    )  # ints in float slots
    assert type(out.t) is float and all(type(v) is float for v in out.pose)
    assert type(out.neighbors[0][0]) is int and all(type(v) is float for v in out.neighbors[0][1:])
    assert isinstance(out.neighbors, tuple) and isinstance(out.neighbors[0], tuple)


def test_world_state_extra_keys_do_not_override_typed_fields():
    ws = WorldState(5, 0.1, ((0, 1.0, 2.0, 3.0),), (), {"tick": 999, "poses": "x", "rejected": 1})
    out = decode_world_state(encode_world_state(ws))
    assert out.tick == 5 and out.poses == ((0, 1.0, 2.0, 3.0),)
    assert out.extra == {"rejected": 1}


def test_decode_unknown_kind():
    with pytest.raises(DecodeError) as info:
        decode("telemetry", encode_detections(DET))
    assert info.value.kind == "telemetry"


ids = st.integers(0, 2**62)
finite = st.floats(allow_nan=False, allow_infinity=False)
stamp_t = st.floats(min_value=0.0, allow_nan=False, allow_infinity=False)
detections_st = st.builds(
    Detections,
    ids,
    stamp_t,
    st.tuples(finite, finite, finite),
    st.lists(st.tuples(ids, finite, finite), max_size=20).map(tuple),
    st.lists(st.tuples(ids, finite, finite), max_size=20).map(tuple),
    st.none(),
    st.none(),
    st.none() | st.tuples(finite, finite, finite),  # the measured twist (a plant with dynamics)
)
slack = st.floats(min_value=0.0, allow_nan=False, allow_infinity=False)
qp_st = st.builds(
    QpReport,
    st.sampled_from(QP_STATUSES),
    finite,
    st.lists(ids, max_size=8).map(tuple),
    st.lists(st.tuples(ids, finite, finite, finite), max_size=8).map(tuple),
    st.lists(ids, max_size=8).map(tuple),
    slack,
    slack,
)
cmd_st = st.builds(
    Command, ids, stamp_t, st.tuples(finite, finite, finite), st.tuples(finite, finite, finite), qp_st
)
extra_value = st.one_of(finite, st.integers(-(2**62), 2**62), st.text(max_size=8), st.lists(ids, max_size=5))
world_state_st = st.builds(
    WorldState,
    ids,
    stamp_t,
    st.lists(st.tuples(ids, finite, finite, finite), max_size=20).map(tuple),
    st.lists(st.tuples(ids, ids), max_size=20).map(tuple),
    st.dictionaries(
        st.text(max_size=10).filter(lambda k: k not in ("tick", "t", "poses", "edges")),
        extra_value,
        max_size=4,
    ),
)
ENCODERS = {"detections": encode_detections, "cmd": encode_cmd, "world_state": encode_world_state}
STRATEGIES = {"detections": detections_st, "cmd": cmd_st, "world_state": world_state_st}


@pytest.mark.parametrize("kind", ["detections", "cmd", "world_state"])
def test_round_trip_property(kind):
    @settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
    @given(STRATEGIES[kind])
    def run(msg):
        payload = ENCODERS[kind](msg)
        out = DECODERS[kind](payload)
        assert out == msg
        check_valid(kind, out)
        assert satisfies(schema_of(kind), unpack(payload)) == []

    run()


# ----------------------------------------------------------------------------------- one defect at a time


def mutated(kind: str, path: tuple, value: Any = None, *, delete: bool = False) -> bytes:
    obj = VALID_MAPS[kind]()
    target = obj
    for step in path[:-1]:
        target = target[step]
    if delete:
        del target[path[-1]]
    else:
        target[path[-1]] = value
    return pack(obj)


NAN, INF = float("nan"), float("inf")
HUGE_LIST = [0.0] * (MAX_ITEMS + 1)

# (kind, path, value, field named by the DecodeError)
DEFECTS = [
    # detections
    *[("detections", (k,), None, k) for k in ("tick", "t", "pose", "neighbors")],
    ("detections", ("tick",), -1, "tick"),
    ("detections", ("tick",), 1.0, "tick"),
    ("detections", ("tick",), True, "tick"),
    ("detections", ("tick",), "12", "tick"),
    ("detections", ("tick",), 2**64 - 1, "tick"),
    ("detections", ("t",), NAN, "t"),
    ("detections", ("t",), INF, "t"),
    ("detections", ("t",), -INF, "t"),
    ("detections", ("t",), -0.5, "t"),
    ("detections", ("t",), False, "t"),
    ("detections", ("t",), "0.2", "t"),
    ("detections", ("twist",), [0.1, 0.0], "twist"),
    ("detections", ("twist",), "0.1,0,0", "twist"),
    ("detections", ("twist",), None, "twist"),
    ("detections", ("twist",), [0.0, 0.0, True], "twist[2]"),
    ("detections", ("twist",), [0.0, "0.2", 0.0], "twist[1]"),
    ("detections", ("pose",), "1,2,3", "pose"),
    ("detections", ("pose",), [1.0, 2.0], "pose"),
    ("detections", ("pose",), [1.0, 2.0, 3.0, 4.0], "pose"),
    ("detections", ("pose",), {"x": 1.0}, "pose"),
    ("detections", ("pose", 0), True, "pose[0]"),
    ("detections", ("pose", 1), NAN, "pose[1]"),
    ("detections", ("pose", 2), -INF, "pose[2]"),
    ("detections", ("pose", 2), "0.3", "pose[2]"),
    ("detections", ("pose", 2), None, "pose[2]"),
    ("detections", ("neighbors",), {"3": [1, 2]}, "neighbors"),
    ("detections", ("neighbors",), [[1, 0.0, 0.0]] * (MAX_ITEMS + 1), "neighbors"),
    ("detections", ("neighbors", 0), [3, 1.2], "neighbors[0]"),
    ("detections", ("neighbors", 1), 9, "neighbors[1]"),
    ("detections", ("neighbors", 0, 0), -1, "neighbors[0][0]"),
    ("detections", ("neighbors", 0, 0), 3.0, "neighbors[0][0]"),
    ("detections", ("neighbors", 0, 0), True, "neighbors[0][0]"),
    ("detections", ("neighbors", 0, 0), 2**63, "neighbors[0][0]"),
    ("detections", ("neighbors", 0, 1), NAN, "neighbors[0][1]"),
    ("detections", ("neighbors", 1, 2), INF, "neighbors[1][2]"),
    ("detections", ("neighbors", 1, 2), True, "neighbors[1][2]"),
    ("detections", ("proximity",), None, "proximity"),
    ("detections", ("proximity",), 3, "proximity"),
    ("detections", ("proximity",), [[1, 0.0, 0.0]] * (MAX_ITEMS + 1), "proximity"),
    ("detections", ("proximity", 0), [4, 1.2], "proximity[0]"),
    ("detections", ("proximity", 0, 0), -4, "proximity[0][0]"),
    ("detections", ("proximity", 0, 0), 4.0, "proximity[0][0]"),
    ("detections", ("proximity", 0, 1), NAN, "proximity[0][1]"),
    ("detections", ("proximity", 1, 2), "x", "proximity[1][2]"),
    # cmd
    *[("cmd", (k,), None, k) for k in ("tick", "t", "u", "u_des", "qp")],
    ("cmd", ("tick",), -3, "tick"),
    ("cmd", ("tick",), False, "tick"),
    ("cmd", ("t",), NAN, "t"),
    ("cmd", ("u",), [0.1, 0.0], "u"),
    ("cmd", ("u",), HUGE_LIST, "u"),
    ("cmd", ("u", 0), NAN, "u[0]"),
    ("cmd", ("u", 2), True, "u[2]"),
    ("cmd", ("u_des", 1), INF, "u_des[1]"),
    ("cmd", ("u_des", 1), "fast", "u_des[1]"),
    ("cmd", ("qp",), [1, 2], "qp"),
    ("cmd", ("qp",), "optimal", "qp"),
    ("cmd", ("qp", "status"), "great", "qp.status"),
    ("cmd", ("qp", "status"), 1, "qp.status"),
    ("cmd", ("qp", "status"), ["optimal"], "qp.status"),
    ("cmd", ("qp", "solve_us"), NAN, "qp.solve_us"),
    ("cmd", ("qp", "solve_us"), True, "qp.solve_us"),
    ("cmd", ("qp", "solve_us"), "35", "qp.solve_us"),
    ("cmd", ("qp", "used"), 3, "qp.used"),
    ("cmd", ("qp", "used"), list(range(MAX_ITEMS + 1)), "qp.used"),
    ("cmd", ("qp", "used", 0), -1, "qp.used[0]"),
    ("cmd", ("qp", "used", 1), 9.0, "qp.used[1]"),
    ("cmd", ("qp", "used", 1), True, "qp.used[1]"),
    ("cmd", ("qp", "h"), {"3": 1}, "qp.h"),
    ("cmd", ("qp", "h"), [[3, 0.0, 0.0, 0.0]] * (MAX_ITEMS + 1), "qp.h"),
    ("cmd", ("qp", "h", 0), [3, 0.5, 1.5], "qp.h[0]"),
    ("cmd", ("qp", "h", 0, 0), -3, "qp.h[0][0]"),
    ("cmd", ("qp", "h", 0, 1), NAN, "qp.h[0][1]"),
    ("cmd", ("qp", "h", 1, 3), -INF, "qp.h[1][3]"),
    ("cmd", ("qp", "h", 1, 2), False, "qp.h[1][2]"),
    ("cmd", ("qp", "proximity"), None, "qp.proximity"),
    ("cmd", ("qp", "proximity"), 4, "qp.proximity"),
    ("cmd", ("qp", "proximity", 0), -4, "qp.proximity[0]"),
    ("cmd", ("qp", "proximity", 0), 4.5, "qp.proximity[0]"),
    ("cmd", ("qp", "slack"), [0.0, 0.0], "qp.slack"),
    ("cmd", ("qp", "slack"), None, "qp.slack"),
    ("cmd", ("qp", "slack", "fov"), NAN, "qp.slack.fov"),
    ("cmd", ("qp", "slack", "fov"), -0.5, "qp.slack.fov"),
    ("cmd", ("qp", "slack", "distance"), "0", "qp.slack.distance"),
    ("cmd", ("qp", "slack", "distance"), INF, "qp.slack.distance"),
    # world_state
    *[("world_state", (k,), None, k) for k in ("tick", "t", "poses", "edges")],
    ("world_state", ("tick",), -1, "tick"),
    ("world_state", ("t",), INF, "t"),
    ("world_state", ("poses",), [[0, 1.0, 2.0, 0.0]] * (MAX_ITEMS + 1), "poses"),
    ("world_state", ("poses",), "none", "poses"),
    ("world_state", ("poses", 0), [0, 1.0, 2.0], "poses[0]"),
    ("world_state", ("poses", 0, 0), -1, "poses[0][0]"),
    ("world_state", ("poses", 0, 0), True, "poses[0][0]"),
    ("world_state", ("poses", 1, 1), NAN, "poses[1][1]"),
    ("world_state", ("poses", 1, 3), "north", "poses[1][3]"),
    ("world_state", ("edges",), [[0, 1]] * (MAX_ITEMS + 1), "edges"),
    ("world_state", ("edges", 0), [0, 3, 4], "edges[0]"),
    ("world_state", ("edges", 0, 1), -1, "edges[0][1]"),
    ("world_state", ("edges", 1, 0), 0.0, "edges[1][0]"),
    ("world_state", ("edges", 1, 0), True, "edges[1][0]"),
]


@pytest.mark.parametrize(("kind", "path", "value", "field"), DEFECTS, ids=lambda v: repr(v)[:40])
def test_each_defect_is_a_decode_error_naming_the_field(kind, path, value, field):
    payload = mutated(kind, path, value)
    with pytest.raises(DecodeError) as info:
        DECODERS[kind](payload)
    assert info.value.kind == kind
    assert info.value.field == field, info.value
    assert field in str(info.value)


MISSING = [
    ("detections", ("tick",), "tick"),
    ("detections", ("t",), "t"),
    ("detections", ("pose",), "pose"),
    ("detections", ("neighbors",), "neighbors"),
    ("cmd", ("tick",), "tick"),
    ("cmd", ("t",), "t"),
    ("cmd", ("u",), "u"),
    ("cmd", ("u_des",), "u_des"),
    ("cmd", ("qp",), "qp"),
    ("cmd", ("qp", "status"), "qp.status"),
    ("cmd", ("qp", "solve_us"), "qp.solve_us"),
    ("cmd", ("qp", "used"), "qp.used"),
    ("cmd", ("qp", "h"), "qp.h"),
    ("cmd", ("qp", "slack", "fov"), "qp.slack.fov"),
    ("cmd", ("qp", "slack", "distance"), "qp.slack.distance"),
    ("world_state", ("tick",), "tick"),
    ("world_state", ("t",), "t"),
    ("world_state", ("poses",), "poses"),
    ("world_state", ("edges",), "edges"),
]


@pytest.mark.parametrize(("kind", "path", "field"), MISSING, ids=lambda v: repr(v)[:40])
def test_missing_field_is_a_decode_error_naming_it(kind, path, field):
    with pytest.raises(DecodeError) as info:
        DECODERS[kind](mutated(kind, path, delete=True))
    assert info.value.kind == kind
    assert info.value.field == field
    assert "missing" in info.value.reason


@pytest.mark.parametrize("key", ["hover", "wait_us"])
@pytest.mark.parametrize("value", [NAN, INF, -INF, [1.0, NAN], {"x": INF}])
def test_world_state_extra_rejects_non_finite_numbers(key, value):
    with pytest.raises(DecodeError) as info:
        decode_world_state(mutated("world_state", (key,), value))
    assert info.value.field is not None and info.value.field.startswith(key)


@pytest.mark.parametrize("kind", KINDS)
def test_not_a_map(kind):
    for payload in (
        b"",
        b"\xc1",
        pack([1, 2, 3]),
        pack(3),
        pack("tick"),
        pack(None),
        b"\x81",
        pack(DET.pose),
    ):
        with pytest.raises(DecodeError) as info:
            DECODERS[kind](payload)
        assert info.value.kind == kind


@pytest.mark.parametrize("kind", KINDS)
def test_oversize_payload(kind):
    big = VALID_MAPS[kind]()
    big["padding"] = b"\x00" * (MAX_PAYLOAD + 1)
    payload = pack(big)
    assert len(payload) > MAX_PAYLOAD
    t0 = time.perf_counter()
    with pytest.raises(DecodeError) as info:
        DECODERS[kind](payload)
    assert info.value.kind == kind and "exceeds" in info.value.reason
    assert time.perf_counter() - t0 < 1.0


@pytest.mark.parametrize("kind", ["detections", "cmd", "world_state"])
def test_arrays_beyond_what_msgpack_may_allocate(kind):
    """A list longer than the unpacker's own limit is refused before any field is looked at."""
    obj = VALID_MAPS[kind]()
    obj["t"] = [0] * (MAX_ITEMS * 4 + 1)
    with pytest.raises(DecodeError) as info:
        DECODERS[kind](pack(obj))
    assert info.value.kind == kind


def test_config_is_any_map():
    assert decode_config(pack({})) == {}
    assert decode_config(pack({1: "x"})) == {1: "x"}
    with pytest.raises(DecodeError):
        decode_config(pack([CONFIG]))


def test_decode_error_attributes():
    with pytest.raises(DecodeError) as info:
        decode_detections(mutated("detections", ("pose", 1), NAN))
    err = info.value
    assert (err.kind, err.field) == ("detections", "pose[1]")
    assert "nan" in err.reason.lower()
    assert str(err).startswith("detections.pose[1]: ")


# ----------------------------------------------------------------------------------------------- fuzz

FUZZ_COUNTS: dict[str, int] = {}
#: A fuzz test's hang bound, s (the suite's default): 120 s was hit at load 17 with the suite on 2 workers.
FUZZ_TIMEOUT = 300
FUZZ_SETTINGS = {
    "deadline": None,
    "suppress_health_check": [HealthCheck.too_slow, HealthCheck.data_too_large],
}


def fuzz(name: str, max_examples: int, strategy, check) -> None:
    count = 0

    @settings(max_examples=max_examples, **FUZZ_SETTINGS)
    @given(strategy)
    def run(example):
        nonlocal count
        count += 1
        check(example)

    run()
    FUZZ_COUNTS[name] = count
    print(f"fuzz {name}: {count} payloads")
    assert count >= max_examples


def all_decoders(payload: bytes) -> None:
    for kind in KINDS:
        decode_checked(kind, payload)


@pytest.mark.timeout(FUZZ_TIMEOUT)
def test_fuzz_random_bytes():
    fuzz("random bytes", 4000, st.binary(max_size=300), all_decoders)


MSGPACK_INT = st.integers(-(2**63), 2**64 - 1)
SCALARS = st.one_of(
    st.none(),
    st.booleans(),
    MSGPACK_INT,
    st.integers(-3, 3),
    st.floats(),
    st.sampled_from([NAN, INF, -INF, -0.0, 5e-324, 1.7976931348623157e308]),
    st.text(max_size=8),
    st.binary(max_size=8),
    st.sampled_from(list(QP_STATUSES)),
)
NESTED = st.recursive(
    SCALARS,
    lambda inner: st.one_of(
        st.lists(inner, max_size=6),
        st.dictionaries(st.one_of(st.text(max_size=6), st.integers(-5, 5)), inner, max_size=5),
    ),
    max_leaves=10,
)
FIELD_NAMES = [
    "tick",
    "t",
    "pose",
    "neighbors",
    "u",
    "u_des",
    "qp",
    "poses",
    "edges",
    "status",
    "solve_us",
    "used",
    "h",
]
# Maps with the right field names (and random values), so that validation gets past the first field.
STRUCTURED = st.dictionaries(st.sampled_from(FIELD_NAMES), NESTED, max_size=6)


@pytest.mark.timeout(FUZZ_TIMEOUT)
def test_fuzz_random_msgpack_structures():
    def check(obj):
        all_decoders(pack(obj))

    fuzz("random msgpack structures", 1500, NESTED, check)


@pytest.mark.timeout(FUZZ_TIMEOUT)
def test_fuzz_maps_with_field_names():
    def check(obj):
        if "qp" in obj and obj.get("t") is None and isinstance(obj["qp"], dict):
            obj["t"] = 0.0  # sometimes let cmd get as far as qp
        all_decoders(pack(obj))

    fuzz("maps with field names", 1500, STRUCTURED, check)


NASTY = st.one_of(
    st.sampled_from(
        [NAN, INF, -INF, -1, -(2**63), 2**63, 2**64 - 1, True, False, None, "", "x", b"\x00", {}, []]
    ),
    MSGPACK_INT,
    st.floats(),
    st.text(max_size=5),
    st.sampled_from(["huge", "huger"]),  # expanded below (not drawn as literal lists: too slow to shrink)
    NESTED,
)


def paths_of(obj: Any, prefix: tuple = ()) -> list[tuple]:
    out = []
    if isinstance(obj, dict):
        for k, v in obj.items():
            out.append((*prefix, k))
            out.extend(paths_of(v, (*prefix, k)))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            out.append((*prefix, i))
            out.extend(paths_of(v, (*prefix, i)))
    return out


@st.composite
def mutated_messages(draw):
    kind = draw(st.sampled_from(["detections", "cmd", "world_state"]))
    msg = draw(STRATEGIES[kind])
    obj = unpack(ENCODERS[kind](msg))
    for _ in range(draw(st.integers(1, 2))):
        paths = paths_of(obj)
        path = draw(st.sampled_from(paths))
        target = obj
        for step in path[:-1]:
            target = target[step]
        action = draw(st.sampled_from(["replace", "replace", "replace", "delete", "add"]))
        if action == "delete" and isinstance(target, dict):
            del target[path[-1]]
        elif action == "add" and isinstance(target, dict):
            target[draw(st.sampled_from([*FIELD_NAMES, "extra", 7]))] = copy.deepcopy(draw(NASTY))
        else:
            value = copy.deepcopy(draw(NASTY))  # sampled_from hands out one shared {} / []: never alias it
            if value == "huge":
                value = [0.0] * (MAX_ITEMS + 1)
            elif value == "huger":
                value = [[1, 0.0, 0.0, 0.0] for _ in range(MAX_ITEMS * 4 + 1)]
            target[path[-1]] = value
    return kind, obj


@pytest.mark.timeout(FUZZ_TIMEOUT)
def test_fuzz_valid_messages_with_mutations():
    outcomes = {"decoded": 0, "rejected": 0}

    def check(example):
        kind, obj = example
        result = decode_checked(kind, pack(obj))
        outcomes["rejected" if isinstance(result, DecodeError) else "decoded"] += 1
        # the same payload through the other decoders
        for other in KINDS:
            if other != kind:
                decode_checked(other, pack(obj))

    fuzz("valid messages, mutated", 3000, mutated_messages(), check)
    print(f"  mutated outcomes: {outcomes}")
    assert outcomes["rejected"] > 1000  # most mutations break the message


def test_fuzz_total():
    """The fuzz tests above generate at least 10,000 payloads in all (when they run in this session)."""
    quotas = {
        "random bytes": 4000,
        "random msgpack structures": 1500,
        "maps with field names": 1500,
        "valid messages, mutated": 3000,
    }
    assert sum(quotas.values()) >= 10_000
    for name, count in FUZZ_COUNTS.items():
        assert count >= quotas[name]


# --------------------------------------------------------------------------------------------- schemas


def schema_of(kind: str) -> dict[str, Any]:
    return SCHEMAS[kind]


_TYPES = {
    "object": lambda v: isinstance(v, dict),
    "array": lambda v: isinstance(v, list),
    "integer": lambda v: isinstance(v, int) and not isinstance(v, bool),
    "number": lambda v: isinstance(v, int | float) and not isinstance(v, bool),
    "string": lambda v: isinstance(v, str),
    "boolean": lambda v: isinstance(v, bool),
    "null": lambda v: v is None,
}
_SUPPORTED = {
    "$schema", "title", "description", "type", "required", "properties", "items", "prefixItems",
    "minItems", "maxItems", "enum", "minimum", "additionalProperties",
}  # fmt: skip


def satisfies(schema: dict[str, Any], value: Any, where: str = "$") -> list[str]:
    """A tiny JSON Schema (2020-12 subset) checker: the keywords SCHEMAS uses. Returns the violations."""
    unknown = set(schema) - _SUPPORTED
    assert not unknown, f"checker does not know {unknown}"
    errors: list[str] = []
    if "type" in schema and not _TYPES[schema["type"]](value):
        return [f"{where}: not {schema['type']}"]
    if "enum" in schema and value not in schema["enum"]:
        errors.append(f"{where}: not in enum")
    if "minimum" in schema and _TYPES["number"](value) and value < schema["minimum"]:
        errors.append(f"{where}: below minimum")
    if isinstance(value, dict):
        errors += [f"{where}.{k}: required" for k in schema.get("required", []) if k not in value]
        for k, sub in schema.get("properties", {}).items():
            if k in value:
                errors += satisfies(sub, value[k], f"{where}.{k}")
    if isinstance(value, list):
        if len(value) < schema.get("minItems", 0) or len(value) > schema.get("maxItems", math.inf):
            errors.append(f"{where}: length {len(value)}")
        prefix = schema.get("prefixItems", [])
        for i, item in enumerate(value):
            sub = prefix[i] if i < len(prefix) else schema.get("items")
            if sub is not None:
                errors += satisfies(sub, item, f"{where}[{i}]")
    return errors


def schema_nodes(schema: dict[str, Any]):
    """Every (sub)schema inside ``schema`` (the values of ``properties`` maps, items, prefixItems)."""
    yield schema
    for sub in schema.get("properties", {}).values():
        yield from schema_nodes(sub)
    if isinstance(schema.get("items"), dict):
        yield from schema_nodes(schema["items"])
    for sub in schema.get("prefixItems", []):
        yield from schema_nodes(sub)


def test_schemas_are_json_serialisable_dicts():
    # The hardware mode's kinds (world/events, world/poses, world/ctl, world/vehicles): test_messages_hardware.py, test_vehicle_messages.py.
    hardware = {"world_events", "world_poses", "world_ctl", "world_vehicles"}
    assert set(SCHEMAS) == set(KINDS) | hardware == set(messages.DECODERS)
    for schema in SCHEMAS.values():
        assert isinstance(schema, dict)
        text = json.dumps(schema, allow_nan=False)
        assert json.loads(text) == schema
        assert schema["$schema"] == "https://json-schema.org/draft/2020-12/schema"
        assert schema["type"] == "object" and schema["title"] and schema["description"]
        for sub in schema_nodes(schema):
            assert isinstance(sub, dict)
            assert set(sub) <= _SUPPORTED, set(sub) - _SUPPORTED
            if "type" in sub:
                assert sub["type"] in _TYPES
            for name in sub.get("required", []):
                assert isinstance(name, str)


def test_valid_messages_satisfy_their_schema():
    for kind in KINDS:
        assert satisfies(SCHEMAS[kind], VALID_MAPS[kind]()) == [], kind


def test_schema_required_fields_are_required_by_the_decoder():
    for kind in ("detections", "cmd", "world_state"):
        schema = SCHEMAS[kind]
        for name in schema["required"]:
            with pytest.raises(DecodeError):
                DECODERS[kind](mutated(kind, (name,), delete=True))
    for name in SCHEMAS["cmd"]["properties"]["qp"]["required"]:
        with pytest.raises(DecodeError):
            decode_cmd(mutated("cmd", ("qp", name), delete=True))


@pytest.mark.parametrize(("kind", "path", "value", "field"), DEFECTS, ids=lambda v: repr(v)[:40])
def test_schema_rejects_what_the_decoder_rejects(kind, path, value, field):
    """Where JSON can express the defect (not NaN/inf, not the item cap), the schema rejects it too."""
    if value is not None and (isinstance(value, float) and not math.isfinite(value)):
        pytest.skip("JSON has no NaN/inf")
    if isinstance(value, list) and len(value) > MAX_ITEMS:
        pytest.skip("the item cap is a wire limit, not in the schema")
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) > 2**62:
        pytest.skip("the integer range is a wire limit, not in the schema")
    if isinstance(value, float) and value.is_integer():
        pytest.skip("JSON Schema's integer admits 3.0; msgpack (and the decoder) tell 3.0 from 3")
    obj = unpack(mutated(kind, path, value))
    assert satisfies(SCHEMAS[kind], obj) != []


@pytest.mark.timeout(FUZZ_TIMEOUT)
@settings(max_examples=1500, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.one_of(mutated_messages(), cmd_st.map(lambda msg: ("cmd", unpack(encode_cmd(msg))))))
def test_cmd_fast_path_agrees_with_the_checked_decoder(example):
    """The world's fast cmd decoder may decline anything (the checked one then decides), but what it
    accepts, the checked decoder accepts with the same value; and every encoder-written cmd goes fast."""
    kind, obj = example
    wire = unpack(pack(obj))  # the types msgpack gives back
    fast = messages._fast_cmd(wire) if isinstance(wire, dict) else None
    try:
        checked = messages._checked_cmd_from_map(wire) if isinstance(wire, dict) else None
    except DecodeError:
        checked = None
    if fast is not None:
        assert checked == fast
    if kind == "cmd" and checked is not None and obj == unpack(pack(obj)) and _written_by_encoder(wire):
        assert fast is not None


@pytest.mark.timeout(FUZZ_TIMEOUT)
@settings(max_examples=1500, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.one_of(
        mutated_messages(), detections_st.map(lambda msg: ("detections", unpack(encode_detections(msg))))
    )
)
def test_detections_fast_path_agrees_with_the_checked_decoder(example):
    """The agents' fast detections decoder, as the cmd one: what it accepts, the checked decoder accepts
    with the same value and types; every encoder-written detections message goes fast."""
    kind, obj = example
    wire = unpack(pack(obj))
    fast = messages._fast_detections(wire) if isinstance(wire, dict) else None
    try:
        checked = messages._checked_detections_from_map(wire) if isinstance(wire, dict) else None
    except DecodeError:
        checked = None
    if fast is not None:
        assert repr(checked) == repr(fast)
    if kind == "detections" and checked is not None:
        try:
            rewritten = unpack(encode_detections(checked)) == wire
        except DecodeError:
            rewritten = False
        if rewritten:
            assert fast is not None


def _written_by_encoder(wire: dict) -> bool:
    """True when re-encoding the decoded command gives the same map (nothing an encoder would not write)."""
    try:
        return unpack(encode_cmd(messages._checked_cmd_from_map(wire))) == wire
    except DecodeError:
        return False


def test_every_schema_node_has_a_type():
    """Foxglove and other JSON Schema readers build their views from ``type``: every node states one."""
    for kind, schema in SCHEMAS.items():
        for sub in schema_nodes(schema):
            assert "type" in sub, (kind, sub)
    qp = SCHEMAS["cmd"]["properties"]["qp"]["properties"]
    assert qp["proximity"]["items"]["type"] == "integer"
    assert set(qp["slack"]["properties"]) == {"fov", "distance"}
    assert SCHEMAS["detections"]["properties"]["proximity"]["type"] == "array"


def test_captured_ticks_on_the_wire():
    """A sensor model's frame ticks: present only when set (perfect sensing's payloads are unchanged),
    absent in older payloads, never later than the message's tick, and in the JSON Schema."""
    assert (
        "captured" not in unpack(encode_detections(DET)) and decode_detections(encode_detections(DET)) == DET
    )
    late = Detections(7, 0.14, DET.pose, DET.neighbors, DET.proximity, captured=2, proximity_captured=6)
    obj = unpack(encode_detections(late))
    assert obj["captured"] == 2 and obj["proximity_captured"] == 6
    assert decode_detections(encode_detections(late)) == late
    assert satisfies(SCHEMAS["detections"], obj) == []
    only_camera = Detections(7, 0.14, DET.pose, DET.neighbors, captured=5)
    assert "proximity_captured" not in unpack(encode_detections(only_camera))
    for key, value in (("captured", 8), ("captured", -1), ("proximity_captured", 1.5), ("captured", True)):
        bad = {**obj, key: value}
        with pytest.raises(DecodeError) as info:
            decode_detections(pack(bad))
        assert info.value.field == key
        if isinstance(value, int) and not isinstance(value, bool) and value >= 0:
            assert satisfies(SCHEMAS["detections"], bad) == []  # the tick order is the decoder's check
        else:
            assert satisfies(SCHEMAS["detections"], bad) != []


# ----------------------------------------------------------------- the round trip without bytes (lossless_*)

_ODD_FLOATS = st.sampled_from([0.0, -0.0, 1.5, -2.25e-300, 1e308, math.inf, -math.inf, math.nan])


def _number():
    """Plain floats mostly, and everything the wire would change or refuse: ints, bools, numpy floats,
    non-finite values."""
    import numpy as np

    return st.one_of(
        st.floats(allow_nan=False, allow_infinity=False),
        _ODD_FLOATS,
        st.integers(-5, 5),
        st.booleans(),
        st.floats(allow_nan=False, allow_infinity=False).map(np.float64),
    )


def _ident():
    return st.one_of(st.integers(0, 40), st.sampled_from([-1, 2**62, 2**62 + 1, True]))


def _seq(item, min_size=0, max_size=4):
    return st.one_of(
        st.lists(item, min_size=min_size, max_size=max_size).map(tuple),
        st.lists(item, min_size=min_size, max_size=max_size),
    )


def _points(width: int):
    return _seq(
        st.tuples(_ident(), *[_number()] * (width - 1)) | st.lists(_number(), min_size=width, max_size=width)
    )


def _stamp_tick():
    return st.one_of(st.integers(0, 10**6), st.sampled_from([-1, True]))


def _assert_lossless_is_the_round_trip(msg, lossless, encode, decode) -> bool:
    """lossless(msg) is None, or msg itself and equal, types and signed zeros included, to the real round
    trip. Returns whether it took the shortcut."""
    same = lossless(msg)
    if same is None:
        return False
    assert same is msg
    assert repr(decode(encode(msg))) == repr(msg)
    return True


def _assert_lossless_or_refused(msg, lossless, encode, decode) -> None:
    """:func:`_assert_lossless_is_the_round_trip`, or, where the real round trip refuses ``msg`` (or the
    encoder cannot take it: DecodeError, TypeError, ValueError), the shortcut must have refused it too."""
    try:
        _assert_lossless_is_the_round_trip(msg, lossless, encode, decode)
    except (DecodeError, TypeError, ValueError):
        assert lossless(msg) is None


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    tick=_stamp_tick(),
    t=_number(),
    pose=_seq(_number(), 3, 3) | _seq(_number(), 2, 4),
    neighbors=_points(3),
    proximity=_points(3),
    captured=st.none() | _stamp_tick(),
    proximity_captured=st.none() | _stamp_tick(),
    twist=st.none() | _seq(_number(), 3, 3) | _seq(_number(), 2, 4),
)
def test_lossless_detections_is_the_round_trip(
    tick, t, pose, neighbors, proximity, captured, proximity_captured, twist
):
    msg = Detections(tick, t, pose, neighbors, proximity, captured, proximity_captured, twist)
    # A frame captured after the message's tick, say, is refused by the real round trip: so by the shortcut.
    _assert_lossless_or_refused(
        msg, messages.lossless_detections, messages.encode_detections, messages.decode_detections
    )


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    tick=_stamp_tick(),
    t=_number(),
    u=_seq(_number(), 3, 3),
    u_des=_seq(_number(), 3, 3),
    status=st.sampled_from([*QP_STATUSES, "bogus"]),
    solve_us=_number(),
    used=_seq(_ident()),
    h=_points(4) | _points(5),
    proximity=_seq(_ident()),
    slack=st.tuples(_number(), _number()),
    inputs=st.none() | _points(7),
)
def test_lossless_cmd_is_the_round_trip(
    tick, t, u, u_des, status, solve_us, used, h, proximity, slack, inputs
):
    msg = Command(tick, t, u, u_des, QpReport(status, solve_us, used, h, proximity, *slack, inputs))
    _assert_lossless_or_refused(msg, messages.lossless_cmd, messages.encode_cmd, messages.decode_cmd)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    tick=_stamp_tick(),
    t=_number(),
    poses=_points(4),
    edges=_seq(st.tuples(_ident(), _ident()) | st.lists(_ident(), min_size=2, max_size=2)),
    extra=st.dictionaries(
        st.sampled_from(["hover", "rejected", "wait_us", "tick", "poses"]),
        st.one_of(_number(), st.lists(_ident(), max_size=3), st.tuples(_ident()), st.text(max_size=3)),
        max_size=3,
    ),
)
def test_lossless_world_state_is_the_round_trip(tick, t, poses, edges, extra):
    msg = WorldState(tick, t, poses, edges, extra)
    _assert_lossless_or_refused(
        msg, messages.lossless_world_state, messages.encode_world_state, messages.decode_world_state
    )


def test_lossless_takes_plain_messages_and_refuses_what_the_wire_would_change():
    det = Detections(3, 0.06, (1.0, 2.0, -0.0), ((1, 0.5, -0.25),), ((2, 0.1, 0.2),))
    assert messages.lossless_detections(det) is det
    cmd = Command(
        3,
        0.06,
        (0.1, 0.0, -0.5),
        (0.1, 0.0, 0.0),
        QpReport("relaxed", 12.5, (1,), ((1, 0.1, 0.2, 0.3),), (2,), 0.0, 0.25),
    )
    assert messages.lossless_cmd(cmd) is cmd
    state = WorldState(
        3, 0.06, ((0, 1.0, 2.0, 0.5),), ((0, 1),), {"hover": [2], "rejected": 0, "wait_us": 5.0}
    )
    assert messages.lossless_world_state(state) is state
    # Each of these comes back different from the wire (a list, a float, a refusal): no shortcut.
    assert messages.lossless_detections(Detections(3, 0.06, [1.0, 2.0, 0.0], ())) is None
    assert messages.lossless_detections(Detections(3, 0.06, (1.0, 2.0, 0), ())) is None
    assert messages.lossless_detections(Detections(3, 0.06, (1.0, 2.0, math.nan), ())) is None
    assert (
        messages.lossless_cmd(
            Command(3, 0.06, (0.1, 0.0, -0.5), (0.1, 0.0, 0.0), QpReport("hold", 1.0, slack_fov=-1.0))
        )
        is None
    )
    assert messages.lossless_world_state(WorldState(3, 0.06, (), (), {"hover": (2,)})) is None


# Plain messages, as the engine makes them: every one takes the shortcut and equals its real round trip.
_PLAIN = st.floats(allow_nan=False, allow_infinity=False) | _ODD_FLOATS.filter(math.isfinite)
_PLAIN_ID = st.integers(0, 2**62)
_PLAIN_STAMP = {"tick": _PLAIN_ID, "t": st.floats(0.0, 1e9)}


def _plain_rows(width: int):
    return st.lists(st.tuples(_PLAIN_ID, *[_PLAIN] * (width - 1)), max_size=6).map(tuple)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    det=st.builds(
        Detections,
        **_PLAIN_STAMP,
        pose=st.tuples(_PLAIN, _PLAIN, _PLAIN),
        neighbors=_plain_rows(3),
        proximity=_plain_rows(3),
    ),
    cmd=st.builds(
        Command,
        **_PLAIN_STAMP,
        u=st.tuples(_PLAIN, _PLAIN, _PLAIN),
        u_des=st.tuples(_PLAIN, _PLAIN, _PLAIN),
        qp=st.builds(
            QpReport,
            status=st.sampled_from(QP_STATUSES),
            solve_us=_PLAIN,
            used=st.lists(_PLAIN_ID, max_size=5).map(tuple),
            h=_plain_rows(4),
            proximity=st.lists(_PLAIN_ID, max_size=5).map(tuple),
            slack_fov=st.floats(0.0, 1e300),
            slack_distance=st.floats(0.0, 1e300),
        ),
    ),
    state=st.builds(
        WorldState,
        **_PLAIN_STAMP,
        poses=_plain_rows(4),
        edges=st.lists(st.tuples(_PLAIN_ID, _PLAIN_ID), max_size=6).map(tuple),
        extra=st.fixed_dictionaries(
            {"hover": st.lists(_PLAIN_ID, max_size=4), "rejected": st.integers(0, 10**9), "wait_us": _PLAIN}
        ),
    ),
)
def test_plain_messages_take_the_shortcut_and_equal_the_round_trip(det, cmd, state):
    for msg, kind in ((det, "detections"), (cmd, "cmd"), (state, "world_state")):
        lossless = getattr(messages, f"lossless_{kind}")
        encode = getattr(messages, f"encode_{kind}")
        assert _assert_lossless_is_the_round_trip(msg, lossless, encode, messages.DECODERS[kind])
