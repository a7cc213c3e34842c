"""Tests of swarm_runtime.bag.export: `swarm export FILE --foxglove OUT` writes an MCAP file Foxglove reads.

The export is read back with ``mcap.reader.make_reader`` only. The SceneUpdate messages are protobuf;
there is no protobuf package here, so a small wire-format decoder below reads them, taking the field
numbers from the FileDescriptorSet the file itself carries as its schema.
"""

from __future__ import annotations

import json
import math
import os
import struct
import subprocess
import sys
from pathlib import Path

import msgpack
import pytest
from helpers import record_run
from mcap.reader import make_reader
from mcap.writer import Writer

from swarm_runtime import cli

REPO = Path(__file__).resolve().parents[1]


# ------------------------------------------------------------------------------------------ protobuf


def _varint(buf: bytes, i: int) -> tuple[int, int]:
    shift = out = 0
    while True:
        b = buf[i]
        i += 1
        out |= (b & 0x7F) << shift
        if not b & 0x80:
            return out, i
        shift += 7


def pb_fields(buf: bytes) -> list[tuple[int, object]]:
    """(field number, value) of a protobuf message: int for varints, float for fixed64/32, bytes for
    length-delimited fields."""
    i, out = 0, []
    while i < len(buf):
        key, i = _varint(buf, i)
        number, wire = key >> 3, key & 7
        if wire == 0:
            value, i = _varint(buf, i)
        elif wire == 1:
            value = struct.unpack_from("<d", buf, i)[0]
            i += 8
        elif wire == 2:
            n, i = _varint(buf, i)
            value = bytes(buf[i : i + n])
            i += n
        elif wire == 5:
            value = struct.unpack_from("<f", buf, i)[0]
            i += 4
        else:
            raise ValueError(f"wire type {wire}")
        out.append((number, value))
    return out


def descriptor_fields(fds: bytes) -> dict[str, dict[str, int]]:
    """``package.Message`` -> {field name: number}, from a serialized FileDescriptorSet."""
    out: dict[str, dict[str, int]] = {}
    for number, file_proto in pb_fields(fds):
        if number != 1:  # FileDescriptorSet.file
            continue
        items = pb_fields(file_proto)
        package = next((v.decode() for n, v in items if n == 2), "")
        for n, message in items:
            if n != 4:  # FileDescriptorProto.message_type
                continue
            name, fields = "", {}
            for m, v in pb_fields(message):
                if m == 1:
                    name = v.decode()
                elif m == 2:  # DescriptorProto.field
                    f = dict(pb_fields(v))
                    fields[f[1].decode()] = f[3]  # FieldDescriptorProto.name, .number
            out[f"{package}.{name}"] = fields
    return out


class Proto:
    """A decoded message: ``get(name)`` (first value) and ``all(name)`` by field name."""

    def __init__(self, data: bytes, type_name: str, fields: dict[str, dict[str, int]]) -> None:
        self.items = pb_fields(data)
        self.numbers = fields[type_name]

    def all(self, name: str) -> list[object]:
        n = self.numbers[name]
        return [v for k, v in self.items if k == n]

    def get(self, name: str, default: object = None) -> object:
        values = self.all(name)
        return values[0] if values else default


# ------------------------------------------------------------------------------------------ fixtures


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    tmp = tmp_path_factory.mktemp("export")
    return record_run(tmp, "paper-validation", 3)


@pytest.fixture(scope="module")
def source(recording: Path) -> dict[str, object]:
    """The recording read without swarm_runtime: world states, cmds per drone, scenario text, start."""
    states, cmds = [], {}
    with open(recording, "rb") as fh:
        reader = make_reader(fh)
        start = reader.get_summary().statistics.message_start_time
        scenario = next(m.metadata["toml"] for m in reader.iter_metadata() if m.name == "scenario")
        for _, channel, message in reader.iter_messages():
            parts = channel.topic.split("/")
            if parts[-1] == "state":
                states.append(msgpack.unpackb(message.data, raw=False))
            elif parts[-1] == "cmd":
                cmds.setdefault(int(parts[-2]), []).append(msgpack.unpackb(message.data, raw=False))
    states.sort(key=lambda m: m["tick"])
    for rows in cmds.values():
        rows.sort(key=lambda m: m["tick"])
    return {"states": states, "cmds": cmds, "scenario": scenario, "start": start}


