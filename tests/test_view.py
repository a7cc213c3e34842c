"""``swarm view`` on real runs: a Foxglove WebSocket client sees the recorded run; a stalled client costs the
run nothing; the viewer's credentials cannot write; ``swarm run --view`` serves its run.

Runs are started by hand (``swarm credentials``, a world with ``--credentials`` and ``--wait-recorder``,
the viewer, then the recorder and the agents), so the viewer and its client are in place before tick 0.
The client is :class:`foxglove_ws.FoxgloveClient` (the ``websockets`` package, Foxglove's subprotocol);
scenes are decoded with the protobuf descriptor the server advertises.
"""

from __future__ import annotations

import base64
import contextlib
import json
import math
import re
import secrets
import signal
import time
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest
import zenoh
from foxglove_proto import drone_poses, message_class
from foxglove_rules import foxglove_schema_errors, message_errors
from foxglove_ws import SUBPROTOCOLS, FoxgloveClient
from helpers import CLI, Proc, ProcessSet, clean_env, free_endpoint, last_json_object, record_run, wait_for

from swarm_runtime.bag.recording import Recording
from swarm_runtime.bag.scene import SceneBuilder
from swarm_runtime.bag.scene_channels import layout_json
from swarm_runtime.bag.viewer import LiveView
from swarm_runtime.scenario import load_scenario, with_overrides
from swarm_runtime.wire import keys, messages
from swarm_runtime.wire.credentials import RunCredentials
from swarm_runtime.wire.transport import AGENT_RUNTIME_ENV, client_config, open_session

PART_TIMEOUT = 90.0


class Run:
    """One run started by hand with credentials: world first, then whatever the test adds."""

    def __init__(self, ps: ProcessSet, tmp: Path, scenario: str, duration: float) -> None:
        self.ps, self.scenario_name, self.duration = ps, scenario, duration
        self.scenario = with_overrides(load_scenario(scenario), duration=duration)
        self.run = f"view-{secrets.token_hex(3)}"
        self.endpoint = free_endpoint()
        self.out = tmp / "run.mcap"
        self.creds_dir = tmp / "creds"
        made = ps.run(
            "credentials",
            [*CLI, "credentials", scenario, "--run", self.run, "--out", str(self.creds_dir)],
            60,
        )
        assert made.returncode == 0, made.describe()
        self.creds = RunCredentials.from_file(self.creds_dir / "run.json")
        self.world = ps.spawn(
            "world",
            [
                *CLI,
                "world",
                scenario,
                "--listen",
                self.endpoint,
                "--run",
                self.run,
                "--wait-recorder",
                "--duration",
                str(duration),
                "--credentials",
                str(self.creds_dir / "run.json"),
            ],
        )
        self.world.wait_event("listening", PART_TIMEOUT)
        self.parts: list[Proc] = [self.world]

    def viewer(self, *extra: str) -> tuple[Proc, dict[str, Any]]:
        viewer = self.ps.spawn(
            "viewer",
            [
                *CLI,
                "view",
                "--connect",
                self.endpoint,
                "--run",
                self.run,
                "--port",
                "0",
                "--credentials",
                str(self.creds_dir / "viewer.json"),
                *extra,
            ],
        )
        self.parts.append(viewer)
        return viewer, viewer.wait_event("ready", PART_TIMEOUT)

    def start_recorder(self) -> None:
        self.parts.append(
            self.ps.spawn(
                "recorder",
                [*CLI, "record", "--connect", self.endpoint, "--out", str(self.out), "--run", self.run],
                env=clean_env(self.creds.recorder.to_env()),
            )
        )

    def start_agent(self, i: int) -> Proc:
        env = clean_env({**self.creds.drone(i).to_env(), **AGENT_RUNTIME_ENV})
        agent = self.ps.spawn(
            f"agent-{i}",
            [*CLI, "agent", "--id", str(i), "--connect", self.endpoint, "--run", self.run],
            env=env,
        )
        self.parts.append(agent)
        return agent

    def start_rest(self) -> None:
        self.start_recorder()
        for i in self.scenario.drone_ids:
            self.start_agent(i)

    def wait(self) -> None:
        codes = self.ps.wait_all(self.parts, PART_TIMEOUT)
        logs = "\n\n".join(p.describe() for p in self.parts)
        assert codes == dict.fromkeys(codes, 0), f"exit codes {codes}\n{logs}"

    def done(self) -> dict[str, Any]:
        return [e for e in self.world.status_events() if e.get("event") == "done"][-1]


