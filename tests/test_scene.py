"""Tests of swarm_runtime.bag.scene: the scene builder, and every JSON Schema it writes against Foxglove's rules
(:mod:`foxglove_rules` says what they are and where they come from).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pytest
from foxglove_proto import drone_poses, message_class
from foxglove_rules import foxglove_schema_errors, message_errors
from helpers import record_run
from mcap.reader import make_reader

from swarm_runtime import cli
from swarm_runtime.bag.scene import SCENE_TOPIC, SceneBuilder, qp_message
from swarm_runtime.bag.scene_channels import json_schemas, layout_json
from swarm_runtime.scenario import load_scenario
from swarm_runtime.wire.messages import Command, QpReport, WorldState

# ------------------------------------------------------------------------------------ the checker itself


@pytest.mark.parametrize(
    ("schema", "why"),
    [
        ({"type": "object", "properties": {"status": {"enum": ["a", "b"]}}}, "Unsupported type undefined"),
        ({"type": "object", "properties": {"x": {"type": ["number", "null"]}}}, "Unsupported type"),
        ({"type": "object", "properties": {"x": {"type": "null"}}}, "Unsupported type"),
        ({"type": "object", "properties": {"v": {"type": "array"}}}, "without one items"),
        (
            {"type": "object", "properties": {"v": {"type": "array", "prefixItems": [{"type": "number"}]}}},
            "items",
        ),
        (
            {
                "type": "object",
                "properties": {"v": {"type": "array", "items": {"type": "array", "items": {}}}},
            },
            "array item",
        ),
        ({"type": "object", "properties": {"o": {"properties": {}}}}, "Unsupported type"),
        (
            {"type": "object", "properties": {"o": {"type": "object", "properties": {"e": {"enum": [1]}}}}},
            "o.e",
        ),
        ({"type": "object", "properties": {"s": {"oneOf": [{"type": "string"}]}}}, "oneOf"),
        ({"properties": {}}, '"type": "object"'),
        (
            {"type": "object", "properties": {"b": {"type": "string", "contentEncoding": "hex"}}},
            "contentEncoding",
        ),
    ],
)
def test_the_checker_rejects_what_foxglove_rejects(schema: dict[str, Any], why: str) -> None:
    errors = foxglove_schema_errors(schema, "t")
    assert errors and any(why in e for e in errors), errors


def test_the_checker_accepts_what_foxglove_reads() -> None:
    schema = {
        "type": "object",
        "properties": {
            "a": {"type": "number"},
            "b": {"type": "integer", "minimum": 0},
            "c": {"type": "boolean"},
            "d": {"type": "string", "enum": ["x", "y"]},
            "e": {"type": "string", "contentEncoding": "base64"},
            "f": {"type": "array", "items": {"type": "object", "properties": {"g": {"type": "number"}}}},
            "h": {"type": "object"},
            "k": {"oneOf": [{"title": "A", "const": 0}, {"title": "B", "const": 1}]},
        },
    }
    assert foxglove_schema_errors(schema) == []


def test_the_old_qp_schema_is_rejected_and_the_new_one_passes() -> None:
    old = {
        "type": "object",
        "properties": {"status": {"enum": ["optimal", "relaxed"]}, "solve_us": {"type": "number"}},
    }
    assert foxglove_schema_errors(old) == ["Unsupported type undefined for status"]
    assert foxglove_schema_errors(json_schemas()["qp"]) == []


def test_every_builder_schema_passes() -> None:
    for kind, schema in json_schemas().items():
        assert foxglove_schema_errors(schema, kind) == [], kind


# ------------------------------------------------------------------------------------ a real export


@pytest.fixture(scope="module")
def export(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    tmp = tmp_path_factory.mktemp("scene")
    src = record_run(tmp, "paper-coverage", 2)
    out = tmp / "fox.mcap"
    layout = tmp / "layout.json"
    assert cli.main(["export", str(src), "--foxglove", str(out), "--layout", str(layout)]) == 0
    channels: dict[str, tuple[Any, Any]] = {}
    messages: dict[str, list[bytes]] = {}
    with open(out, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        for c in summary.channels.values():
            channels[c.topic] = (c, summary.schemas.get(c.schema_id))
        for _, channel, message in reader.iter_messages():
            messages.setdefault(channel.topic, []).append(bytes(message.data))
    return {"channels": channels, "messages": messages, "layout": layout}


def test_every_json_schema_of_a_real_export_passes_foxglove_rules(export) -> None:
    json_channels = {t: cs for t, cs in export["channels"].items() if cs[0].message_encoding == "json"}
    assert len(json_channels) == 3 * 6 + 2  # six per drone, /world/metrics, /world/qp
    for topic, (_, schema) in json_channels.items():
        assert schema is not None and schema.encoding == "jsonschema", topic
        body = json.loads(schema.data)
        assert foxglove_schema_errors(body, schema.name) == [], topic
        msgs = export["messages"].get(topic, [])
        assert msgs, f"{topic}: no message"
        for data in msgs:
            assert message_errors(json.loads(data), body) == [], topic
    # the rest are Foxglove's own protobuf schemas
    others = {t for t in export["channels"] if t not in json_channels}
    assert others == {"/scene", "/room"}
    assert all(export["channels"][t][1].encoding == "protobuf" for t in others)


def test_the_layout_names_only_exported_topics(export) -> None:
    layout = json.loads(Path(export["layout"]).read_text())
    assert layout == json.loads(layout_json([0, 1, 2]))  # paper-coverage's drones
    assert {"configById", "layout", "globalVariables", "userNodes", "playbackConfig"} <= set(layout)
    kinds = {panel.split("!")[0] for panel in layout["configById"]}
    assert {"3D", "Plot", "StateTransitions"} <= kinds

    def leaves(node: Any) -> list[str]:
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(node["second"])

    assert sorted(leaves(layout["layout"])) == sorted(layout["configById"])
    schemas = {
        t: json.loads(s.data) for t, (c, s) in export["channels"].items() if c.message_encoding == "json"
    }
    three_d = layout["configById"]["3D!swarm"]
    assert set(three_d["topics"]) <= set(export["channels"]) and three_d["followTf"] == "world"
    paths = [
        p["value"]
        for cfg in layout["configById"].values()
        for p in cfg.get("paths", [])
        if not _is_number(p["value"])
    ]
    assert paths
    flight = json_schemas()["vehicle"]  # a simulation writes no message on the flight's channels
    for path in paths:
        topic, field = path.split(".", 1)
        if topic.endswith("/vehicle"):
            assert field in flight["properties"], path
            continue
        assert topic in schemas, path
        assert field in schemas[topic]["properties"], path
    assert layout["configById"]["RosOut!log"]["topicToRender"] == "/log"


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


# ------------------------------------------------------------------------------------ the builder


def _cmd(tick: int, status: str = "optimal", h=((1, 0.5, 0.7, 2.0),), **qp_extra: Any) -> Any:
    qp = QpReport(status, 12.5, tuple(r[0] for r in h), h, **qp_extra)
    return Command(tick, tick * 0.02, (0.1, 0.0, 0.2), (0.2, 0.0, 0.0), qp)


def test_qp_message_carries_proximity_rows_and_slacks() -> None:
    plain = qp_message(_cmd(3))
    assert plain["status"] == "optimal" and plain["status_code"] == 0
    assert plain["proximity"] == [] and plain["slack_fov"] == 0.0 and plain["slack_distance"] == 0.0
    newer = qp_message(_cmd(3, "relaxed", proximity=(4,), slack_fov=0.25, slack_distance=0.125))
    assert newer["proximity"] == [4] and newer["slack_fov"] == 0.25 and newer["slack_distance"] == 0.125
    assert newer["status_code"] == 2
    schema = json_schemas()["qp"]
    assert message_errors(plain, schema) == [] and message_errors(newer, schema) == []


def test_world_state_scene_carries_the_tick_and_guards_the_first_edges() -> None:
    scenario = load_scenario("paper-coverage")
    builder = SceneBuilder(scenario)
    for i in scenario.drone_ids:
        builder.command(i, _cmd(0, h=((9, 0.1 * (i + 1), 0.3, -0.2),)))
    ws0 = WorldState(0, 0.0, ((0, 1.0, 1.0, 0.0), (1, 2.0, 1.0, 3.1), (2, 1.0, 3.0, -1.0)), ((0, 1), (1, 0)))
    items = {it.topic: it for it in builder.world_state(ws0, 1_000)}
    assert set(items) >= {SCENE_TOPIC, "/world/metrics", "/world/qp", "/drone/0/pose"}
    summary = items["/world/qp"].msg
    assert summary["min_h1"] == pytest.approx(0.1) and summary["min_h3"] == -0.2 and summary["n_optimal"] == 3
    metrics = items["/world/metrics"].msg
    assert metrics["min_distance_guarded"] == 1.0 and metrics["initial_edges_kept"] == 2
    assert [(p["i"], p["j"], p["guarded"]) for p in metrics["pairs"]] == [
        (0, 1, True),
        (0, 2, False),
        (1, 2, False),
    ]
    # later edges do not change which pairs are guarded
    ws1 = WorldState(1, 0.02, ws0.poses, ((0, 2),))
    metrics1 = {it.topic: it for it in builder.world_state(ws1, 2_000)}["/world/metrics"].msg
    assert metrics1["initial_edges_kept"] == 0 and metrics1["min_distance_guarded"] == 1.0
    for it in builder.world_state(ws1, 3_000):
        if it.kind != "scene":
            assert message_errors(it.msg, json_schemas()[it.kind]) == [], it.kind
    # the scene, decoded with the schema the SDK advertises for it
    update_cls = message_class("foxglove.SceneUpdate", items[SCENE_TOPIC].msg.get_schema().data)
    update = update_cls.FromString(items[SCENE_TOPIC].msg.encode())
    poses = drone_poses(update)
    assert poses == {
        i: (0, x, y, pytest.approx(math.sin(th / 2)), pytest.approx(math.cos(th / 2)))
        for i, x, y, th in ws0.poses
    }
    pairs = next(e for e in update.entities if e.id == "guarded pairs")
    assert [t.text for t in pairs.texts] == ["1.00 m"]  # the guarded pair (0, 1), 1 m apart
    drone0 = next(e for e in update.entities if e.id == "drone 0")
    assert len(drone0.triangles) == 1 and len(drone0.lines) == 2  # FOV wedge; its outline, its edge to 1
