"""The runtime end to end: real processes, real Zenoh on loopback, real MCAP files read back.

Every process is started through :class:`helpers.ProcessSet` (output to files, every wait bounded, whatever
is left stopped by PID on the way out); every in-test Zenoh session is closed in ``finally``. Lockstep runs
are deterministic, so the behavioural thresholds below are exact facts of the scenarios, not timing luck:
only the wall-clock bounds are generous (the machine is small and shared).

Three ``swarm run`` recordings are made once per module and shared by the tests that only read them.
"""

from __future__ import annotations

import contextlib
import math
import secrets
import signal
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
import zenoh
from helpers import (
    CLI,
    ProcessSet,
    children_of,
    clean_env,
    cmdline,
    free_endpoint,
    is_running,
    last_json_object,
    layout,
    per_tick_counts,
    wait_for,
)
from mcap.reader import make_reader

from swarm_runtime.bag.recording import Recording
from swarm_runtime.control.cbf import FovCbf
from swarm_runtime.scenario import Scenario, load_scenario, scenario_from_toml, with_overrides
from swarm_runtime.wire import keys, messages
from swarm_runtime.wire.credentials import RunCredentials
from swarm_runtime.wire.transport import client_config, open_session

pytestmark = pytest.mark.slow

#: Bound on one whole ``swarm run`` (start-up ~6 s, then 200-450 ticks/s here): a hang fails, never stalls.
RUN_TIMEOUT = 150.0
#: Bound on a by-hand process (world, recorder, agent) exiting by itself.
PART_TIMEOUT = 90.0
#: |du| allowed between a recorded command and the controller re-run on the recorded detections.
TOL = 1e-6

#: paper-validation: drone 0 stops near x = 3.88 after ~22 s of sim time; at full speed (v_max = 0.1 m/s)
#: it would reach x = 5.0, the gap, at 30 s. 30 s therefore tells "stopped short" from "flew through".
VALIDATION_DURATION = 30.0
#: The coverage runs use the symmetric start (paper-coverage-symmetric, the paper-coverage of earlier
#: versions), whose figures these bounds were measured on.
COVERAGE_SCENARIO = "paper-coverage-symmetric"
#: paper-coverage-symmetric without the CBF first loses an initial edge at t = 26.1 s (tick 1305; measured, and
#: lockstep makes it the same every run); 32 s leaves ~6 s (300 ticks) of margin. The CBF run is as long.
NO_CBF_FIRST_LOSS_S = 26.1
COVERAGE_DURATION = 32.0
#: The by-hand and access-control runs: short, they check plumbing, not the paper.
BY_HAND_DURATION = 2.0
ACL_DURATION = 4.0


# ------------------------------------------------------------------------------------------- the runs


@dataclass
class RunResult:
    """One ``swarm run --json``: exit code, summary, recording and the log for assertion messages."""

    rc: int
    summary: dict[str, Any]
    path: Path
    rec: Recording
    scenario: Scenario
    log: str
    wall: float


def swarm_run(tmp: Path, name: str, *args: str) -> RunResult:
    """``python -m swarm_runtime.cli run ARGS --json --out tmp/name.mcap``, bounded, cleaned up by PID."""
    out = tmp / f"{name}.mcap"
    with ProcessSet(tmp / f"{name}-logs") as ps:
        t0 = time.monotonic()
        proc = ps.spawn(name, [*CLI, "run", *args, "--json", "--out", str(out)])
        rc = proc.wait(RUN_TIMEOUT)
        wall = time.monotonic() - t0
        log = proc.describe()
        summary = last_json_object(proc.stdout()) if "{" in proc.stdout() else {}
    assert out.exists(), f"no recording at {out}\n{log}"
    rec = Recording.open(out)
    assert rec.scenario_toml is not None, f"{out} holds no scenario\n{log}"
    return RunResult(rc, summary, out, rec, scenario_from_toml(rec.scenario_toml, source=str(out)), log, wall)


@pytest.fixture(scope="module")
def runs_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("runs")


@pytest.fixture(scope="module")
def validation_run(runs_dir: Path) -> RunResult:
    return swarm_run(runs_dir, "validation", "paper-validation", "--duration", str(VALIDATION_DURATION))


@pytest.fixture(scope="module")
def coverage_run(runs_dir: Path) -> RunResult:
    return swarm_run(runs_dir, "coverage", COVERAGE_SCENARIO, "--duration", str(COVERAGE_DURATION))


