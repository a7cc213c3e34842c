"""``swarm fly`` against fake PX4 vehicles that do things of their own (issue 20): a pilot switching one to
LAND or POSCTL from a second MAVLink client, a vehicle whose setpoints stop arriving and that fails safe, a
battery that runs down, and an estop the vehicles cannot answer. Real processes on loopback, free ports.

Each is judged by the recording: the supervisor's ``vehicle`` event (within 0.5 s of the first
``world/vehicles`` report that shows the change, i.e. of the vehicle's own report), ``world/state``'s
per-drone state at every tick, ``world/vehicles`` (what the vehicle said), and the fakes' own final status.
"""

from __future__ import annotations

import contextlib
import signal
import socket
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from helpers import CLI, PY, ProcessSet, wait_for
from test_fly import Flight, assert_down, assert_holders_only_hovered, hardware_file, kinds

from swarm_runtime.bag.recording import Recording
from swarm_runtime.hardware.config import load_hardware
from swarm_runtime.wire import keys
from swarm_runtime.wire.vehicle_messages import VehicleReport, decode_vehicle_report

pytestmark = pytest.mark.slow

SCENARIO = "paper-validation"
#: The issue's bound: a vehicle event within 0.5 s of the vehicle's report.
DETECT_S = 0.5


@contextlib.contextmanager
def flight(
    tmp: Path,
    duration: float,
    *,
    alone: tuple[int, ...] = (),
    fake_args: tuple[str, ...] = (),
    alone_args: tuple[str, ...] = (),
    **supervisor,
) -> Iterator[tuple[Flight, dict[int, int]]]:
    """Fakes up (``python -m swarm_runtime.hardware.fake`` with ``fake_args``; drones in ``alone`` each a
    process of its own with ``alone_args`` too), then ``swarm fly``; yields the flight and each drone's fake
    UDP port."""
    ids = [0, 1, 2]
    hw = hardware_file(tmp / "hw.toml", ids, **supervisor)
    ports = {d.id: int(d.endpoint.rsplit(":", 1)[1]) for d in load_hardware(str(hw)).drones}
    out = tmp / "fly.mcap"
    with ProcessSet(tmp / "logs") as ps:
        groups = [([i], alone_args) for i in alone] + [([i for i in ids if i not in alone], ())]
        fakes = []
        for group, extra in groups:
            name = f"fake-{group[0]}" if len(group) == 1 and group[0] in alone else "fakes"
            argv = [PY, "-m", "swarm_runtime.hardware.fake", SCENARIO, "--hardware", str(hw), "--only",
                    *map(str, group), *fake_args, *extra]  # fmt: skip
            fakes.append(ps.spawn(name, argv))
        for fake in fakes:
            fake.wait_event("fake_ready", 30.0)
        argv = [*CLI, "fly", SCENARIO, "--hardware", str(hw), "--duration", str(duration), "--out", str(out)]
        yield Flight(ps, ps.spawn("fly", argv, cwd=tmp), fakes, out), ports


def reports(out: Path) -> list[tuple[int, VehicleReport]]:
    rec = Recording.open(out)
    return [(m.log_time_ns, decode_vehicle_report(m.payload)) for m in rec.messages(kinds=["world_vehicles"])]


def first_report_tick(out: Path, drone: int, predicate) -> int:
    for _, report in reports(out):
        row = next(r for r in report.vehicles if r.id == drone)
        if predicate(row):
            return report.tick
    raise AssertionError(f"no world/vehicles report of drone {drone} shows it")


def states_by_tick(states) -> dict[int, dict[int, str]]:
    return {st.tick: {int(i): s for i, s in st.extra.get("states", [])} for st in states}


def assert_state_true_from(states, tick: int, drone: int, state: str) -> None:
    """world/state says ``state`` for ``drone`` from ``tick`` on, and never before."""
    by_tick = states_by_tick(states)
    assert all(s[drone] == state for k, s in by_tick.items() if k >= tick)
    assert all(s[drone] != state for k, s in by_tick.items() if k < tick)