@pytest.fixture(scope="module")
def exported(recording: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, object]:
    out = tmp_path_factory.mktemp("fox") / "pv-foxglove.mcap"
    code = cli.main(["export", str(recording), "--foxglove", str(out)])
    assert code == 0
    with open(out, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        messages: dict[str, list[tuple[int, bytes]]] = {}
        for _, channel, message in reader.iter_messages(log_time_order=True):
            messages.setdefault(channel.topic, []).append((message.log_time, bytes(message.data)))
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        attachments = {a.name: bytes(a.data) for a in reader.iter_attachments()}
    channels = {c.topic: (c, summary.schemas.get(c.schema_id)) for c in summary.channels.values()}
    return {
        "path": out,
        "channels": channels,
        "messages": messages,
        "metadata": metadata,
        "attachments": attachments,
    }


# ------------------------------------------------------------------------------------------ tests


def test_scene_channel_has_the_foxglove_schema(exported) -> None:
    channel, schema = exported["channels"]["/scene"]
    assert schema is not None
    assert schema.name == "foxglove.SceneUpdate"
    # what foxglove-sdk writes for its well-known types: protobuf, with a FileDescriptorSet schema
    assert schema.encoding == "protobuf"
    assert channel.message_encoding == "protobuf"
    fields = descriptor_fields(schema.data)
    assert {"entities", "deletions"} <= set(fields["foxglove.SceneUpdate"])
    assert {"id", "frame_id", "arrows", "lines", "triangles"} <= set(fields["foxglove.SceneEntity"])


def test_json_channels_have_json_schemas(exported, source) -> None:
    drones = sorted({p[0] for p in source["states"][0]["poses"]})
    expected = {f"/drone/{i}/{k}" for i in drones for k in ("h", "u", "u_des", "qp", "pose", "detections")}
    expected |= {"/world/metrics", "/world/qp"}
    json_topics = {t for t, (c, _) in exported["channels"].items() if c.message_encoding == "json"}
    assert json_topics == expected
    for topic in json_topics:
        channel, schema = exported["channels"][topic]
        assert schema is not None and schema.encoding == "jsonschema", topic
        body = json.loads(schema.data)
        assert body["type"] == "object" and body["title"].startswith("swarm.foxglove."), topic
        required = body.get("required", [])
        for _, data in exported["messages"][topic]:
            msg = json.loads(data)
            assert all(key in msg for key in required), (topic, msg)


def test_one_scene_per_tick_at_sim_time(exported, source) -> None:
    states = source["states"]
    scenes = exported["messages"]["/scene"]
    assert len(scenes) == len(states)
    times = [t for t, _ in scenes]
    assert times == [source["start"] + round(s["t"] * 1e9) for s in states]
    assert all(b > a for a, b in zip(times, times[1:], strict=False))
    # every JSON channel uses the same clock
    for t, data in exported["messages"]["/world/metrics"]:
        assert t == source["start"] + round(json.loads(data)["t"] * 1e9)
    assert len(exported["messages"]["/room"]) == 1


def test_scene_entities_are_the_drones(exported, source) -> None:
    _, schema = exported["channels"]["/scene"]
    fields = descriptor_fields(schema.data)
    states = source["states"]
    for (_, data), state in zip(exported["messages"]["/scene"], states, strict=True):
        update = Proto(data, "foxglove.SceneUpdate", fields)
        entities = [Proto(e, "foxglove.SceneEntity", fields) for e in update.all("entities")]
        pairs = [e for e in entities if e.get("id") == b"guarded pairs"]
        entities = [e for e in entities if e.get("id") != b"guarded pairs"]
        assert len(pairs) == 1
        assert len(entities) == len(state["poses"])
        poses = {f"drone {p[0]}": p for p in state["poses"]}
        edges = {}
        for i, _j in state["edges"]:
            edges[i] = edges.get(i, 0) + 1
        for entity in entities:
            name = entity.get("id").decode()
            assert entity.get("frame_id") == b"world"
            _, x, y, theta = poses.pop(name)
            arrows = entity.all("arrows")
            assert len(arrows) == 1
            pose = Proto(
                Proto(arrows[0], "foxglove.ArrowPrimitive", fields).get("pose"), "foxglove.Pose", fields
            )
            pos = Proto(pose.get("position", b""), "foxglove.Vector3", fields)
            quat = Proto(pose.get("orientation", b""), "foxglove.Quaternion", fields)
            assert pos.get("x", 0.0) == pytest.approx(x, abs=1e-12)
            assert pos.get("y", 0.0) == pytest.approx(y, abs=1e-12)
            yaw = 2 * math.atan2(quat.get("z", 0.0), quat.get("w", 0.0))
            assert math.remainder(yaw - theta, 2 * math.pi) == pytest.approx(0.0, abs=1e-9)
            assert len(entity.all("triangles")) == 1  # the FOV wedge
            drone = int(name.split()[1])
            lines = [Proto(raw, "foxglove.LinePrimitive", fields) for raw in entity.all("lines")]
            detection = [
                ln for ln in lines if ln.get("type", 0) == 2
            ]  # LINE_LIST; the wedge outline is a strip
            n_points = sum(len(ln.all("points")) for ln in detection)
            assert n_points == 2 * edges.get(drone, 0)
        assert not poses


def test_json_series_equal_the_recording(exported, source) -> None:
    for drone, rows in source["cmds"].items():
        h = [json.loads(d) for _, d in exported["messages"][f"/drone/{drone}/h"]]
        u = [json.loads(d) for _, d in exported["messages"][f"/drone/{drone}/u"]]
        qp = [json.loads(d) for _, d in exported["messages"][f"/drone/{drone}/qp"]]
        assert len(h) == len(u) == len(qp) == len(rows)
        for cmd, hm, um, qm in zip(rows, h, u, qp, strict=True):
            assert hm["tick"] == cmd["tick"]
            assert [[n["id"], n["h1"], n["h2"], n["h3"]] for n in hm["neighbors"]] == cmd["qp"]["h"]
            if cmd["qp"]["h"]:
                assert hm["min_h1"] == min(r[1] for r in cmd["qp"]["h"])
            assert [um["vx"], um["vy"], um["omega"]] == cmd["u"]
            assert qm["status"] == cmd["qp"]["status"] and qm["solve_us"] == cmd["qp"]["solve_us"]
    assert any(json.loads(d)["neighbors"] for _, d in exported["messages"]["/drone/0/h"])


def test_scenario_is_copied(exported, source) -> None:
    assert exported["metadata"]["scenario"]["toml"] == source["scenario"]
    assert exported["attachments"]["scenario.toml"].decode() == source["scenario"]
    assert "sim time" in exported["metadata"]["export"]["log_time"]


def test_two_exports_in_one_process_do_not_mix(recording: Path, exported, tmp_path: Path) -> None:
    out = tmp_path / "again.mcap"
    assert cli.main(["export", str(recording), "--foxglove", str(out)]) == 0
    with open(out, "rb") as fh:
        summary = make_reader(fh).get_summary()
    assert sorted(c.topic for c in summary.channels.values()) == sorted(exported["channels"])
    assert summary.statistics.message_count == sum(len(v) for v in exported["messages"].values())
    assert [p.name for p in tmp_path.iterdir()] == ["again.mcap"]  # no temporary file left


def _foreign(path: Path) -> Path:
    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start(profile="", library="other")
        cid = w.register_channel(topic="/imu", message_encoding="json", schema_id=0)
        w.add_message(channel_id=cid, log_time=1, publish_time=1, data=b"{}")
        w.finish()
    return path


@pytest.mark.parametrize("kind", ["empty", "random", "foreign", "same-file"])
def test_bad_input_exits_2_with_one_line(kind: str, recording: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "out.mcap"
    if kind == "empty":
        src = tmp_path / "empty.mcap"
        src.write_bytes(b"")
    elif kind == "random":
        src = tmp_path / "random.mcap"
        src.write_bytes(os.urandom(3000))
    elif kind == "foreign":
        src = _foreign(tmp_path / "foreign.mcap")
    else:
        src = tmp_path / "copy.mcap"
        src.write_bytes(recording.read_bytes())
        out = src
    before = src.read_bytes()
    code = cli.main(["export", str(src), "--foxglove", str(out)])
    err = capsys.readouterr().err
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("swarm: "), err
    assert "Traceback" not in err
    assert src.read_bytes() == before
    if kind != "same-file":
        assert not out.exists()


def test_cli_subprocess_no_traceback(tmp_path: Path) -> None:
    src = _foreign(tmp_path / "foreign.mcap")
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "swarm_runtime.cli",
            "export",
            str(src),
            "--foxglove",
            str(tmp_path / "o.mcap"),
        ],
        capture_output=True,
        text=True,
        timeout=60,
        env={**os.environ, "PYTHONPATH": str(REPO)},
    )
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1 and proc.stderr.startswith("swarm: ")
    assert "Traceback" not in proc.stderr