@pytest.fixture(scope="module")
def coverage_no_cbf_run(runs_dir: Path) -> RunResult:
    return swarm_run(
        runs_dir, "coverage-no-cbf", COVERAGE_SCENARIO, "--no-cbf", "--duration", str(COVERAGE_DURATION)
    )


RUN_FIXTURES = ("validation_run", "coverage_run", "coverage_no_cbf_run")


# ---------------------------------------------------------------------------------------- checks


def poses_by_id(state: messages.WorldState) -> dict[int, tuple[float, float, float]]:
    return {int(i): (x, y, th) for i, x, y, th in state.poses}


def assert_lossless(
    rec: Recording, ticks: int, ids: tuple[int, ...], complete_below: int | None = None
) -> None:
    """One world state per tick, and per drone exactly one detections and one cmd message per tick.

    With ``complete_below`` (an interrupted run), ticks below it must be complete and later ones may be
    missing, never doubled.
    """
    states = [s.tick for s in rec.world_states()]
    assert rec.decode_errors == 0, rec.decode_error_reasons
    if complete_below is None:
        assert states == list(range(ticks)), f"world states: {len(states)} for {ticks} ticks"
        complete_below = ticks
    else:
        assert states == list(range(len(states))), "world states are not ticks 0..n-1, once each"
    for kind in ("detections", "cmd"):
        counts = per_tick_counts(rec, kind)
        assert sorted(counts) == sorted(ids), f"{kind}: drones {sorted(counts)}, expected {sorted(ids)}"
        for drone, per_tick in counts.items():
            missing = [k for k in range(complete_below) if per_tick[k] == 0]
            doubled = {k: n for k, n in per_tick.items() if n > 1}
            strays = [k for k in per_tick if not 0 <= k < ticks]
            assert not missing and not doubled and not strays, (
                f"drone {drone} {kind}: {len(missing)} ticks missing (first {missing[:5]}), "
                f"doubled {dict(list(doubled.items())[:5])}, out of range {strays[:5]}"
            )


def replay_mismatches(rec: Recording, scenario: Scenario) -> tuple[Counter[str], list[str]]:
    """Re-run each drone's controller on its recorded detections, in tick order, and compare with its
    recorded commands; then solve every ``optimal`` command's QP again with one fresh FovCbf (other warm
    starts: the answer must not depend on them). Returns (statuses checked, mismatches)."""
    detections = rec.detections()
    commands = rec.commands()
    statuses: Counter[str] = Counter()
    bad: list[str] = []
    fresh = FovCbf(scenario.cbf)
    optimal: list[tuple[int, int, messages.Detections, messages.Command]] = []
    for drone in scenario.drone_ids:
        ctrl = scenario.drone_controller(drone)
        cmd_by_tick = dict(commands.get(drone, []))
        for tick, det in detections.get(drone, []):
            rec_cmd = cmd_by_tick.get(tick)
            if rec_cmd is None:
                bad.append(f"drone {drone} tick {tick}: no recorded cmd")
                continue
            mine = ctrl.step(det)
            statuses[rec_cmd.qp.status] += 1
            du = max(abs(a - b) for a, b in zip(mine.u, rec_cmd.u, strict=True))
            dd = max(abs(a - b) for a, b in zip(mine.u_des, rec_cmd.u_des, strict=True))
            if du > TOL or dd > TOL or mine.qp.status != rec_cmd.qp.status or mine.qp.used != rec_cmd.qp.used:
                bad.append(
                    f"drone {drone} tick {tick}: recorded u {rec_cmd.u} u_des {rec_cmd.u_des} "
                    f"{rec_cmd.qp.status} {rec_cmd.qp.used}; replay u {mine.u} u_des {mine.u_des} "
                    f"{mine.qp.status} {mine.qp.used}"
                )
            if rec_cmd.qp.status == "optimal":
                optimal.append((drone, tick, det, rec_cmd))
    neighbors_of = (lambda det: det.neighbors) if scenario.cbf_enabled else (lambda det: ())
    for drone, tick, det, rec_cmd in reversed(optimal):
        res = fresh.solve(neighbors_of(det), rec_cmd.u_des)
        du = max(abs(a - b) for a, b in zip(res.u, rec_cmd.u, strict=True))
        if res.status != "optimal" or du > TOL:
            bad.append(
                f"drone {drone} tick {tick}: fresh FovCbf {res.status} u {res.u}, recorded u {rec_cmd.u}"
            )
    return statuses, bad