def closed_counts(viewer: Proc) -> dict[str, int]:
    closed = [e for e in viewer.status_events() if e.get("event") == "closed"]
    assert closed, viewer.describe()
    c = closed[-1]
    assert (
        c["received"] == c["published"] + c["superseded"] + c["dropped_queue"] + c["ignored"] + c["rejected"]
    ), c
    return c


def assert_lossless(rec: Recording, ticks: int, ids: tuple[int, ...]) -> None:
    """Every tick's world state, and every drone's detections and command, recorded exactly once."""
    assert not rec.truncated
    assert [s.tick for s in rec.world_states()] == list(range(ticks))
    for rows in (rec.detections(), rec.commands()):
        assert sorted(rows) == sorted(ids)
        for drone in ids:
            assert [tick for tick, _ in rows[drone]] == list(range(ticks)), drone


# ------------------------------------------------------------------------------------ the live scene


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_a_foxglove_client_sees_each_drone_where_the_recording_has_it(tmp_path: Path) -> None:
    layout = tmp_path / "layout.json"
    with ProcessSet(tmp_path / "logs") as ps:
        run = Run(ps, tmp_path, "paper-coverage", 16.0)
        viewer, ready = run.viewer("--layout", str(layout))
        client = FoxgloveClient(ready["ws"])
        try:
            assert client.pump(
                lambda: client.server_info and client.topic("/scene") and client.topic("/drone/0/qp"), 20
            ), f"advertised: {sorted(c['topic'] for c in client.channels.values())}"
            client.subscribe(["/scene", "/drone/0/qp"])
            run.start_rest()
            client.pump(None, PART_TIMEOUT)  # until the viewer closes the server at the end of the run
        finally:
            client.close()
        run.wait()

    # what the viewer said
    assert re.search(
        r"open https://app\.foxglove\.dev/\?ds=foxglove-websocket&ds\.url=ws://127\.0\.0\.1:\d+",
        viewer.stdout(),
    )
    assert ready["url"].endswith(f"ds.url=ws://127.0.0.1:{ready['port']}")
    assert json.loads(layout.read_text()) == json.loads(layout_json(run.scenario.drone_ids))
    counts = closed_counts(viewer)
    # the protocol
    assert client.subprotocol in SUBPROTOCOLS
    assert client.server_info["op"] == "serverInfo" and run.run in client.server_info["name"]
    scene_ch, qp_ch = client.topic("/scene"), client.topic("/drone/0/qp")
    assert scene_ch["encoding"] == "protobuf" and scene_ch["schemaName"] == "foxglove.SceneUpdate"
    assert qp_ch["encoding"] == "json"
    qp_schema = json.loads(qp_ch["schema"])
    assert foxglove_schema_errors(qp_schema, qp_ch["schemaName"]) == []
    advertised = {c["topic"] for c in client.advertised.values()}
    assert {f"/drone/{i}/{k}" for i in (0, 1, 2) for k in ("pose", "h", "u", "u_des", "qp")} <= advertised

    # the scene against the recording
    rec = Recording.open(run.out)
    ticks = run.scenario.ticks
    assert_lossless(rec, ticks, run.scenario.drone_ids)
    states = {s.tick: s for s in rec.world_states()}
    update_cls = message_class("foxglove.SceneUpdate", base64.b64decode(scene_ch["schema"]))
    scenes = [drone_poses(update_cls.FromString(p)) for _, p in client.messages("/scene")]
    assert len(scenes) >= 5, f"{len(scenes)} scenes ({counts})"
    assert len(scenes) <= counts["scenes"]
    seen_ticks = []
    for poses in scenes:
        assert sorted(poses) == [0, 1, 2]
        tick = {t for t, *_ in poses.values()}
        assert len(tick) == 1, poses  # one tick per scene
        tick = tick.pop()
        seen_ticks.append(tick)
        for i, x, y, theta in states[tick].poses:
            _, sx, sy, qz, qw = poses[i]
            assert (sx, sy) == (x, y), (tick, i)  # float64 end to end: equal, not close
            assert math.remainder(2 * math.atan2(qz, qw) - theta, 2 * math.pi) == pytest.approx(0.0, abs=1e-9)
    assert seen_ticks == sorted(set(seen_ticks))  # the newest each time, never back in time
    assert seen_ticks[-1] == ticks - 1  # the last state is always published
    assert counts["superseded"] > 0  # lockstep outran --rate 30: older states were skipped, and counted

    # drone 0's QP, JSON, against its recorded commands
    cmds = dict(rec.commands()[0])
    qps = [json.loads(p) for _, p in client.messages("/drone/0/qp")]
    assert len(qps) >= 5
    for qp in qps:
        assert message_errors(qp, qp_schema) == [], qp
        cmd = cmds[qp["tick"]]
        assert (qp["status"], qp["solve_us"], qp["used"]) == (
            cmd.qp.status,
            cmd.qp.solve_us,
            list(cmd.qp.used),
        )