def pilot_switch(port: int, system_id: int, main: int, sub: int = 0) -> None:
    """A second ground station (system 200) switching vehicle ``system_id`` to a PX4 mode."""
    # pymavlink picks its dialect (MAVLink 1 or 2) once, at its first import, from MAVLINK20: imported at
    # the top of a test module, before the sink's modules set it, it would make the whole pytest process
    # speak MAVLink 1 (the in-process fakes of later tests then cannot send a COMMAND_ACK)
    from pymavlink import mavutil

    pilot = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=200, source_component=190)
    try:
        pilot.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 4)
        pilot.mav.command_long_send(system_id, 1, 176, 0, 1, main, sub, 0, 0, 0, 0)
        ack = pilot.recv_match(type="COMMAND_ACK", blocking=True, timeout=3.0)
        assert ack is not None and ack.result == 0, ack
    finally:
        pilot.close()


@pytest.mark.timeout(150)
@pytest.mark.parametrize(("mode", "main", "sub"), [("AUTO.LAND", 4, 6), ("POSCTL", 3, 0)])
def test_a_pilot_switching_a_vehicle_takes_it_out_of_the_run(tmp_path: Path, mode: str, main: int, sub: int):
    with flight(tmp_path, 8.0, alone=(1,)) as (f, ports):
        f.wait_phase("run")
        time.sleep(1.0)
        pilot_switch(ports[1], 2, main, sub)
        wait_for(lambda: "vehicle drones [1]" in f.fly.stderr(), 5.0, "the vehicle event")
        rc = f.finish()
    assert rc == 0, f.fly.describe()
    events, states = f.recording()
    (ev,) = kinds(events, "vehicle")  # its mode, or (AUTO.LAND) its landed state, whichever came first
    assert ev.drones == (1,) and ev.phase == "run"
    assert f"OFFBOARD -> {mode}" in ev.reason or (mode == "AUTO.LAND" and "landed state landing" in ev.reason)
    seen = first_report_tick(f.out, 1, lambda r: r.mode == mode or r.landed == "landing")
    dt = states[1].t - states[0].t
    assert 0 <= (ev.tick - seen) * dt <= DETECT_S
    assert_state_true_from(states, ev.tick, 1, "lost")
    moded = first_report_tick(f.out, 1, lambda r: r.mode == mode)
    for _, report in reports(f.out):  # world/vehicles true to the vehicle from then on
        row = next(r for r in report.vehicles if r.id == 1)
        if report.tick >= ev.tick:
            assert row.state == "lost", row
        if report.tick >= moded:
            assert row.mode == mode and row.offboard is False, row
    (hold,) = kinds(events, "hold")
    assert hold.drones == (0, 2)
    assert_holders_only_hovered(states, hold.tick, (0, 2))
    for i in (0, 2):
        assert_down(f.status, i)
    assert f.status[1]["commands"].get("21", 0) == 0  # the world never landed the pilot's vehicle
    if mode == "AUTO.LAND":
        assert_down(f.status, 1)  # it landed itself
    else:
        assert f.status[1]["armed"] and f.status[1]["z"] > 0.3  # it holds where the pilot has it


@pytest.mark.timeout(150)
def test_a_vehicle_whose_setpoints_stop_arriving_fails_safe_and_the_world_says_so(tmp_path: Path) -> None:
    """The stop of issue 20, made on purpose: drone 2's fake goes deaf 4 s after lift-off (``--deaf-at``:
    it hears nothing and goes on sending, what a second process bound to its port with SO_REUSEADDR made of
    it). The world's sends still leave whole; the fake fails safe to AUTO.LAND after COM_OF_LOSS_T, and the
    supervisor sees its failsafe text or the mode change: a vehicle event, drone 2 out of the run,
    world/state true to it."""
    with flight(tmp_path, 10.0, alone=(2,), alone_args=("--deaf-at", "4")) as (f, ports):
        f.wait_phase("run")
        thief = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        thief.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        with pytest.raises(OSError), contextlib.closing(thief):  # the fake binds exclusively now
            thief.bind(("127.0.0.1", ports[2]))
        wait_for(lambda: "vehicle drones [2]" in f.fly.stderr(), 15.0, "the vehicle event")
        rc = f.finish()
    assert rc == 0, f.fly.describe()
    events, states = f.recording()
    # Its failsafe text, its mode change or its landed state (the failsafe's landing), whichever the world
    # read first: when two arrive within one tick (a loaded machine), the watch names the landed state.
    (ev,) = kinds(events, "vehicle")
    assert ev.drones == (2,) and (
        "OFFBOARD -> AUTO.LAND" in ev.reason
        or "Failsafe activated" in ev.reason
        or "landed state landing (no landing was commanded)" in ev.reason
    )
    seen = first_report_tick(
        f.out, 2, lambda r: r.mode == "AUTO.LAND" or r.failsafe is not None or r.landed == "landing"
    )
    assert 0 <= (ev.tick - seen) * (states[1].t - states[0].t) <= DETECT_S
    assert_state_true_from(states, ev.tick, 2, "lost")
    assert f.status[2]["failsafes"] >= 1 and f.status[2]["deaf_dropped"] > 0  # its own offboard-loss failsafe
    stats = [r for _, rep in reports(f.out) for r in rep.vehicles if r.id == 2 and r.failed is not None]
    assert stats[-1].failed == 0  # nothing failed at the sender: only the vehicle's own report shows it
    assert kinds(events, "hold")[0].drones == (0, 1)
    for i in (0, 1, 2):
        assert_down(f.status, i)