def lost_edges(rec: Recording) -> tuple[set[tuple[int, int]], dict[tuple[int, int], float]]:
    """Initial edges, and the sim time at which each lost one was first missing (from the recording)."""
    states = rec.world_states()
    e0 = {tuple(e) for e in states[0].edges}
    first: dict[tuple[int, int], float] = {}
    for st in states:
        for e in e0 - {tuple(e) for e in st.edges}:
            first.setdefault(e, st.t)
    return e0, first


# ---------------------------------------------------------------------------------- paper-validation


@pytest.mark.timeout(240)
def test_paper_validation_stops_drone_0_short_of_the_gap(validation_run: RunResult) -> None:
    r = validation_run
    sc = r.scenario
    assert r.rc == 0, r.log
    s = r.summary
    assert s["completed"] is True and s["cbf_enabled"] is True, r.log
    assert s["ticks"] == sc.ticks == round(VALIDATION_DURATION / sc.dt)
    assert s["recording"] == str(r.path)
    assert sorted(map(tuple, s["initial_edges"])) == [(0, 1), (0, 2)]
    assert s["initial_edges_lost"] == []
    D = sc.cbf.safe_distance
    assert s["min_pair_distance_guarded"] >= D
    assert s["collisions_guarded"] == 0
    assert s["qp_status"].get("optimal", 0) > 0, s["qp_status"]

    states = r.rec.world_states()
    start, final = poses_by_id(states[0]), poses_by_id(states[-1])
    gap_x = min(final[1][0], final[2][0])
    assert final[0][0] < gap_x - 0.3, f"drone 0 at x = {final[0][0]:.3f}, drones 1/2 at x = {gap_x:.3f}"
    assert final[0][0] > start[0][0] + 1.0, "drone 0 never headed for its goal: the test would prove nothing"
    # It has stopped, not merely been slow: < 1 cm over the last 2 s (at full speed it would be 20 cm).
    two_s_before = poses_by_id(states[-1 - round(2.0 / sc.dt)])
    assert abs(final[0][0] - two_s_before[0][0]) < 0.01
    # The guarded pairs (seen at tick 0) stayed >= D apart at every tick, from the recording itself.
    closest = min(
        math.dist(poses_by_id(st)[i][:2], poses_by_id(st)[j][:2])
        for st in states
        for i, j in ((0, 1), (0, 2))
    )
    assert closest >= D
    assert closest == pytest.approx(s["min_pair_distance_guarded"], abs=1e-9)


# ------------------------------------------------------------------------------------ paper-coverage


@pytest.mark.timeout(240)
def test_paper_coverage_with_cbf_keeps_every_initial_edge(coverage_run: RunResult) -> None:
    r = coverage_run
    assert r.rc == 0, r.log
    assert r.summary["completed"] is True and r.summary["cbf_enabled"] is True
    assert r.summary["ticks"] == round(COVERAGE_DURATION / r.scenario.dt)
    assert len(r.summary["initial_edges"]) == 6, "the three drones start seeing each other"
    assert r.summary["initial_edges_lost"] == []
    e0, lost = lost_edges(r.rec)
    assert len(e0) == 6 and lost == {}
    assert r.summary["hover_ticks"] == {}, "an agent timed out: its drone hovered"
    assert r.summary["final_coverage_cost"] < r.summary["initial_coverage_cost"], "coverage did not progress"


@pytest.mark.timeout(240)
def test_paper_coverage_without_cbf_loses_an_initial_edge(coverage_no_cbf_run: RunResult) -> None:
    r = coverage_no_cbf_run
    assert r.rc == 0, r.log
    assert r.summary["completed"] is True and r.summary["cbf_enabled"] is False
    # No hover: a drone that hovered would have moved less, and the loss could come later than measured.
    assert r.summary["hover_ticks"] == {}, "an agent timed out: its drone hovered"
    assert r.summary["initial_edges_lost"], "Fig. 9: without the CBF the drones lose sight of each other"
    e0, lost = lost_edges(r.rec)
    assert len(e0) == 6
    assert {tuple(e) for e in r.summary["initial_edges_lost"]} == set(lost)
    # The duration keeps a margin past the first loss (measured at NO_CBF_FIRST_LOSS_S; lockstep makes it
    # the same every run): if the controller changes and the loss drifts late, this says so before it flakes.
    first = min(lost.values())
    assert first <= COVERAGE_DURATION - 3.0, f"first loss at {first:.2f} s (measured {NO_CBF_FIRST_LOSS_S} s)"


