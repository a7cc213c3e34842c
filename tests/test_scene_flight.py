"""The flight in Foxglove (swarm_runtime.bag.scene_flight): a flight's recording, built here with the
project's recording writer (world states, the supervisor's events, the vehicles' reports), exported with
``swarm export --foxglove`` and read back: the events as a typed channel and as ``foxglove.Log`` lines at
the level of their kind, each vehicle's mode, armed state and battery on its own channel, every schema
and message by Foxglove's rules, and the layout's flight panels on what the export wrote. Then the live
viewer's pipeline: every event published, none superseded."""

from __future__ import annotations

import json
import time
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest
from foxglove_proto import message_class
from foxglove_rules import foxglove_schema_errors, message_errors
from mcap.reader import make_reader

from swarm_runtime import cli
from swarm_runtime.bag.recording import RecordingWriter
from swarm_runtime.bag.scene import SceneBuilder
from swarm_runtime.bag.scene_channels import json_schemas, layout_json
from swarm_runtime.bag.scene_flight import MODES, event_level, vehicle_message
from swarm_runtime.bag.viewer import LiveView
from swarm_runtime.scenario import load_scenario
from swarm_runtime.wire import keys, messages
from swarm_runtime.wire.vehicle_messages import VehicleReport, VehicleRow, encode_vehicle_report

RUN = "flight1"
DT = 0.02
TICKS = 60
#: tick -> the supervisor's events then
EVENTS = {
    0: [messages.WorldEvent(0, 0.0, "phase", "takeoff", (), "every link up, every pose fresh")],
    20: [messages.WorldEvent(20, 20 * DT, "phase", "run", (), "every drone at 1.00 m")],
    30: [
        messages.WorldEvent(30, 30 * DT, "vehicle", "run", (1,), "mode AUTO.LAND, not commanded"),
        messages.WorldEvent(30, 30 * DT, "hold", "run", (0, 2), "on_vehicle_lost = hold"),
    ],
    45: [messages.WorldEvent(45, 45 * DT, "estop", "done", (0, 1, 2), "operator (world/ctl): estop")],
}
# Foxglove's LogLevel numbers
INFO, WARNING, ERROR = 2, 3, 4


def _rows(tick: int) -> tuple[VehicleRow, ...]:
    """Drone 0 flies on, its battery running down; drone 1 fails safe into AUTO.LAND at tick 30; drone 2
    reports no battery at all."""
    landing = tick >= 30
    return (
        VehicleRow(0, state="flying", mode="OFFBOARD", offboard=True, armed=True, landed="in_air",
                   battery_v=12.4 - 0.01 * tick, battery_v_cell=(12.4 - 0.01 * tick) / 3,
                   battery_pct=90.0 - 0.5 * tick, link_ok=True, sent=tick * 2, failed=0, max_gap=0.04),
        VehicleRow(1, state="lost" if landing else "flying", mode="AUTO.LAND" if landing else "OFFBOARD",
                   offboard=not landing, armed=True, landed="landing" if landing else "in_air",
                   failsafe="Failsafe activated" if landing else None, link_ok=True),
        VehicleRow(2, mode="flying", armed=True, landed="in_air", link_ok=tick < 50),
    )  # fmt: skip


def _write_flight(path: Path) -> None:
    scenario = load_scenario("paper-validation")
    with RecordingWriter(path, scenario_toml=scenario.to_toml()) as w:
        base = 1_700_000_000_000_000_000
        w.write(keys.config(RUN), messages.encode_config(scenario.to_map()), log_time_ns=base)
        for tick in range(TICKS):
            t = tick * DT
            ns = base + round(t * 1e9) + 1
            poses = tuple((d.id, d.pose[0] + 0.01 * tick, d.pose[1], d.pose[2]) for d in scenario.drones)
            w.write(
                keys.world_state(RUN),
                messages.encode_world_state(messages.WorldState(tick, t, poses, ())),
                log_time_ns=ns,
            )
            report = VehicleReport(tick, t, _rows(tick))
            w.write(keys.world_vehicles(RUN), encode_vehicle_report(report), log_time_ns=ns + 1)
            for ev in EVENTS.get(tick, ()):
                w.write(keys.world_events(RUN), messages.encode_world_event(ev), log_time_ns=ns + 2)
        w.write(keys.world_events(RUN), b"\xc1 not msgpack", log_time_ns=base + 10**10)  # dropped, not fatal