# ------------------------------------------------------------------------------------ a stalled client


#: Drone 0 sees drone 1 at tick 0; drone 1 flies off out of its range: from t ~ 1 s the pair has no edge.
PARTING = """
name = "parting"
dt = 0.02
duration = 8.0
mode = "realtime"
[world]
bounds = [[0.0, 0.0], [10.0, 0.0], [10.0, 6.0], [0.0, 6.0]]
detection_range = 2.5
[cbf]
enabled = false
v_max = 0.5
[task]
kind = "hold"
[[drones]]
id = 0
pose = [2.0, 3.0, 0.0]
[[drones]]
id = 1
pose = [4.0, 3.0, 0.0]
task = { kind = "waypoint", goal = [9.5, 3.0] }
"""


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_a_viewer_that_joins_mid_run_guards_the_runs_initial_edges(tmp_path: Path) -> None:
    """Started after the pair lost its edge, the viewer still guards tick 0's pair: it asks the world."""
    scenario = tmp_path / "parting.toml"
    scenario.write_text(PARTING, encoding="utf-8")
    with ProcessSet(tmp_path / "logs") as ps:
        run = Run(ps, tmp_path, str(scenario), 8.0)
        run.start_rest()

        def past(tick: int) -> bool:
            return any(e.get("event") == "tick" and e["tick"] >= tick for e in run.world.status_events())

        wait_for(lambda: past(150), PART_TIMEOUT, "the world to reach tick 150 (t = 3 s)")
        viewer, ready = run.viewer()
        client = FoxgloveClient(ready["ws"])
        try:
            assert client.pump(lambda: client.topic("/world/metrics"), 20)
            client.subscribe(["/world/metrics"])
            client.pump(None, PART_TIMEOUT)  # until the viewer closes the server at the end of the run
        finally:
            client.close()
        run.wait()
    states = Recording.open(run.out).world_states()
    initial = {tuple(e) for e in states[0].edges}
    assert initial == {(0, 1)}
    metrics = [json.loads(p) for _, p in client.messages("/world/metrics")]
    assert metrics, viewer.describe()
    first = metrics[0]["tick"]
    assert first >= 150 and not states[first].edges  # the first tick it saw has no edge to guard
    for m in metrics:
        assert [(p["i"], p["j"]) for p in m["pairs"] if p["guarded"]] == [(0, 1)], m
        assert "min_distance_guarded" in m and m["initial_edges_kept"] == 0, m


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_a_client_that_stops_reading_costs_the_run_nothing(tmp_path: Path) -> None:
    with ProcessSet(tmp_path / "logs") as ps:
        run = Run(ps, tmp_path, "paper-coverage", 10.0)
        # every tick, every channel: as much traffic as the viewer can make
        viewer, ready = run.viewer("--rate", "100000")
        stalled = FoxgloveClient(ready["ws"], rcvbuf=4096, max_queue=1)
        try:
            assert stalled.pump(lambda: stalled.topic("/scene") and stalled.topic("/drone/2/detections"), 20)
            stalled.subscribe(sorted(c["topic"] for c in stalled.advertised.values()))
            run.start_rest()
            t0 = time.monotonic()
            wait_for(lambda: viewer.poll() is not None, PART_TIMEOUT, "the viewer to end with the run")
            t1 = time.monotonic()
            stalled.pump(None, 3)  # now read what reached it
            print(f"run + viewer exit {t1 - t0:.1f} s, reading after {time.monotonic() - t1:.1f} s")
        finally:
            stalled.close()
        run.wait()
    counts = closed_counts(viewer)
    rec = Recording.open(run.out)
    ticks = run.scenario.ticks
    ids = run.scenario.drone_ids
    assert_lossless(rec, ticks, ids)
    done = run.done()
    assert done["ticks"] == ticks and done["rejected"] == 0
    assert not any(done["hover_ticks"].values()) and not any(done["agent_timeouts"].values()), done
    # the viewer received every sample of the run (it was there from before tick 0) and says what it did
    data = ticks * (1 + 2 * len(ids))
    assert counts["received"] - counts["ignored"] == data, counts
    assert counts["rejected"] == 0
    got = len(stalled.messages("/scene"))
    print(
        f"stalled client: got {got} of {counts['scenes']} scenes; viewer: {counts}; "
        f"run: {ticks} ticks, {data} samples, all recorded"
    )
    assert got < counts["scenes"]  # it really stalled: the server dropped its backlog, not the run