# -------------------------------------------------------------------------------------------- lockstep


@pytest.mark.timeout(240)
@pytest.mark.parametrize("which", RUN_FIXTURES)
def test_lockstep_is_lossless(which: str, request: pytest.FixtureRequest) -> None:
    r: RunResult = request.getfixturevalue(which)
    assert r.rc == 0, r.log
    assert not r.rec.truncated
    assert_lossless(r.rec, r.scenario.ticks, r.scenario.drone_ids)
    for st in r.rec.world_states():
        assert st.extra.get("hover") in ([], None), f"tick {st.tick}: drones {st.extra.get('hover')} hovered"


@pytest.mark.timeout(240)
def test_lockstep_is_deterministic(coverage_run: RunResult, runs_dir: Path) -> None:
    # The second run is recorded by a separate recorder process: the same seed gives the same run, and
    # the in-world recording holds the same messages as the process recorder's.
    again = swarm_run(
        runs_dir,
        "coverage-again",
        COVERAGE_SCENARIO,
        "--duration",
        str(COVERAGE_DURATION),
        "--recorder",
        "process",
    )
    a, b = coverage_run, again
    assert a.rec.metadata["recorder"]["by"] == "world" and b.rec.metadata["recorder"]["by"] == "swarm record"
    data_topics = [t for t in a.rec.topics if not t.endswith("/alive")]
    generic = {t.replace(a.rec.run_id, "<run>"): n for t, n in a.rec.counts.items() if t in data_topics}
    assert generic == {
        t.replace(b.rec.run_id, "<run>"): n for t, n in b.rec.counts.items() if not t.endswith("/alive")
    }, "messages per channel differ between the in-world and the process recording"
    assert a.rc == 0, a.log
    assert b.rc == 0, b.log
    assert a.rec.run_id != b.rec.run_id, "two runs, two run ids"
    assert a.scenario.seed == b.scenario.seed

    def det_payloads(rec: Recording) -> dict[tuple[int, int], bytes]:
        out = {}
        for m in rec.messages(kinds=["detections"]):
            drone = keys.parse(m.topic)[2]
            out[(drone, messages.decode_detections(m.payload).tick)] = m.payload
        return out

    def us(rec: Recording) -> dict[tuple[int, int], tuple[float, float, float]]:
        return {(drone, tick): c.u for drone, rows in rec.commands().items() for tick, c in rows}

    da, db = det_payloads(a.rec), det_payloads(b.rec)
    assert len(da) == a.scenario.ticks * len(a.scenario.drone_ids)
    assert da.keys() == db.keys()
    differ = sorted(k for k in da if da[k] != db[k])
    assert not differ, f"{len(differ)} detections differ, first (drone, tick) {differ[0]}"
    ua, ub = us(a.rec), us(b.rec)
    assert ua.keys() == ub.keys() == da.keys()
    differ = sorted(k for k in ua if ua[k] != ub[k])
    assert not differ, f"{len(differ)} u differ, first {differ[0]}: {ua[differ[0]]} vs {ub[differ[0]]}"


# ------------------------------------------------------------------------------------------ the QP


@pytest.mark.timeout(240)
@pytest.mark.parametrize("which", RUN_FIXTURES)
def test_recorded_commands_are_the_cbf_solutions(which: str, request: pytest.FixtureRequest) -> None:
    r: RunResult = request.getfixturevalue(which)
    statuses, bad = replay_mismatches(r.rec, r.scenario)
    assert not bad, f"{len(bad)} of {sum(statuses.values())} commands differ:\n" + "\n".join(bad[:10])
    assert sum(statuses.values()) == r.scenario.ticks * len(r.scenario.drone_ids)
    if r.scenario.cbf_enabled:
        assert statuses["optimal"] > 0, statuses


# ------------------------------------------------------------------------------------------ by hand


