"""``swarm fly`` end to end over real MAVLink on loopback: fake PX4 vehicles (``swarm hardware fake``, one
process per vehicle where a test must stop one), the world in hardware mode, the agents, the recording.

Each case is judged twice: by what the fake vehicles say they received and did (their final status line:
setpoints, commands, armed, landed, how far they moved), and by the recording (the supervisor's events, the
poses, and what the world decided to send each tick, ``world/state``'s ``sent``). No real vehicle or radio
is ever involved: every endpoint is 127.0.0.1 on a free port.
"""

from __future__ import annotations

import contextlib
import json
import math
import signal
import socket
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pytest
import zenoh
from helpers import CLI, PY, REPO, Proc, ProcessSet, cmdline, descendants_of, free_endpoint, wait_for

from swarm_runtime.bag.recording import Recording
from swarm_runtime.wire import keys, messages
from swarm_runtime.wire.credentials import RunCredentials
from swarm_runtime.wire.transport import client_config, open_session, router_config

pytestmark = pytest.mark.slow

SCENARIO = "paper-validation"
#: Bound on one whole flight (start-up ~6 s here, takeoff ~2 s, the run, landing ~1 s).
FLY_TIMEOUT = 90.0
#: The supervisor's limits of the tests' hardware files: a low, quick takeoff; pose_timeout and land_after
#: wider than a lab's (0.3 s, 1 s): on this shared 2-core machine a pose reader or an agent may stall
#: ~0.35 s, and that must not land a drone in a test about something else.
SUPERVISOR = {"takeoff_altitude": 0.5, "takeoff_time": 5.0, "pose_timeout": 0.75, "land_after": 1.5}
WINDY = REPO / "tests" / "windy_fake.py"
#: Height under which a drone counts as on the ground (the fake's own floor is z = 0).
GROUND = 0.05


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def hardware_file(path: Path, ids: list[int], **supervisor: float) -> Path:
    """A hardware file for fake vehicles on free loopback ports (drone i: system id i + 1)."""
    lines = ['[source]\nkind = "mavlink"\n', '[sink]\nkind = "mavlink"\n', "[supervisor]"]
    lines += [f"{k} = {v}" for k, v in {**SUPERVISOR, **supervisor}.items()]
    for i in ids:
        lines.append(
            f'\n[[drones]]\nid = {i}\nsystem_id = {i + 1}\nendpoint = "udpout:127.0.0.1:{free_udp_port()}"'
        )
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


@dataclass
class Flight:
    """One ``swarm fly`` against fakes, and what to read back."""

    ps: ProcessSet
    fly: Proc
    fakes: list[Proc]
    out: Path
    status: dict[int, dict] = field(default_factory=dict)

    def wait_phase(self, phase: str, timeout: float = 40.0) -> None:
        def seen() -> bool:
            if self.fly.poll() is not None:
                raise AssertionError(f"swarm fly ended before phase {phase}\n{self.fly.describe()}")
            return f"supervisor [{phase}] phase" in self.fly.stderr()

        wait_for(seen, timeout, f"the flight's {phase} phase")

    def finish(self, timeout: float = FLY_TIMEOUT) -> int:
        """Wait for ``swarm fly``, then stop the fakes and read their final status."""
        rc = self.fly.wait(timeout)
        for fake in self.fakes:
            with contextlib.suppress(ProcessLookupError):
                fake.popen.send_signal(signal.SIGCONT)
                fake.popen.send_signal(signal.SIGINT)
        for fake in self.fakes:
            assert fake.wait(20.0) == 0, fake.describe()
            finals = [e for e in fake.status_events() if e.get("event") == "fake_status" and e.get("final")]
            assert finals, fake.describe()
            for v in finals[-1]["vehicles"]:
                self.status[v["drone"]] = v
        return rc

    def agent_pid(self, drone: int) -> int:
        for d in descendants_of(self.fly.pid):
            line = cmdline(d.pid)
            if "drone_agent" in line and f"--id {drone}" in line:
                return d.pid
        raise AssertionError(f"no agent of drone {drone} under swarm fly")

    def recording(self) -> tuple[list[messages.WorldEvent], list[messages.WorldState]]:
        rec = Recording.open(self.out)
        events = [messages.decode_world_event(m.payload) for m in rec.messages(kinds=["world_events"])]
        return events, rec.world_states()