# ------------------------------------------------------------------------------------ read-only


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_the_viewers_credentials_cannot_write(tmp_path: Path) -> None:
    with ProcessSet(tmp_path / "logs") as ps:
        run = Run(ps, tmp_path, "paper-validation", 3.0)  # drone 1 holds: its pose must never change
        r = run.run
        dt = run.scenario.dt
        creds = run.creds
        assert creds.viewer is not None
        session = open_session(client_config(run.endpoint, creds.viewer), what="viewer credentials")
        declared: list[Any] = []
        try:
            # before tick 0: drone 1's token (its agent is not started yet) and a forged config queryable
            declared.append(session.liveliness().declare_token(keys.drone_alive(r, 1)))
            declared.append(session.liveliness().declare_token(keys.recorder_alive(r)))
            queries = []
            forged_config = messages.encode_config({**run.scenario.to_map(), "name": "forged"})

            def forged(query: zenoh.Query) -> None:
                queries.append(str(query.key_expr))
                query.reply(keys.config(r), forged_config)

            declared.append(session.declare_queryable(keys.config(r), forged))
            states = session.declare_subscriber(keys.world_state(r))
            declared.append(states)
            run.start_agent(0)
            run.start_agent(2)
            time.sleep(2.0)
            started_early = any(e.get("event") == "started" for e in run.world.status_events())
            # who answers config queries, asked from another session (a session's own queryable would
            # answer it locally, whatever the router allows)
            with open_session(client_config(run.endpoint, creds.monitor), what="monitor") as other:
                replies = [
                    rep.ok.payload.to_bytes()
                    for rep in other.get(
                        keys.config(r), consolidation=zenoh.ConsolidationMode.NONE, timeout=2.0
                    )
                    if rep.ok is not None
                ]
            run.start_recorder()
            run.start_agent(1)
            forged_cmd = messages.encode_cmd(
                messages.Command(0, 0.0, (0.1, 0.0, 0.0), (0.1, 0.0, 0.0), messages.QpReport("optimal", 1.0))
            )
            forged_state = messages.encode_world_state(
                messages.WorldState(0, 0.0, ((1, 9.0, 5.0, 0.0),), (), {"forged": True})
            )
            forged_det = messages.encode_detections(
                messages.Detections(0, 0.0, (9.0, 5.0, 3.0), ((0, 0.6, 0.0),))
            )
            puts = 0
            received = 0
            deadline = time.monotonic() + PART_TIMEOUT
            while run.world.poll() is None and time.monotonic() < deadline:
                while (s := states.try_recv()) is not None:
                    received += s.payload.to_bytes() != forged_state  # ours come back to our own subscriber
                tick = received
                for k in (tick, tick + 1):
                    cmd = messages.encode_cmd(
                        messages.Command(
                            k, k * dt, (0.1, 0.0, 0.0), (0.1, 0.0, 0.0), messages.QpReport("optimal", 1.0)
                        )
                    )
                    session.put(keys.cmd(r, 1), cmd)
                session.put(keys.cmd(r, 0), forged_cmd)
                session.put(keys.world_state(r), forged_state)
                session.put(keys.detections(r, 1), forged_det)
                session.put(keys.config(r), forged_config)
                puts += 6
                time.sleep(0.002)
            while (s := states.try_recv()) is not None:
                received += s.payload.to_bytes() != forged_state
        finally:
            for d in declared:
                with contextlib.suppress(zenoh.ZError):
                    d.undeclare()
            session.close()
        run.wait()

    ticks = run.scenario.ticks
    rec = Recording.open(run.out)
    assert_lossless(rec, ticks, run.scenario.drone_ids)
    done = run.done()
    world_states = rec.world_states()
    drone_1 = {next(p[1:] for p in st.poses if p[0] == 1) for st in world_states}
    rows = {
        "put drone 1's and drone 0's cmd": done["rejected"] == 0 and drone_1 == {run.scenario.drone(1).pose},
        "put world/state": not [s for s in world_states if s.extra.get("forged")],
        "put drone 1's detections": rec.counts.get(keys.detections(r, 1)) == ticks,
        "put the config": rec.counts.get(keys.config(r)) == 1
        and rec.config().get("name") == "paper-validation",
        "declare drone 1's / the recorder's token": not started_early,
        "answer config queries": not queries and replies and all(p != forged_config for p in replies),
    }
    print(f"viewer credentials: {puts} puts tried; received {received} world states; denied: {rows}")
    assert received > 0, "the viewer's session received nothing: the attacks were not live"
    assert all(rows.values()), rows


