"""The hardware mode's messages: world/events, world/poses, world/ctl (round trips, defects, schemas)."""

from __future__ import annotations

import json
import math
import random

import msgpack
import pytest

from swarm_runtime.errors import DecodeError
from swarm_runtime.wire import messages
from swarm_runtime.wire.messages import (
    SCHEMAS,
    PoseReport,
    WorldEvent,
    decode,
    decode_ctl,
    decode_pose_report,
    decode_world_event,
    encode_ctl,
    encode_pose_report,
    encode_world_event,
)

EVENT = WorldEvent(40, 0.8, "land", "run", (1,), "pose 0.41 s old > pose_timeout 0.3 s")
POSES = PoseReport(40, 0.8, "mavlink", ((0, 2.0, 3.0, 0.1, 0.02), (1, 5.0, 3.8, -0.1, 0.4)), ((0, 1.01),))


def pack(obj) -> bytes:
    return msgpack.packb(obj, use_bin_type=True)


def test_round_trips() -> None:
    assert decode_world_event(encode_world_event(EVENT)) == EVENT
    assert decode_pose_report(encode_pose_report(POSES)) == POSES
    assert decode("world_events", encode_world_event(EVENT)) == EVENT
    for cmd in ("stop", "estop"):
        assert decode_ctl(encode_ctl(cmd)) == cmd
    with pytest.raises(ValueError):
        encode_ctl("land")


@pytest.mark.parametrize(
    ("decoder", "obj", "field"),
    [
        (decode_world_event, {"tick": 1, "t": 0.0, "kind": "land", "phase": "run", "drones": [-1], "reason": ""}, "drones[0]"),
        (decode_world_event, {"tick": 1, "t": 0.0, "kind": 3, "phase": "run", "drones": [], "reason": ""}, "kind"),
        (decode_world_event, {"tick": 1, "t": 0.0, "kind": "land", "drones": [], "reason": ""}, "phase"),
        (decode_pose_report, {"tick": 1, "t": 0.0, "source": "m", "poses": [[0, 1.0, 2.0, math.nan, 0.0]]}, "poses[0][3]"),
        (decode_pose_report, {"tick": 1, "t": 0.0, "source": "m", "poses": [[0, 1.0, 2.0, 0.0]]}, "poses[0]"),
        (decode_pose_report, {"tick": 1, "t": 0.0, "source": "m", "poses": [], "z": [[0, "x"]]}, "z[0][1]"),
        (decode_ctl, {"cmd": "land"}, "cmd"),
        (decode_ctl, {"command": "stop"}, "cmd"),
    ],
)  # fmt: skip
def test_a_defect_is_one_decode_error_naming_the_field(decoder, obj, field) -> None:
    with pytest.raises(DecodeError) as exc:
        decoder(pack(obj))
    assert exc.value.field == field


def test_garbage_never_gets_through() -> None:
    rng = random.Random(7)
    good = [encode_world_event(EVENT), encode_pose_report(POSES), encode_ctl("stop")]
    for _ in range(3000):
        data = bytearray(rng.choice(good))
        for _ in range(rng.randint(1, 4)):
            data[rng.randrange(len(data))] = rng.randrange(256)
        for kind in ("world_events", "world_poses", "world_ctl"):
            try:
                out = decode(kind, bytes(data))
            except DecodeError:
                continue
            if kind == "world_poses":
                assert all(math.isfinite(v) for row in out.poses for v in row[1:])
            elif kind == "world_ctl":
                assert out in ("stop", "estop")


@pytest.mark.parametrize("kind", ["world_events", "world_poses", "world_ctl"])
def test_every_schema_property_has_a_type(kind) -> None:
    schema = SCHEMAS[kind]
    assert json.loads(json.dumps(schema)) == schema and schema["type"] == "object"

    def nodes(s):
        yield s
        for sub in s.get("properties", {}).values():
            yield from nodes(sub)
        if isinstance(s.get("items"), dict):
            yield from nodes(s["items"])
        for sub in s.get("prefixItems", []):
            yield from nodes(sub)

    for node in nodes(schema):
        assert "type" in node, node  # Foxglove drops a topic with a typeless property
    assert set(schema["required"]) <= set(schema["properties"])
    assert kind in messages.DECODERS