# ------------------------------------------------------------------------------------------ swarm info


def test_info_reads_at_80_columns_and_points_at_the_export(recording: Path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "swarm_runtime.cli", "info", str(recording)],
        capture_output=True,
        text=True,
        timeout=60,
        env={**os.environ, "PYTHONPATH": str(REPO), "COLUMNS": "80"},
    )
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert max(len(line.rstrip()) for line in lines) <= 80, proc.stdout
    as_json = json.loads(
        subprocess.run(
            [sys.executable, "-m", "swarm_runtime.cli", "info", str(recording), "--json"],
            capture_output=True,
            text=True,
            timeout=60,
            env={**os.environ, "PYTHONPATH": str(REPO)},
        ).stdout
    )
    run = as_json["run"]
    assert run and sum(run in line for line in lines) == 1  # the run id once
    # full keys in --json, relative ones in the table, each channel once
    topics = {c["topic"]: c for c in as_json["channels"]}
    assert all(t.startswith(f"swarm/{run}/") for t in topics)
    rows = {
        line.split()[0]: line
        for line in lines
        if line.strip() and line.split()[0] in {t.removeprefix(f"swarm/{run}/") for t in topics}
    }
    assert set(rows) == {t.removeprefix(f"swarm/{run}/") for t in topics}
    assert "liveliness (world)" in rows["world/alive"] and "liveliness (drone)" in rows["drone/0/alive"]
    assert "command" in rows["drone/0/cmd"] and rows["drone/0/cmd"].split()[-1] == str(
        topics[f"swarm/{run}/drone/0/cmd"]["messages"]
    )
    assert topics[f"swarm/{run}/drone/0/alive"]["kind"] == "liveliness (drone)"
    # raw recordings stay msgpack, and say where a Foxglove copy comes from, in one line
    fmt = [line for line in lines if line.startswith("format")]
    assert len(fmt) == 1 and "msgpack" in fmt[0] and "swarm export FILE --foxglove" in fmt[0]
    assert {c["encoding"] for c in as_json["channels"]} == {"msgpack"}