@contextlib.contextmanager
def flight(
    tmp: Path,
    duration: float,
    *extra: str,
    scenario: str = SCENARIO,
    alone: tuple[int, ...] = (),
    wind: tuple[int, float] | None = None,
    **supervisor: float,
) -> Iterator[Flight]:
    """Fakes up (drones in ``alone`` each in a process of its own; ``wind = (drone, m/s)`` a windy one),
    then ``swarm fly SCENARIO --duration D``; everything stopped by PID on the way out."""
    ids = [0, 1, 2]
    hw = hardware_file(tmp / "hw.toml", ids, **supervisor)
    out = tmp / "fly.mcap"
    with ProcessSet(tmp / "logs") as ps:
        fakes = []
        single = set(alone) | ({wind[0]} if wind else set())
        rest = [i for i in ids if i not in single]
        fakes.append(
            ps.spawn(
                "fakes",
                [*CLI, "hardware", "fake", scenario, "--hardware", str(hw), "--only", *map(str, rest)],
            )
        )
        for i in sorted(single):
            if wind is not None and wind[0] == i:
                argv = [PY, str(WINDY), scenario, str(hw), str(wind[1]), str(i)]
            else:
                argv = [*CLI, "hardware", "fake", scenario, "--hardware", str(hw), "--only", str(i)]
            fakes.append(ps.spawn(f"fake-{i}", argv))
        for fake in fakes:
            fake.wait_event("fake_ready", 30.0)
        argv = [
            *CLI,
            "fly",
            scenario,
            "--hardware",
            str(hw),
            "--duration",
            str(duration),
            "--out",
            str(out),
            *extra,
        ]
        fly = ps.spawn("fly", argv, cwd=tmp)
        yield Flight(ps, fly, fakes, out)


def kinds(events: list[messages.WorldEvent], kind: str) -> list[messages.WorldEvent]:
    return [e for e in events if e.kind == kind]


def phases(events: list[messages.WorldEvent]) -> list[str]:
    return [e.phase for e in kinds(events, "phase")]


def sent_by_tick(states: list[messages.WorldState]) -> list[dict[int, str]]:
    return [{int(i): k for i, k in st.extra.get("sent", [])} for st in states]


def assert_down(status: dict, drone: int) -> None:
    s = status[drone]
    assert s["z"] < GROUND and not s["armed"], s


# ------------------------------------------------------------------------------------------- flights


@pytest.mark.timeout(150)
def test_closed_loop_flight_over_mavlink(tmp_path: Path) -> None:
    with flight(tmp_path, 5.0) as f:
        rc = f.finish()
    assert rc == 0, f.fly.describe()
    events, states = f.recording()
    assert phases(events) == ["preflight", "takeoff", "run", "land", "done"], events
    run_ticks = [st for st in states if st.extra.get("phase") == "run"]
    assert len(run_ticks) > 200  # 5 s at 50 Hz
    for st in run_ticks:  # drone 0 keeps both in view all through the run (the paper's Fig. 6)
        assert {(0, 1), (0, 2)} <= {tuple(e) for e in st.edges}
    x0 = [dict((int(r[0]), r[1]) for r in st.poses)[0] for st in run_ticks]
    assert x0[-1] - x0[0] > 0.25  # towards its goal at (8, 3), at up to v_max = 0.1 m/s
    # The vehicles: all armed, flown, landed and disarmed; drone 0 moved, the holders hardly.
    for i in (0, 1, 2):
        s = f.status[i]
        assert s["setpoints"] > 200 and s["commands"].get("400") == 1 and s["commands"].get("21", 0) >= 1
        assert_down(f.status, i)
        assert s["failsafes"] == 0  # the world landed them; no offboard-loss failsafe was needed
    assert f.status[0]["moved"] > 0.25 and f.status[1]["moved"] < 0.05 and f.status[2]["moved"] < 0.05
    report = messages.decode_pose_report(next(Recording.open(f.out).messages(kinds=["world_poses"])).payload)
    assert report.source == "mavlink"