@pytest.mark.timeout(180)
def test_by_hand_start_finishes_by_itself_with_the_swarm_run_layout(
    tmp_path: Path, validation_run: RunResult
) -> None:
    scenario = load_scenario("paper-validation")
    endpoint = free_endpoint()
    run = f"byhand-{secrets.token_hex(3)}"
    out = tmp_path / "byhand.mcap"
    with ProcessSet(tmp_path / "logs") as ps:
        world = ps.spawn(
            "world",
            [
                *CLI,
                "world",
                "paper-validation",
                "--listen",
                endpoint,
                "--run",
                run,
                "--wait-recorder",
                "--duration",
                str(BY_HAND_DURATION),
            ],
        )
        # No waiting for the world: the parts may come up in any order (clients retry until it listens).
        recorder = ps.spawn("recorder", [*CLI, "record", "--connect", endpoint, "--out", str(out)])
        agents = [
            ps.spawn(f"agent-{i}", [*CLI, "agent", "--id", str(i), "--connect", endpoint])
            for i in scenario.drone_ids
        ]
        codes = ps.wait_all([world, recorder, *agents], PART_TIMEOUT)
        logs = "\n\n".join(p.describe() for p in (world, recorder, *agents))
    assert codes == dict.fromkeys(codes, 0), f"exit codes {codes}\n{logs}"
    assert "OPEN" in world.stderr() and "credentials" in world.stderr(), "an open router must say so"
    ticks = round(BY_HAND_DURATION / scenario.dt)
    for agent in agents:
        assert f"answered {ticks} ticks" in agent.stderr(), agent.describe()

    rec = Recording.open(out)
    assert not rec.truncated
    assert rec.run_id == run, "the recorder found the run by itself"
    assert scenario_from_toml(rec.scenario_toml).duration == BY_HAND_DURATION
    assert_lossless(rec, ticks, scenario.drone_ids)
    # The same layout as `swarm run`'s in-world recording, plus the recorder's own liveliness channel
    # (the world records its own token and the agents'; it has no recorder to record).
    by_hand, in_world = layout(rec), layout(validation_run.rec)
    rec_alive = ("swarm/<run>/recorder/alive", "msgpack", "", "")
    assert rec_alive in by_hand["channels"] and rec_alive not in in_world["channels"]
    by_hand["channels"].remove(rec_alive)
    assert by_hand == in_world


# ------------------------------------------------------------------------------------ access control


@dataclass
class Attack:
    """What an intruder holding drone 2's credentials (or none, on an open router) got and did."""

    run: str
    rec: Recording
    scenario: Scenario
    codes: dict[str, int]
    logs: str
    own: list[str]  # keys of the samples it received on drone 2's detections (allowed)
    foreign: list[str]  # keys of the samples of drone 1 it received, on any of its subscribers
    puts: int


def _garbage_cmd(tick: int, dt: float) -> bytes:
    """A well-formed command for drone 1 that would make it fly forward at full speed."""
    qp = messages.QpReport("optimal", 1.0, (), ())
    return messages.encode_cmd(messages.Command(tick, tick * dt, (0.1, 0.0, 0.0), (0.1, 0.0, 0.0), qp))