# ------------------------------------------------------------------------------------ swarm run --view


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_swarm_run_view_serves_the_run_and_keeps_its_summary(tmp_path: Path) -> None:
    port = int(free_endpoint().rsplit(":", 1)[1])
    out = tmp_path / "run.mcap"
    with ProcessSet(tmp_path / "logs") as ps:
        orch = ps.spawn(
            "swarm-run",
            [
                *CLI,
                "run",
                "paper-coverage",
                "--duration",
                "30",
                "--view",
                "--view-port",
                str(port),
                "--json",
                "--out",
                str(out),
            ],
            cwd=tmp_path,
        )
        url = wait_for(
            lambda: re.search(r"swarm view: open (\S+)", orch.stderr()) or orch.poll() is not None,
            PART_TIMEOUT,
            "swarm run to print the viewer's URL",
        )
        assert not isinstance(url, bool), orch.describe()
        assert url.group(1).endswith(f"ds.url=ws://127.0.0.1:{port}")
        client = FoxgloveClient(f"ws://127.0.0.1:{port}")
        try:
            assert client.pump(lambda: client.topic("/scene"), 20)
            client.subscribe(["/scene"])
            client.pump(lambda: client.messages("/scene"), PART_TIMEOUT)
        finally:
            client.close()
        assert orch.wait(PART_TIMEOUT) == 0, orch.describe()
    summary = last_json_object(orch.stdout())
    assert summary["completed"] is True and summary["ticks"] == 1500
    assert client.messages("/scene"), "no scene reached the client"
    assert re.search(r"swarm view: received \d+ samples", orch.stderr()), orch.stderr()
    rec = Recording.open(out)
    assert_lossless(rec, 1500, (0, 1, 2))


# ------------------------------------------------------------------------------------ the pipeline alone


class _Payload:
    def __init__(self, data: bytes) -> None:
        self._data = data

    def to_bytes(self) -> bytes:
        return self._data


class _Sink:
    def __init__(self) -> None:
        self.items: list[Any] = []

    def log(self, items: Any, log_time_ns: int | None = None) -> None:
        self.items.extend(items)


def _state(run: str, tick: int) -> Any:
    payload = messages.encode_world_state(
        messages.WorldState(tick, tick * 0.02, ((0, 1.0 + tick, 1.0, 0.0), (1, 3.0, 1.0, 0.0)), ((0, 1),))
    )
    return SimpleNamespace(key_expr=keys.world_state(run), payload=_Payload(payload))