@pytest.mark.timeout(150)
def test_dry_run_sends_nothing_records_the_commands_and_swarm_stop_ends_it(tmp_path: Path) -> None:
    """``--dry-run``: the fakes see nothing, the agents' commands on the real poses are recorded; and
    ``swarm stop`` reaches the world over Zenoh (world/ctl, the operator's credentials) and ends it."""
    with flight(tmp_path, 60.0, "--dry-run") as f:
        f.wait_phase("run")
        time.sleep(2.0)
        creds = f.out.with_suffix(".operator.json")
        stop = f.ps.run("stop", [*CLI, "stop", "--credentials", str(creds)], timeout=30.0)
        assert stop.returncode == 0 and "acknowledged" in stop.stdout(), stop.describe()
        rc = f.finish()
    assert rc == 0, f.fly.describe()
    for i in (0, 1, 2):  # not one setpoint, not one command: they never moved
        s = f.status[i]
        assert s["setpoints"] == 0 and s["commands"] == {} and not s["armed"] and s["moved"] == 0.0, s
    events, states = f.recording()
    assert "takeoff" not in phases(events) and phases(events)[-2:] == ["land", "done"]
    assert [e.reason for e in kinds(events, "request")] == ["operator (world/ctl): stop"]
    cmds = Recording.open(f.out).commands()
    moving = [c.u for _, c in cmds[0] if math.hypot(c.u[0], c.u[1]) > 0.05]
    assert len(moving) > 50  # drone 0's agent flew it towards its goal on the real poses
    assert any(k == "velocity" for sent in sent_by_tick(states) for k in sent.values())  # to the dry sink


@pytest.mark.timeout(150)
def test_a_vehicle_that_stops_answering_is_landed_the_others_hover(tmp_path: Path) -> None:
    with flight(tmp_path, 5.0, alone=(1,)) as f:
        f.wait_phase("run")
        time.sleep(1.0)
        stopped = next(p for p in f.fakes if p.name == "fake-1")
        stopped.popen.send_signal(signal.SIGSTOP)  # no more poses, no more heartbeats
        wait_for(lambda: "land drones [1]" in f.fly.stderr(), 10.0, "drone 1 landed")
        stopped.popen.send_signal(signal.SIGCONT)  # it hears the (re-sent) land and lands
        rc = f.finish()
    assert rc == 0, f.fly.describe()
    events, states = f.recording()
    (land,) = [e for e in kinds(events, "land") if e.drones == (1,) and e.phase == "run"]
    assert "pose" in land.reason and "pose_timeout" in land.reason
    (hold,) = kinds(events, "hold")
    assert hold.drones == (0, 2)
    assert_holders_only_hovered(states, hold.tick, (0, 2))
    for i in (0, 1, 2):
        assert_down(f.status, i)


def assert_holders_only_hovered(
    states: list[messages.WorldState], since: int, holders: tuple[int, ...]
) -> None:
    """From tick ``since`` to the final landing, the holders were sent hover and nothing else, and they
    did not move (a hover holds position)."""
    after = [st for st in states if st.tick > since and st.extra.get("phase") == "run"]
    assert len(after) > 20
    for sent in sent_by_tick(after):
        assert all(sent[i] == "hover" for i in holders), sent
    for i in holders:
        xy = [next((r[1], r[2]) for r in st.poses if r[0] == i) for st in after]
        assert max(math.dist(xy[0], p) for p in xy) < 0.05


@pytest.mark.timeout(150)
def test_a_geofence_breach_lands_that_drone_the_others_hover(tmp_path: Path) -> None:
    # Drone 1 (a holder, at x = 5) is blown north at 1.5 m/s: out of the room (x > 10 + 0.3) in ~3.5 s.
    with flight(tmp_path, 6.0, wind=(1, 1.5)) as f:
        rc = f.finish()
    assert rc == 0, f.fly.describe()
    events, states = f.recording()
    (land,) = [e for e in kinds(events, "land") if e.phase == "run" and e.drones == (1,)]
    assert "outside the room" in land.reason
    (hold,) = kinds(events, "hold")
    assert hold.drones == (0, 2)
    assert_holders_only_hovered(states, hold.tick, (0, 2))
    for i in (0, 2):
        assert_down(f.status, i)


@pytest.mark.timeout(150)
def test_a_killed_agent_lands_its_drone_the_others_hover(tmp_path: Path) -> None:
    with flight(tmp_path, 5.0) as f:
        f.wait_phase("run")
        time.sleep(1.0)
        f.ps.adopt(descendants_of(f.fly.pid))
        signal_pid(f.agent_pid(2), signal.SIGKILL)
        rc = f.finish()
    assert rc == 0, f.fly.describe()
    events, states = f.recording()
    (land,) = [e for e in kinds(events, "land") if e.phase == "run"]
    assert land.drones == (2,) and "agent silent" in land.reason
    (hold,) = kinds(events, "hold")
    assert hold.drones == (0, 1)
    assert_holders_only_hovered(states, hold.tick, (0, 1))
    for i in (0, 1, 2):
        assert_down(f.status, i)
    assert "agent-2 exited" in f.fly.stderr()