@pytest.mark.timeout(150)
def test_a_battery_that_runs_down_lands_that_drone(tmp_path: Path) -> None:
    # drone 1's fake starts at 35 % and empties in 40 s of flight: under 25 % about 4 s after lift-off
    with flight(
        tmp_path, 8.0, alone=(1,), alone_args=("--battery-start", "0.35", "--battery-time", "40"),
        battery_land="{ percent = 25 }",
    ) as (f, _):  # fmt: skip
        rc = f.finish()
    assert rc == 0, f.fly.describe()
    events, states = f.recording()
    low = [e for e in kinds(events, "land") if "battery_land 25 %" in e.reason]
    assert low and low[0].phase == "run" and low[0].drones == (1,), [e.reason for e in kinds(events, "land")]
    assert kinds(events, "hold")[0].drones == (0, 2)
    rows = [r for _, rep in reports(f.out) for r in rep.vehicles if r.id == 1 and r.battery_pct is not None]
    assert rows and min(r.battery_pct for r in rows) < 25 and rows[0].battery_v_cell is not None
    for i in (0, 1, 2):
        assert_down(f.status, i)


@pytest.mark.timeout(150)
def test_an_estop_the_vehicles_cannot_answer_exits_non_zero_naming_them(tmp_path: Path) -> None:
    with flight(tmp_path, 30.0) as (f, _):
        f.wait_phase("run")
        time.sleep(0.5)
        (fakes,) = f.fakes
        fakes.popen.send_signal(signal.SIGSTOP)  # no vehicle can answer now
        try:
            creds = f.out.with_suffix(".operator.json")
            estop = f.ps.run("estop", [*CLI, "estop", "--credentials", str(creds)], timeout=40.0)
        finally:
            fakes.popen.send_signal(signal.SIGCONT)
        rc = f.finish()
    assert estop.returncode != 0, estop.describe()
    for i in (0, 1, 2):
        assert f"drone {i} did NOT acknowledge" in estop.stderr(), estop.describe()
    assert rc == 0, f.fly.describe()
    events, _ = f.recording()
    (nack,) = kinds(events, "nack")
    assert nack.drones == (0, 1, 2) and nack.reason.startswith("estop: not acknowledged")
    assert kinds(events, "ack")[0].drones == ()


def test_world_vehicles_is_the_worlds_alone(tmp_path: Path) -> None:
    """Only the world may put world/vehicles: a drone's, the recorder's or the operator's put never reaches
    a subscriber (the run's access rules on a real router)."""
    from helpers import free_endpoint

    from swarm_runtime.wire.credentials import RunCredentials
    from swarm_runtime.wire.transport import client_config, open_session, router_config

    creds = RunCredentials.generate("acl-vehicles", [0])
    endpoint = free_endpoint()
    router = open_session(router_config(endpoint, creds), what="world")
    sessions = []
    got: list[bytes] = []
    try:
        router.declare_subscriber(keys.world_vehicles(creds.run), lambda s: got.append(s.payload.to_bytes()))
        for c in (creds.drone(0), creds.recorder, creds.operator):
            s = open_session(client_config(endpoint, c), what="client")
            sessions.append(s)
            s.put(keys.world_vehicles(creds.run), b"forged")
        time.sleep(0.5)
        assert got == []
        reader = open_session(client_config(endpoint, creds.recorder), what="recorder")
        sessions.append(reader)
        seen: list[bytes] = []
        reader.declare_subscriber(keys.world_vehicles(creds.run), lambda s: seen.append(s.payload.to_bytes()))
        time.sleep(0.3)
        router.put(keys.world_vehicles(creds.run), b"from the world")
        wait_for(lambda: seen == [b"from the world"], 5.0, "the world's put at the recorder")
    finally:
        for s in sessions:
            s.close()
        router.close()