def attack_drone_1(tmp_path: Path, secured: bool) -> Attack:
    """A paper-validation world (with run credentials, or open), its recorder and agents, and an in-test
    Zenoh client that tries to steer drone 1 and to read its detections. With ``secured`` the intruder
    uses drone 2's credentials (a second session of that user: agent 2 keeps its own)."""
    scenario = with_overrides(load_scenario("paper-validation"), duration=ACL_DURATION)
    ids = scenario.drone_ids
    endpoint = free_endpoint()
    run = f"acl-{secrets.token_hex(3)}"
    out = tmp_path / "acl.mcap"
    world_argv = [
        *CLI,
        "world",
        "paper-validation",
        "--listen",
        endpoint,
        "--wait-recorder",
        "--duration",
        str(ACL_DURATION),
    ]
    creds = None
    if secured:
        creds = RunCredentials.generate(run, ids)
        world_argv += ["--credentials", str(creds.to_file(tmp_path / "run.json"))]
    else:
        world_argv += ["--run", run]

    def env_of(c) -> dict[str, str]:
        return clean_env(c.to_env() if c is not None else None)

    own: list[str] = []
    foreign: list[str] = []
    puts = 0
    with ProcessSet(tmp_path / "logs") as ps:
        world = ps.spawn("world", world_argv)
        world.wait_event("listening", PART_TIMEOUT)
        session = open_session(client_config(endpoint, creds.drone(2) if creds else None), what="intruder")
        subs: dict[str, Any] = {}
        try:
            subs["own"] = session.declare_subscriber(keys.detections(run, 2))
            subs["victim"] = session.declare_subscriber(keys.detections(run, 1))
            subs["wild"] = session.declare_subscriber(keys.detections_all(run))
            subs["drone1"] = session.declare_subscriber(f"{keys.drone_root(run, 1)}/**")
            # Everyone else starts only now, so the intruder is in place before tick 0.
            recorder = ps.spawn(
                "recorder",
                [*CLI, "record", "--connect", endpoint, "--out", str(out), "--run", run],
                env=env_of(creds.recorder if creds else None),
            )
            agents = [
                ps.spawn(
                    f"agent-{i}",
                    [*CLI, "agent", "--id", str(i), "--connect", endpoint, "--run", run],
                    env=env_of(creds.drone(i) if creds else None),
                )
                for i in ids
            ]
            victim_cmd = keys.cmd(run, 1)
            tick = 0
            forged: set[bytes] = set()

            def drain() -> bool:
                nonlocal tick
                fresh = False
                for name, sub in subs.items():
                    while (s := sub.try_recv()) is not None:
                        key = str(s.key_expr)
                        if key == victim_cmd and s.payload.to_bytes() in forged:
                            continue  # our own put, delivered to our own subscriber inside the session
                        if keys.parse(key)[2] == 1:
                            foreign.append(key)
                        elif name == "own":
                            own.append(key)
                            tick = max(tick, messages.decode_detections(s.payload.to_bytes()).tick)
                            fresh = True
                return fresh

            deadline = time.monotonic() + PART_TIMEOUT
            while world.poll() is None and time.monotonic() < deadline:
                fresh = drain()
                # Drone 1's command for the tick being played (learnt from drone 2's own detections)
                # and the next one, again and again: on an open router some land before the agent's.
                for k in (tick, tick + 1):
                    payload = _garbage_cmd(k, scenario.dt)
                    forged.add(payload)
                    session.put(victim_cmd, payload)
                    puts += 1
                if not fresh:
                    time.sleep(0.001)
            codes = ps.wait_all([world, recorder, *agents], PART_TIMEOUT)
            end = time.monotonic() + 0.5  # anything still in flight to the intruder
            while time.monotonic() < end:
                drain()
                time.sleep(0.01)
        finally:
            try:
                for sub in subs.values():
                    with contextlib.suppress(zenoh.ZError):
                        sub.undeclare()
            finally:
                session.close()
        logs = "\n\n".join(p.describe() for p in ps.procs)
    rec = Recording.open(out)
    return Attack(run, rec, scenario, codes, logs, own, foreign, puts)


@pytest.mark.timeout(180)
def test_drone_credentials_cannot_steer_or_read_another_drone(tmp_path: Path) -> None:
    a = attack_drone_1(tmp_path, secured=True)
    ticks = a.scenario.ticks
    assert a.codes == dict.fromkeys(a.codes, 0), f"exit codes {a.codes}\n{a.logs}"
    # The intruder's session worked and was live during the run: it got its own (drone 2's) detections.
    assert a.own, "the intruder received none of drone 2's detections: its session did not work"
    assert a.puts >= len(a.own)
    # ...but nothing of drone 1's, on any subscriber, although drone 1's agent got every one of them.
    assert a.foreign == [], f"received {len(a.foreign)} samples of drone 1: {sorted(set(a.foreign))}"
    assert not a.rec.truncated
    assert_lossless(a.rec, ticks, a.scenario.drone_ids)
    assert a.rec.counts[keys.detections(a.run, 1)] == ticks
    # Every recorded cmd of drone 1 is its agent's: one per tick, each the controller's answer (hold: 0).
    assert a.rec.counts[keys.cmd(a.run, 1)] == ticks
    statuses, bad = replay_mismatches(a.rec, a.scenario)
    assert not bad, "\n".join(bad[:10])
    assert all(c.u == (0.0, 0.0, 0.0) for _, c in a.rec.commands()[1])
    # The world never saw a forged command either (it would have rejected the ones ahead of its tick),
    # and drone 1 never moved.
    states = a.rec.world_states()
    assert all(st.extra.get("rejected") == 0 for st in states), "the world received (and rejected) samples"
    assert {poses_by_id(st)[1] for st in states} == {a.scenario.drone(1).pose}