@pytest.mark.timeout(60)
def test_the_callback_only_queues_and_a_full_queue_drops_the_oldest() -> None:
    scenario = load_scenario("paper-coverage")
    sink = _Sink()
    view = LiveView(SceneBuilder(scenario), sink, rate=0.5, queue_size=10)  # one frame per 2 s: none now
    try:
        time.sleep(0.1)  # the worker's first (empty) frame is over
        samples = [_state("r", tick) for tick in range(25)]
        samples.append(SimpleNamespace(key_expr="swarm/r/drone/0/cmd", payload=_Payload(b"\xc1 not msgpack")))
        t0 = time.perf_counter()
        for sample in samples:
            view.on_sample(sample)
        per_sample = (time.perf_counter() - t0) / 26
        assert not sink.items  # nothing decoded or built in the callback
    finally:
        counts = view.close()
    assert counts.received == 26 and counts.dropped_queue == 16  # 26 into a queue of 10
    assert counts.superseded == 8  # of the 9 world states left, the newest is published
    assert counts.rejected == 1 and counts.published == 1 and counts.scenes == 1
    assert counts.received == counts.published + counts.superseded + counts.dropped_queue + counts.rejected
    poses = [it.msg for it in sink.items if it.topic == "/drone/0/pose"]
    assert [p["tick"] for p in poses] == [24] and poses[0]["x"] == 25.0
    print(f"callback: {per_sample * 1e6:.1f} us a sample")


def test_bad_arguments_exit_2_without_traceback(tmp_path: Path) -> None:
    import subprocess

    proc = subprocess.run(
        [*CLI, "view", "--connect", "tcp/127.0.0.1:9", "--rate", "0"],
        capture_output=True,
        text=True,
        timeout=60,
        env=clean_env(),
    )
    assert proc.returncode == 2 and "--rate must be > 0" in proc.stderr and "Traceback" not in proc.stderr


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A short real recording to replay."""
    return record_run(tmp_path_factory.mktemp("recorded"), "paper-validation", 2.0)


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_swarm_view_shows_a_replay(tmp_path: Path, recorded: Path) -> None:
    src = recorded
    endpoint = free_endpoint()
    with ProcessSet(tmp_path / "logs") as ps:
        replay = ps.spawn(
            "replay", [*CLI, "replay", str(src), "--listen", endpoint, "--start-delay", "3", "--rate", "0.5"]
        )
        viewer = ps.spawn("viewer", [*CLI, "view", "--connect", endpoint, "--port", "0"])
        ready = viewer.wait_event("ready", PART_TIMEOUT)
        client = FoxgloveClient(ready["ws"])
        try:
            assert client.pump(lambda: client.topic("/scene"), 20)
            client.subscribe(["/scene"])
            client.pump(None, PART_TIMEOUT)
        finally:
            client.close()
        codes = ps.wait_all([replay, viewer], PART_TIMEOUT)
        assert codes == {"replay": 0, "viewer": 0}, "\n".join(p.describe() for p in ps.procs)
    states = {s.tick: s for s in Recording.open(src).world_states()}
    update_cls = message_class("foxglove.SceneUpdate", base64.b64decode(client.topic("/scene")["schema"]))
    scenes = [drone_poses(update_cls.FromString(p)) for _, p in client.messages("/scene")]
    assert len(scenes) >= 3
    for poses in scenes:
        for i, x, y, _ in states[next(iter(poses.values()))[0]].poses:
            assert poses[i][1:3] == (x, y)
    assert next(iter(scenes[-1].values()))[0] == max(states)


@pytest.mark.slow
@pytest.mark.timeout(240)
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_the_viewer_leaves_cleanly_on_a_signal(tmp_path: Path, recorded: Path, sig: int) -> None:
    src = recorded
    endpoint = free_endpoint()
    with ProcessSet(tmp_path / "logs") as ps:
        replay = ps.spawn(
            "replay", [*CLI, "replay", str(src), "--listen", endpoint, "--loop", "--rate", "0.2"]
        )
        viewer = ps.spawn("viewer", [*CLI, "view", "--connect", endpoint, "--port", "0"])
        ready = viewer.wait_event("ready", PART_TIMEOUT)
        client = FoxgloveClient(ready["ws"])
        try:
            assert client.pump(lambda: client.topic("/scene"), 20)
            client.subscribe(["/scene"])
            assert client.pump(lambda: client.messages("/scene"), 30)  # it is serving
            t0 = time.monotonic()
            viewer.popen.send_signal(sig)
            code = viewer.wait(15)
            took = time.monotonic() - t0
        finally:
            client.close()
        assert replay.poll() is None  # the viewer's going did nothing to the run
    assert code == 128 + sig, viewer.describe()
    counts = closed_counts(viewer)
    assert counts["scenes"] >= 1
    print(f"viewer left {took:.2f} s after signal {sig}")