def signal_pid(pid: int, sig: int) -> None:
    import os

    os.kill(pid, sig)


@pytest.mark.timeout(150)
def test_ctrl_c_lands_everyone(tmp_path: Path) -> None:
    with flight(tmp_path, 30.0) as f:
        f.wait_phase("run")
        time.sleep(1.0)
        f.fly.popen.send_signal(signal.SIGINT)
        rc = f.finish()
    assert rc == 130, f.fly.describe()
    events, states = f.recording()
    assert [e.reason for e in kinds(events, "request")] == ["operator (SIGINT): stop"]
    assert phases(events)[-2:] == ["land", "done"]
    assert {e.drones for e in kinds(events, "land")} == {(0,), (1,), (2,)}
    assert not kinds(events, "estop")
    for i in (0, 1, 2):
        assert_down(f.status, i)
        assert "400" in f.status[i]["commands"] and f.status[i]["commands"].get("21", 0) >= 1
    # Once the stop came, no drone was sent anything but land (or nothing).
    stop_tick = kinds(events, "request")[0].tick
    for sent in sent_by_tick([st for st in states if st.tick >= stop_tick]):
        assert set(sent.values()) <= {"land", "none"}, sent


@pytest.mark.timeout(150)
def test_swarm_estop_stops_every_motor(tmp_path: Path) -> None:
    with flight(tmp_path, 30.0) as f:
        f.wait_phase("run")
        time.sleep(0.5)
        creds = f.out.with_suffix(".operator.json")
        assert creds.stat().st_mode & 0o777 == 0o600
        assert f"swarm stop --credentials {creds}" in f.fly.stderr()
        estop = f.ps.run("estop", [*CLI, "estop", "--credentials", str(creds)], timeout=30.0)
        assert estop.returncode == 0, estop.describe()
        assert "acknowledged" in estop.stdout()
        rc = f.finish()
    assert rc == 0, f.fly.describe()
    events, _ = f.recording()
    (ev,) = kinds(events, "estop")
    assert ev.drones == (0, 1, 2) and phases(events)[-1] == "done"
    assert [e.reason for e in kinds(events, "request")] == ["operator (world/ctl): estop"]
    assert not [e for e in kinds(events, "land")]
    for i in (0, 1, 2):
        s = f.status[i]
        assert not s["armed"] and s["commands"].get("400", 0) >= 2, s  # arm, then the force disarm
        assert s["commands"].get("21", 0) == 0  # no landing was asked: motors off
        assert s["z"] < GROUND  # it fell


# --------------------------------------------------------------------------------- refusals, no vehicle


def test_a_hardware_world_refuses_lockstep(tmp_path: Path) -> None:
    hw = hardware_file(tmp_path / "hw.toml", [0, 1, 2])
    with ProcessSet(tmp_path / "logs") as ps:
        world = ps.run(
            "world", [*CLI, "world", SCENARIO, "--listen", free_endpoint(), "--hardware", str(hw)], 30.0
        )
    assert world.returncode == 2 and "realtime only" in world.stderr()


def test_a_bad_hardware_field_exits_2_naming_it(tmp_path: Path) -> None:
    hw = hardware_file(tmp_path / "hw.toml", [0, 1, 2], pose_timeout=-1.0)
    with ProcessSet(tmp_path / "logs") as ps:
        fly = ps.run(
            "fly", [*CLI, "fly", SCENARIO, "--hardware", str(hw), "--out", str(tmp_path / "x.mcap")], 30.0
        )
        two = ps.run(
            "fly2",
            [*CLI, "fly", SCENARIO, "--hardware", str(hardware_file(tmp_path / "h2.toml", [0, 1]))],
            30.0,
        )
    assert fly.returncode == 2 and "supervisor.pose_timeout" in fly.stderr(), fly.describe()
    assert two.returncode == 2 and "drone 2" in two.stderr(), two.describe()
    assert not (tmp_path / "x.mcap").exists()