@pytest.mark.timeout(180)
def test_the_same_attack_works_on_an_open_router(tmp_path: Path) -> None:
    """The control of the test above: without credentials the router is open, so the intruder reads
    drone 1's detections and its forged commands reach the router (the recorder records them)."""
    a = attack_drone_1(tmp_path, secured=False)
    ticks = a.scenario.ticks
    assert a.codes == dict.fromkeys(a.codes, 0), f"exit codes {a.codes}\n{a.logs}"
    assert a.own and a.foreign, f"own {len(a.own)}, drone 1's {len(a.foreign)}"
    assert a.rec.counts[keys.cmd(a.run, 1)] > ticks, "the forged commands did not reach the router"
    assert max(st.extra.get("rejected", 0) for st in a.rec.world_states()) > 0


# ---------------------------------------------------------------------------------------------- Ctrl-C


@pytest.mark.timeout(180)
def test_sigint_mid_run_leaves_no_child_and_a_finished_recording(tmp_path: Path) -> None:
    scenario = load_scenario("paper-coverage")
    out = tmp_path / "interrupted.mcap"
    with ProcessSet(tmp_path / "logs") as ps:
        run = ps.spawn(
            "swarm-run", [*CLI, "run", "paper-coverage", "--duration", "600", "--json", "--out", str(out)]
        )

        def alive() -> bool:
            if run.poll() is not None:
                raise AssertionError(f"swarm run exited early\n{run.describe()}")
            return True

        wait_for(
            lambda: alive() and out.exists() and out.stat().st_size > 0, RUN_TIMEOUT, "the recording file"
        )
        size0 = out.stat().st_size
        # Grown well past its header and scenario: ticks are being recorded.
        wait_for(
            lambda: alive() and out.stat().st_size > size0 + 16_384, RUN_TIMEOUT, "the recording to grow"
        )
        kids = children_of(run.pid)
        ps.adopt(kids)  # whatever happens, they are stopped by PID at the end
        names = {k.pid: cmdline(k.pid) for k in kids}
        # The world (which records) and one agent per drone.
        assert len(kids) == 1 + len(scenario.drones), f"children of swarm run: {names}"
        run.popen.send_signal(signal.SIGINT)
        rc = run.wait(60)
        left = {k.pid: names[k.pid] for k in kids if is_running(k)}
    assert rc == 130, run.describe()
    assert not left, f"children left running after swarm run exited: {left}"
    summary = last_json_object(run.stdout())
    assert summary["completed"] is False
    assert 0 < summary["ticks"] < with_overrides(scenario, duration=600.0).ticks
    with open(out, "rb") as fh:
        mcap_summary = make_reader(fh).get_summary()
    assert mcap_summary is not None and mcap_summary.statistics is not None
    assert mcap_summary.statistics.message_count > 0
    rec = Recording.open(out)
    assert not rec.truncated
    assert scenario_from_toml(rec.scenario_toml).duration == 600.0
    n = len(rec.world_states())
    assert n == summary["ticks"]
    assert_lossless(rec, round(600.0 / scenario.dt), scenario.drone_ids, complete_below=n)


@pytest.mark.slow
def test_sigkill_of_swarm_run_leaves_no_orphan(tmp_path: Path) -> None:
    """Even a SIGKILLed orchestrator (no handler runs) leaves no child: each has PR_SET_PDEATHSIG, and
    the world, which records and is told to stop, still finishes its file."""
    out = tmp_path / "killed.mcap"
    with ProcessSet(tmp_path / "logs") as ps:
        run = ps.spawn("swarm-run", [*CLI, "run", "paper-coverage", "--duration", "600", "--out", str(out)])
        wait_for(lambda: out.exists() and out.stat().st_size > 16_384, RUN_TIMEOUT, "the recording to grow")
        kids = children_of(run.pid)
        ps.adopt(kids)
        names = {k.pid: cmdline(k.pid) for k in kids}
        assert len(kids) == 4, names  # the world (recording) and three agents
        run.popen.send_signal(signal.SIGKILL)
        run.wait(10)
        wait_for(lambda: not any(is_running(k) for k in kids), 15.0, "the children to exit")
    rec = Recording.open(out)
    assert not rec.truncated
    assert len(rec.world_states()) > 0