def test_export_writes_the_layout(recording: Path, tmp_path: Path) -> None:
    from swarm_runtime.bag.scene_channels import layout_json

    out, layout = tmp_path / "x.mcap", tmp_path / "swarm-layout.json"
    assert cli.main(["export", str(recording), "--foxglove", str(out), "--layout", str(layout)]) == 0
    assert json.loads(layout.read_text()) == json.loads(layout_json([0, 1, 2]))


def test_the_layout_covers_every_drone_of_the_run(tmp_path: Path) -> None:
    """Twelve drones: u vs u_des, solve time and QP status of each, all on topics the export wrote."""
    from swarm_runtime.bag.scene_channels import layout_json

    src = record_run(tmp_path, "ring-12", 0.1, "--drones-per-process", "12")
    out, layout_file = tmp_path / "ring.mcap", tmp_path / "ring-layout.json"
    assert cli.main(["export", str(src), "--foxglove", str(out), "--layout", str(layout_file)]) == 0
    panels = json.loads(layout_file.read_text())["configById"]
    ids = range(12)

    def values(panel: str) -> set[str]:
        return {p["value"] for p in panels[panel]["paths"]}

    assert values("Plot!u") == {
        f"/drone/{i}/{u}.{c}" for i in ids for u in ("u", "u_des") for c in ("vx", "omega")
    }
    assert values("Plot!solve") == {"/world/qp.max_solve_us"} | {f"/drone/{i}/qp.solve_us" for i in ids}
    assert values("StateTransitions!status") == {f"/drone/{i}/qp.status" for i in ids}
    with open(out, "rb") as fh:
        summary = make_reader(fh).get_summary()
    schemas = {
        c.topic: json.loads(summary.schemas[c.schema_id].data)
        for c in summary.channels.values()
        if c.message_encoding == "json"
    }
    for panel in ("Plot!u", "Plot!solve", "StateTransitions!status"):
        for value in values(panel):
            topic, field = value.split(".", 1)
            assert field in schemas[topic]["properties"], value
    # the panels over the swarm are the shipped ones
    shipped = json.loads(layout_json())
    assert panels["Plot!min_h"] == shipped["configById"]["Plot!min_h"]
    assert json.loads(layout_file.read_text())["layout"] == shipped["layout"]