def test_only_the_operator_may_put_world_ctl(tmp_path: Path) -> None:
    """The run's access rules on a real router: world/ctl from a drone, the recorder, the monitor or the
    viewer never reaches the world; the operator's does, and it may read the world's events."""
    creds = RunCredentials.generate("acl-ctl", [0, 1])
    endpoint = free_endpoint()
    got: list[str] = []
    router = open_session(router_config(endpoint, creds), what="world")
    sessions: list[zenoh.Session] = []
    try:
        router.declare_subscriber(
            keys.world_ctl(creds.run), lambda s: got.append(messages.decode_ctl(s.payload.to_bytes()))
        )
        who = {
            "drone 0": creds.drone(0),
            "recorder": creds.recorder,
            "monitor": creds.monitor,
            "viewer": creds.viewer,
        }
        for name, c in who.items():
            s = open_session(client_config(endpoint, c), what=name)
            sessions.append(s)
            s.put(keys.world_ctl(creds.run), messages.encode_ctl("estop"))
        time.sleep(0.5)
        assert got == []  # denied, silently
        op = open_session(client_config(endpoint, creds.operator), what="operator")
        sessions.append(op)
        events: list[bytes] = []
        op.declare_subscriber(keys.world_events(creds.run), lambda s: events.append(s.payload.to_bytes()))
        time.sleep(0.3)
        op.put(keys.world_ctl(creds.run), messages.encode_ctl("stop"))
        wait_for(lambda: got == ["stop"], 5.0, "the operator's stop at the world")
        router.put(
            keys.world_events(creds.run),
            messages.encode_world_event(messages.WorldEvent(0, 0.0, "request", "land", (), "operator: stop")),
        )
        wait_for(lambda: events, 5.0, "the world's event at the operator")
        states: list[bytes] = []
        router.declare_subscriber(keys.world_state(creds.run), lambda s: states.append(s.payload.to_bytes()))
        op.put(keys.world_state(creds.run), b"x")  # nor may the operator put anything else
        time.sleep(0.5)
        assert states == []
    finally:
        for s in sessions:
            s.close()
        router.close()
    assert json.loads(json.dumps(got)) == ["stop"]


@pytest.mark.timeout(90)
def test_hardware_check_sees_every_fake_vehicle(tmp_path: Path) -> None:
    hw = hardware_file(tmp_path / "hw.toml", [0, 1, 2])
    with ProcessSet(tmp_path / "logs") as ps:
        alone = ps.run("alone", [*CLI, "hardware", "check", str(hw), "--timeout", "1.5"], 60.0)
        fakes = ps.spawn("fakes", [*CLI, "hardware", "fake", SCENARIO, "--hardware", str(hw)])
        fakes.wait_event("fake_ready", 30.0)
        check = ps.run(
            "check", [*CLI, "hardware", "check", str(hw), "--scenario", SCENARIO, "--timeout", "3"], 60.0
        )
    assert alone.returncode == 1, alone.describe()  # no vehicle there
    assert check.returncode == 0, check.describe()


def test_a_replay_never_puts_world_ctl(tmp_path: Path) -> None:
    """A flight's recording holds the operator's requests; ``swarm replay`` republishes everything else."""
    from swarm_runtime.bag.recording import RecordingWriter
    from swarm_runtime.bag.replay.plan import plan_replay
    from swarm_runtime.scenario import load_scenario

    scenario = load_scenario(SCENARIO)
    path = tmp_path / "flight.mcap"
    with RecordingWriter(path, scenario_toml=scenario.to_toml()) as w:
        w.write(keys.config("r"), messages.encode_config(scenario.to_map()), log_time_ns=1)
        state = messages.WorldState(0, 0.0, ((0, 2.0, 3.0, 0.0),), ())
        w.write(keys.world_state("r"), messages.encode_world_state(state), log_time_ns=2)
        w.write(keys.world_ctl("r"), messages.encode_ctl("estop"), log_time_ns=3)
        event = messages.WorldEvent(0, 0.0, "request", "done", (), "operator (world/ctl): estop")
        w.write(keys.world_events("r"), messages.encode_world_event(event), log_time_ns=4)
    plan = plan_replay(Recording.open(path))
    assert keys.world_ctl("r") not in plan.topics
    assert {keys.world_state("r"), keys.world_events("r")} <= set(plan.topics)