@pytest.fixture(scope="module")
def flight(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    tmp = tmp_path_factory.mktemp("flight")
    src, out, layout = tmp / "flight.mcap", tmp / "fox.mcap", tmp / "layout.json"
    _write_flight(src)
    assert cli.main(["export", str(src), "--foxglove", str(out), "--layout", str(layout)]) == 0
    channels: dict[str, tuple[Any, Any]] = {}
    msgs: dict[str, list[tuple[int, bytes]]] = {}
    with open(out, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        for c in summary.channels.values():
            channels[c.topic] = (c, summary.schemas.get(c.schema_id))
        for _, channel, message in reader.iter_messages(log_time_order=True):
            msgs.setdefault(channel.topic, []).append((message.log_time, bytes(message.data)))
    return {"channels": channels, "messages": msgs, "layout": json.loads(layout.read_text())}


def test_the_events_are_a_typed_channel(flight) -> None:
    channel, schema = flight["channels"]["/world/events"]
    assert channel.message_encoding == "json" and schema.name == "swarm.foxglove.SupervisorEvent"
    body = json.loads(schema.data)
    assert foxglove_schema_errors(body, schema.name) == []
    got = [json.loads(data) for _, data in flight["messages"]["/world/events"]]
    want = [ev for tick in sorted(EVENTS) for ev in EVENTS[tick]]
    assert [(m["tick"], m["kind"], m["phase"], m["drones"], m["reason"]) for m in got] == [
        (ev.tick, ev.kind, ev.phase, list(ev.drones), ev.reason) for ev in want
    ]  # the undecodable one dropped
    assert [m["level"] for m in got] == ["INFO", "INFO", "ERROR", "WARNING", "ERROR"]
    assert [m["drone"] for m in got] == [-1, -1, 1, 0, 0]
    for m in got:
        assert message_errors(m, body) == [], m


def test_the_events_are_log_lines_at_their_kinds_level(flight) -> None:
    channel, schema = flight["channels"]["/log"]
    assert schema.name == "foxglove.Log" and schema.encoding == "protobuf"
    log_cls = message_class("foxglove.Log", schema.data)
    lines = [(t, log_cls.FromString(data)) for t, data in flight["messages"]["/log"]]
    assert [line.level for _, line in lines] == [INFO, INFO, ERROR, WARNING, ERROR]
    assert {line.name for _, line in lines} == {"supervisor"}
    assert lines[2][1].message == "[run] vehicle drones [1]: mode AUTO.LAND, not commanded"
    start = flight["messages"]["/log"][0][0]
    for (log_time, line), ev in zip(lines, [e for k in sorted(EVENTS) for e in EVENTS[k]], strict=True):
        stamp = line.timestamp.seconds * 10**9 + line.timestamp.nanos
        assert stamp == log_time == start + round(ev.t * 1e9)  # at the sim time of its tick, like the scene


def test_each_vehicle_on_its_own_channel(flight) -> None:
    schema = json.loads(flight["channels"]["/drone/0/vehicle"][1].data)
    assert foxglove_schema_errors(schema, "vehicle") == []
    by_drone = {i: [json.loads(d) for _, d in flight["messages"][f"/drone/{i}/vehicle"]] for i in (0, 1, 2)}
    assert all(len(rows) == TICKS for rows in by_drone.values())
    for rows in by_drone.values():
        for m in rows:
            assert message_errors(m, schema) == [], m
    d0 = by_drone[0]
    assert [m["battery_pct"] for m in d0] == [90.0 - 0.5 * k for k in range(TICKS)]
    assert d0[10]["armed"] == 1 and d0[10]["offboard"] == 1 and d0[10]["mode"] == "OFFBOARD"
    assert d0[10]["mode_code"] == MODES.index("OFFBOARD") and d0[10]["sent"] == 20
    d1 = by_drone[1]
    assert (d1[29]["mode"], d1[30]["mode"]) == ("OFFBOARD", "AUTO.LAND")
    assert d1[30]["mode_code"] == MODES.index("AUTO.LAND") and d1[30]["offboard"] == 0
    assert d1[30]["landed"] == "landing" and d1[30]["failsafe"] == "Failsafe activated"
    d2 = by_drone[2]
    assert "battery_v_cell" not in d2[0]  # not reported: absent, not null
    assert (d2[49]["link_ok"], d2[50]["link_ok"]) == (1, 0)
    assert d2[0]["mode_code"] == MODES.index("flying")


def test_the_layouts_flight_panels_name_what_the_flight_wrote(flight) -> None:
    layout = flight["layout"]
    assert layout == json.loads(layout_json([0, 1, 2]))
    panels = layout["configById"]
    assert panels["RosOut!log"]["topicToRender"] in flight["channels"]
    schemas = {
        t: json.loads(s.data) for t, (c, s) in flight["channels"].items() if c.message_encoding == "json"
    }
    for name in ("Plot!battery", "Plot!vehicle", "StateTransitions!mode"):
        values = [p["value"] for p in panels[name]["paths"]]
        assert {v.split(".")[0] for v in values} == {f"/drone/{i}/vehicle" for i in (0, 1, 2)}, name
        for value in values:
            topic, field = value.split(".", 1)
            assert field in schemas[topic]["properties"], value
    fields = {p["value"].split(".", 1)[1] for p in panels["Plot!vehicle"]["paths"]}
    assert fields == {"armed", "mode_code"}


def test_a_simulations_export_writes_nothing_on_the_flights_channels(tmp_path: Path) -> None:
    """Not a flight: no event, no vehicle: those channels hold nothing (and the file has none of them)."""
    scenario = load_scenario("paper-validation")
    src, out = tmp_path / "sim.mcap", tmp_path / "fox.mcap"
    with RecordingWriter(src, scenario_toml=scenario.to_toml()) as w:
        poses = tuple((d.id, *d.pose) for d in scenario.drones)
        w.write(
            keys.world_state("s"),
            messages.encode_world_state(messages.WorldState(0, 0.0, poses, ())),
            log_time_ns=1,
        )
    assert cli.main(["export", str(src), "--foxglove", str(out)]) == 0
    with open(out, "rb") as fh:
        topics = {c.topic for c in make_reader(fh).get_summary().channels.values()}
    assert not {t for t in topics if t in ("/world/events", "/log") or t.endswith("/vehicle")}


def test_levels_and_unknown_modes() -> None:
    kinds = ("estop", "vehicle", "land", "hold", "reject", "phase", "landed")
    assert [event_level(k) for k in kinds] == [
        "ERROR",
        "ERROR",
        "WARNING",
        "WARNING",
        "WARNING",
        "INFO",
        "INFO",
    ]
    assert event_level("land", "land") == "INFO"  # the landings that end every flight
    assert event_level("land", "takeoff") == "WARNING" and event_level("estop", "done") == "ERROR"
    assert event_level("a-newer-kind") == "WARNING"
    report = VehicleReport(3, 0.06, (VehicleRow(5, mode="ACRO_TRAINER"),))
    assert vehicle_message(report, report.vehicles[0]) == {
        "tick": 3,
        "t": 0.06,
        "id": 5,
        "mode": "ACRO_TRAINER",
        "mode_code": -1,
    }
    assert foxglove_schema_errors(json_schemas()["event"]) == []
    assert foxglove_schema_errors(json_schemas()["vehicle"]) == []


# ------------------------------------------------------------------------------------ the live view


class _Payload:
    def __init__(self, data: bytes) -> None:
        self.data = data

    def to_bytes(self) -> bytes:
        return self.data


class _Sink:
    def __init__(self) -> None:
        self.items: list[Any] = []

    def log(self, items, log_time_ns=None) -> None:
        self.items.extend(items)


@pytest.mark.timeout(60)
def test_the_live_view_publishes_every_event_and_the_newest_vehicle_report() -> None:
    sink = _Sink()
    view = LiveView(SceneBuilder(load_scenario("paper-validation")), sink, rate=0.5)  # one frame per 2 s
    try:
        time.sleep(0.1)
        evs = [ev for k in sorted(EVENTS) for ev in EVENTS[k]]
        for tick in (10, 11):
            report = encode_vehicle_report(VehicleReport(tick, tick * DT, _rows(tick)))
            view.on_sample(SimpleNamespace(key_expr=keys.world_vehicles(RUN), payload=_Payload(report)))
        for ev in evs:
            payload = _Payload(messages.encode_world_event(ev))
            view.on_sample(SimpleNamespace(key_expr=keys.world_events(RUN), payload=payload))
    finally:
        counts = view.close()
    assert counts.received == 2 + len(evs) and counts.superseded == 1  # the older vehicle report only
    assert counts.published == 1 + len(evs) and counts.ignored == 0
    events = [it.msg for it in sink.items if it.topic == "/world/events"]
    assert [(m["tick"], m["kind"]) for m in events] == [(ev.tick, ev.kind) for ev in evs]  # all, in order
    assert len([it for it in sink.items if it.topic == "/log"]) == len(evs)
    vehicles = [it.msg for it in sink.items if it.topic == "/drone/0/vehicle"]
    assert [m["tick"] for m in vehicles] == [11]


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_swarm_view_serves_a_replayed_flights_events_and_vehicles(tmp_path: Path) -> None:
    """The flight recording replayed onto Zenoh (``swarm replay``) and served by ``swarm view``: a Foxglove
    client gets every event as a log line and each vehicle's reports."""
    import base64

    from foxglove_ws import FoxgloveClient
    from helpers import CLI, ProcessSet, free_endpoint

    src = tmp_path / "flight.mcap"
    _write_flight(src)
    endpoint = free_endpoint()
    topics = ["/log", "/world/events", "/drone/1/vehicle"]
    with ProcessSet(tmp_path / "logs") as ps:
        replay = ps.spawn(
            "replay", [*CLI, "replay", str(src), "--listen", endpoint, "--start-delay", "3", "--rate", "0.5"]
        )
        viewer = ps.spawn("viewer", [*CLI, "view", "--connect", endpoint, "--port", "0"])
        ready = viewer.wait_event("ready", 90.0)
        client = FoxgloveClient(ready["ws"])
        try:
            assert client.pump(lambda: all(client.topic(t) for t in topics), 20)
            client.subscribe(topics)
            client.pump(None, 90.0)  # until the viewer closes at the end of the replay
        finally:
            client.close()
        codes = ps.wait_all([replay, viewer], 90.0)
        assert codes == {"replay": 0, "viewer": 0}, "\n".join(p.describe() for p in ps.procs)
    want = [ev for k in sorted(EVENTS) for ev in EVENTS[k]]
    events = [json.loads(p) for _, p in client.messages("/world/events")]
    assert [(m["tick"], m["kind"]) for m in events] == [(ev.tick, ev.kind) for ev in want]
    log_cls = message_class("foxglove.Log", base64.b64decode(client.topic("/log")["schema"]))
    lines = [log_cls.FromString(p) for _, p in client.messages("/log")]
    assert [line.level for line in lines] == [INFO, INFO, ERROR, WARNING, ERROR]
    vehicle = [json.loads(p) for _, p in client.messages("/drone/1/vehicle")]
    assert vehicle and vehicle[-1]["mode"] == "AUTO.LAND" and vehicle[-1]["offboard"] == 0


def test_the_mode_numbers_cover_a_crazyflies_states() -> None:
    from swarm_runtime.hardware.crazyflie.status import CRAZYFLIE_MODES

    assert MODES[-len(CRAZYFLIE_MODES) :] == CRAZYFLIE_MODES
    assert len(set(MODES)) == len(MODES)
