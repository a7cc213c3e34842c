"""Faults, with real processes and real signals: dead, hung and slow agents, a killed world, a killed
recorder, and SIGINT / SIGTERM on every part and on ``swarm run``.

The parts are started by hand, as DESIGN's by-hand start does (``swarm world ... --listen``, ``swarm record``,
``swarm agent``, open router, no credentials), through :class:`helpers.ProcessSet` (output to files, every
wait bounded, whatever is left stopped by PID). An in-test Zenoh client, :class:`Monitor`, follows the run
live (world/state and the commands), so faults are injected at known ticks; the recording is read back
afterwards and checked strictly: every tick's pose change is explained by the command the world says it
applied (a recorded command of that drone) or by hover, never by anything else.

Timing is tolerant (a loaded 2-core machine: 100-350 ms stalls happen); behaviour is strict. The figures
each test measures (exit times, messages lost, hover ticks...) are collected in ``FIGURES`` and printed
as one table at the end of the module.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
import secrets
import signal
import threading
import time
from bisect import bisect_left, bisect_right
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import msgpack
import pytest
import zenoh
from helpers import (
    CLI,
    Proc,
    ProcessSet,
    ProcInfo,
    children_of,
    clean_env,
    cmdline,
    descendants_of,
    free_endpoint,
    is_running,
    last_json_object,
    proc_info,
    wait_for,
)
from mcap.reader import make_reader

from drone_agent.agent import DELAY_ENV
from swarm_runtime.bag.metrics import compute
from swarm_runtime.bag.recording import Recording
from swarm_runtime.control import frames
from swarm_runtime.scenario import (
    Scenario,
    load_scenario,
    scenario_from_map,
    scenario_from_toml,
    with_overrides,
)
from swarm_runtime.wire import keys, messages
from swarm_runtime.wire.transport import client_config, open_session

pytestmark = pytest.mark.slow

SCENARIO = "paper-coverage"
BASE = load_scenario(SCENARIO)
DT = BASE.dt  # 0.02 s
STALE_AFTER = BASE.world.stale_after  # 0.2 s
IDS = BASE.drone_ids  # (0, 1, 2)
#: Bound on a part reaching a state (listening, started, rejoined...): start-up is 2-5 s here.
START_TIMEOUT = 60.0
#: Bound on a part exiting by itself.
EXIT_TIMEOUT = 60.0
#: Stop a run that outlives its checks: its duration is long on purpose (the checks end it).
LONG = 600.0
#: A command recorded this long before a world state must have reached the world before the tick it
#: describes was decided (the world is the router: it has every command before the recorder does).
ARRIVAL_SLACK_NS = 50_000_000
#: Pose comparisons: the world integrates exactly, so a hover leaves a pose bit for bit, a command to
#: rounding.
POSE_TOL = 1e-9

#: Figures for docs/results/robustness.md: (fault, figure, value), printed as a table when the module ends.
FIGURES: list[tuple[str, str, str]] = []


def figure(fault: str, name: str, value: Any) -> None:
    FIGURES.append((fault, name, value if isinstance(value, str) else json.dumps(value)))


@pytest.fixture(scope="module", autouse=True)
def _print_figures(request: pytest.FixtureRequest):
    yield
    if not FIGURES:
        return
    reporter = request.config.pluginmanager.getplugin("terminalreporter")
    capture = request.config.pluginmanager.getplugin("capturemanager")
    width = max(len(f) for f, _, _ in FIGURES)
    nwidth = max(len(n) for _, n, _ in FIGURES)
    lines = ["", "fault-injection figures", f"{'fault':<{width}}  {'figure':<{nwidth}}  value"]
    lines += [f"{f:<{width}}  {n:<{nwidth}}  {v}" for f, n, v in FIGURES]
    # Printed past pytest's output capture, so it shows without -s.
    with capture.global_and_fixture_disabled() if capture is not None else contextlib.nullcontext():
        for line in lines:
            if reporter is not None:
                reporter.write_line(line)
            else:  # pragma: no cover - pytest without its terminal plugin
                print(line)


# ------------------------------------------------------------------------------------------ the monitor


class Monitor:
    """An in-test Zenoh client of the (open) router that follows a run live.

    It sees what a monitoring tool would: every sample of ``swarm/<run>/**`` (world/state, detections,
    commands, config), counted per key, with the latest world state and each drone's latest command.
    The callback only decodes and counts (fast), under one lock.
    """

    def __init__(self, endpoint: str, run: str) -> None:
        self.run = run
        self.lock = threading.Lock()
        self.counts: Counter[str] = Counter()
        self.state: messages.WorldState | None = None
        self.cmd_tick: dict[int, int] = {}
        self.cmd_seen: dict[int, float] = {}  # drone -> time.monotonic() of its latest command
        self.session = open_session(client_config(endpoint), what="monitor")
        try:
            self.sub = self.session.declare_subscriber(keys.run_all(run), self._on)
        except BaseException:
            self.session.close()
            raise

    def _on(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        kind = keys.message_kind(key)
        try:
            state = messages.decode_world_state(sample.payload.to_bytes()) if kind == "world_state" else None
            cmd = messages.decode_cmd(sample.payload.to_bytes()) if kind == "cmd" else None
            drone = keys.parse(key)[2]
        except Exception:  # a monitor never dies of a sample; the recording is checked afterwards
            return
        now = time.monotonic()
        with self.lock:
            self.counts[key] += 1
            if state is not None:
                self.state = state
            if cmd is not None and drone is not None:
                self.cmd_tick[drone] = max(self.cmd_tick.get(drone, -1), cmd.tick)
                self.cmd_seen[drone] = now

    @property
    def tick(self) -> int:
        with self.lock:
            return self.state.tick if self.state is not None else -1

    def hovering(self) -> list[int]:
        with self.lock:
            return list(self.state.extra.get("hover", [])) if self.state is not None else []

    def total(self) -> int:
        with self.lock:
            return sum(self.counts.values())

    def snapshot(self) -> tuple[int, Counter[str]]:
        """The latest world tick and the per-key counts, at one instant."""
        with self.lock:
            return (self.state.tick if self.state is not None else -1), Counter(self.counts)

    def wait_tick(self, tick: int, timeout: float, what: str, world: Proc | None = None) -> int:
        """Wait (bounded) until the world has published ``tick``; fail early if ``world`` exits."""

        def reached() -> int | None:
            now = self.tick
            if now >= tick:
                return now
            if world is not None and world.poll() is not None:
                raise AssertionError(f"the world exited at tick {now}, before {what}\n{world.describe()}")
            return None

        return wait_for(reached, timeout, f"{what} (tick {tick}; the world is at {self.tick})", 0.01)

    def close(self) -> None:
        try:
            with contextlib.suppress(zenoh.ZError):
                self.sub.undeclare()
        finally:
            self.session.close()


# ---------------------------------------------------------------------------------------- the parts


@dataclass
class Parts:
    """A by-hand run: its world, recorder and agents, the monitor, and where things are."""

    ps: ProcessSet
    endpoint: str
    run: str
    out: Path
    scenario: Scenario
    world: Proc
    recorder: Proc
    agents: dict[int, Proc]
    monitor: Monitor
    spawned: list[Proc] = field(default_factory=list)

    def spawn_agent(self, drone: int, name: str, delay: float | None = None) -> Proc:
        env = clean_env({DELAY_ENV: str(delay)} if delay else None)
        argv = [*CLI, "agent", "--id", str(drone), "--connect", self.endpoint, "--run", self.run]
        proc = self.ps.spawn(name, argv, env=env)
        self.spawned.append(proc)
        return proc

    def logs(self) -> str:
        return "\n\n".join(p.describe() for p in self.spawned)


def write_scenario(tmp: Path, name: str = "scenario", **world: float) -> Path:
    """The built-in scenario with ``world`` fields changed, written as TOML in ``tmp``."""
    data = BASE.to_map()
    data["world"].update(world)
    path = tmp / f"{name}.toml"
    path.write_text(scenario_from_map(data, source="test").to_toml(), encoding="utf-8")
    return path


@contextlib.contextmanager
def by_hand(
    tmp: Path,
    *,
    mode: str,
    duration: float,
    scenario: Path | str = SCENARIO,
    delays: dict[int, float] | None = None,
):
    """World (``--wait-recorder``), monitor, recorder and one agent per drone, started by hand; yields
    :class:`Parts` once tick 0 is out. Everything still running is stopped by PID on the way out."""
    sc = with_overrides(load_scenario(str(scenario)), duration=duration, mode=mode)
    endpoint = free_endpoint()
    run = f"fault-{secrets.token_hex(3)}"
    out = tmp / "run.mcap"
    with ProcessSet(tmp / "logs") as ps:
        world = ps.spawn(
            "world",
            [*CLI, "world", str(scenario), "--listen", endpoint, "--run", run, "--wait-recorder",
             "--duration", str(duration), "--mode", mode],
        )  # fmt: skip
        world.wait_event("listening", START_TIMEOUT)
        monitor = Monitor(endpoint, run)  # before anyone else: it sees everything the recorder sees
        try:
            recorder = ps.spawn(
                "recorder", [*CLI, "record", "--connect", endpoint, "--out", str(out), "--run", run]
            )
            parts = Parts(ps, endpoint, run, out, sc, world, recorder, {}, monitor, [world, recorder])
            for i in sc.drone_ids:
                parts.agents[i] = parts.spawn_agent(i, f"agent-{i}", (delays or {}).get(i))
            world.wait_event("started", START_TIMEOUT)
            yield parts
        finally:
            monitor.close()


def run_processes(run: str) -> list[str]:
    """Command lines of every process on this machine that carries ``run`` (each by-hand part does)."""
    out = []
    for name in os.listdir("/proc"):
        if name.isdigit() and int(name) != os.getpid():
            info = proc_info(int(name))
            line = cmdline(int(name))
            if info is not None and info.state not in ("Z", "X") and f"--run {run}" in line:
                out.append(f"{name}: {line}")
    return out


def assert_no_orphans(parts: Parts, family: Iterable[ProcInfo] = ()) -> None:
    left = [i for i in family if is_running(i)]
    assert not left, f"descendants left running: {left}"
    assert not (procs := run_processes(parts.run)), f"processes of run {parts.run} still running: {procs}"


def family_of(procs: Iterable[Proc]) -> list[ProcInfo]:
    return [d for p in procs for d in descendants_of(p.pid)]


def signal_and_time(procs: dict[str, Proc], sig: int, target: Proc, timeout: float) -> dict[str, float]:
    """Send ``sig`` to ``target``; return, per process of ``procs``, seconds from the signal to its exit."""
    t0 = time.monotonic()
    os.kill(target.pid, sig)
    exited: dict[str, float] = {}
    while len(exited) < len(procs) and time.monotonic() - t0 < timeout:
        for name, p in procs.items():
            if name not in exited and p.poll() is not None:
                exited[name] = time.monotonic() - t0
        time.sleep(0.005)
    return exited


def signal_name(sig: int) -> str:
    return signal.Signals(sig).name


# ------------------------------------------------------------------------------------ the recording


def poses(state: messages.WorldState) -> dict[int, tuple[float, float, float]]:
    return {int(r[0]): (r[1], r[2], r[3]) for r in state.poses}


def same_pose(a: Iterable[float], b: Iterable[float]) -> bool:
    a, b = tuple(a), tuple(b)
    dth = math.remainder(a[2] - b[2], math.tau)
    return abs(a[0] - b[0]) <= POSE_TOL and abs(a[1] - b[1]) <= POSE_TOL and abs(dth) <= POSE_TOL


def moved(a: Iterable[float], b: Iterable[float]) -> float:
    a, b = tuple(a), tuple(b)
    return math.hypot(a[0] - b[0], a[1] - b[1]) + abs(math.remainder(a[2] - b[2], math.tau))


@dataclass
class Applied:
    """What the recording says the world did with one drone, tick by tick."""

    hover: set[int]
    applied: dict[int, int]  # tick -> tick of the recorded command the world applied
    cmd_ticks: list[int]  # every recorded command's tick, in log order
    cmd_log: list[int]  # and its log time, ns


def applied_commands(rec: Recording, scenario: Scenario, window: int = 60) -> dict[int, Applied]:
    """Explain every tick's pose change of every drone, or fail.

    A tick the world marked ``hover`` must leave the pose exactly as it was. Any other tick must move the
    pose exactly as one recorded command of that drone would (integrated over dt): in lockstep the
    command of that very tick; in realtime one answering a tick at most ``window`` ticks older (zero-order
    hold: the latest one it had; among equal candidates the newest is taken).
    """
    states = rec.world_states()
    assert [s.tick for s in states] == list(range(len(states))), "world states are not ticks 0..n-1"
    cmds = rec.commands()
    log_of: dict[int, list[tuple[int, int]]] = {i: [] for i in scenario.drone_ids}
    for m in rec.messages(kinds=["cmd"]):
        log_of[keys.parse(m.topic)[2]].append((m.log_time_ns, m.decode().tick))
    out: dict[int, Applied] = {}
    bad: list[str] = []
    for drone in scenario.drone_ids:
        rows = cmds.get(drone, [])
        ticks = [t for t, _ in rows]
        info = Applied(set(), {}, [t for _, t in log_of[drone]], [lt for lt, _ in log_of[drone]])
        for s0, s1 in zip(states, states[1:], strict=False):
            p0, p1 = poses(s0)[drone], poses(s1)[drone]
            if drone in s0.extra.get("hover", []):
                info.hover.add(s0.tick)
                if not same_pose(p0, p1):
                    bad.append(f"drone {drone} tick {s0.tick}: marked hover but moved {moved(p0, p1):.3g}")
                continue
            lo = s0.tick if scenario.mode == "lockstep" else s0.tick - window
            cand = [
                c.tick
                for c in (rows[j][1] for j in range(bisect_left(ticks, lo), bisect_right(ticks, s0.tick)))
                if same_pose(frames.integrate_body_velocity(p0, c.u, scenario.dt), p1)
            ]
            if not cand:
                bad.append(
                    f"drone {drone} tick {s0.tick}: pose change {moved(p0, p1):.3g} is no recorded command's"
                )
                continue
            info.applied[s0.tick] = max(cand)
        out[drone] = info
    assert not bad, f"{len(bad)} unexplained ticks:\n" + "\n".join(bad[:20])
    return out


def assert_latest_applied(rec: Recording, applied: dict[int, Applied], drones: Iterable[int]) -> None:
    """Zero-order hold, not drift: at every tick a drone flies the newest command the world had, i.e. one at
    least as new as every command recorded ``ARRIVAL_SLACK_NS`` before that tick's world state."""
    state_log = {m.decode().tick: m.log_time_ns for m in rec.messages(kinds=["world_state"])}
    bad = []
    for drone in drones:
        a = applied[drone]
        newest = []  # prefix max of the command ticks, in log order
        for t in a.cmd_ticks:
            newest.append(max(t, newest[-1]) if newest else t)
        for tick, used in a.applied.items():
            n = bisect_left(a.cmd_log, state_log[tick] - ARRIVAL_SLACK_NS)
            if n and min(newest[n - 1], tick) > used:
                bad.append(
                    f"drone {drone} tick {tick}: applied the command of tick {used}, had {newest[n - 1]}"
                )
    assert not bad, f"{len(bad)} ticks flew an outdated command:\n" + "\n".join(bad[:20])


def liveliness(rec: Recording, key: str) -> list[tuple[int, bool]]:
    """(log time, alive) of every recorded liveliness change of ``key``."""
    return [(m.log_time_ns, bool(msgpack.unpackb(m.payload)["alive"])) for m in rec.messages(topics=[key])]


def world_done(world: Proc) -> dict[str, Any]:
    done = [e for e in world.status_events() if e.get("event") == "done"]
    assert len(done) == 1, f"the world reported {len(done)} 'done' lines\n{world.describe()}"
    return done[0]


def superseded(agent: Proc) -> int:
    m = re.search(r"\((\d+) detections superseded", agent.stderr())
    assert m, f"no final line from the agent\n{agent.describe()}"
    return int(m.group(1))


def swarm_recover(ps: ProcessSet, src: Path, dst: Path) -> Proc:
    return ps.run(f"recover-{dst.stem}", [*CLI, "recover", str(src), "-o", str(dst)], 60.0)


def summary_of(path: Path):
    with open(path, "rb") as fh:
        return make_reader(fh).get_summary()


# =========================================================================== 1. realtime: dead agent


@pytest.mark.timeout(150)
def test_realtime_dead_agent_hovers_and_rejoins_after_restart(tmp_path: Path) -> None:
    victim = 1
    others = [i for i in IDS if i != victim]
    with by_hand(tmp_path, mode="realtime", duration=LONG) as p:
        m = p.monitor
        m.wait_tick(75, START_TIMEOUT, "1.5 s of flight", p.world)
        old = p.agents[victim]
        os.kill(old.pid, signal.SIGKILL)
        t_kill, k_kill = time.monotonic(), m.tick
        assert old.wait(10) == -signal.SIGKILL
        # The world goes on; after stale_after the dead agent's drone hovers, the others fly.
        wait_for(lambda: victim in m.hovering(), 10, f"drone {victim} to hover")
        k_hover = m.tick
        m.wait_tick(k_hover + 75, 20, "1.5 s of hovering", p.world)
        assert victim in m.hovering(), m.hovering()
        new = p.spawn_agent(victim, f"agent-{victim}-restarted")
        t_restart, k_restart = time.monotonic(), m.tick
        wait_for(
            lambda: m.cmd_tick.get(victim, -1) > k_restart or new.poll() is not None,
            START_TIMEOUT,
            "the restarted agent's first command",
        )
        assert new.poll() is None, new.describe()
        t_rejoin, k_rejoin = time.monotonic(), m.tick
        m.wait_tick(k_rejoin + 75, 20, "1.5 s after the rejoin", p.world)
        wait_for(lambda: victim not in m.hovering(), 10, f"drone {victim} to stop hovering after the rejoin")
        # Done: end the run (its duration is long on purpose) with Ctrl-C to the world, which exits
        # 128 + SIGINT after closing cleanly; agents and recorder then leave by themselves.
        os.kill(p.world.pid, signal.SIGINT)
        codes = p.ps.wait_all([p.world, p.recorder, new, *(p.agents[i] for i in others)], EXIT_TIMEOUT)
        logs = p.logs()
    assert codes == {
        "world": 130,
        "recorder": 0,
        f"agent-{victim}-restarted": 0,
        **{f"agent-{i}": 0 for i in others},
    }, f"{codes}\n{logs}"
    done = world_done(p.world)
    assert done["reason"] == "interrupted"

    rec = Recording.open(p.out)
    assert not rec.truncated
    sc = scenario_from_toml(rec.scenario_toml)
    states = rec.world_states()
    assert abs(len(states) - done["ticks"]) <= 1, "the recorder lost world states"
    applied = applied_commands(rec, sc)
    assert_latest_applied(rec, applied, IDS)

    # The commands of the first agent, then those of the restarted one (told apart by log time).
    restart_ns = time.time_ns() - int((time.monotonic() - t_restart) * 1e9)
    a = applied[victim]
    old_cmds = [(lt, t) for lt, t in zip(a.cmd_log, a.cmd_ticks, strict=True) if lt < restart_ns]
    new_cmds = [(lt, t) for lt, t in zip(a.cmd_log, a.cmd_ticks, strict=True) if lt >= restart_ns]
    assert old_cmds and new_cmds
    (last_old_ns, k_last), (first_new_ns, k_first) = old_cmds[-1], new_cmds[0]
    assert k_last <= k_kill + 5 and k_first > k_last
    # The world kept ticking at ~1/dt while the agent was dead (sim time over the recorder's wall time).
    state_log = {msg.decode().tick: msg.log_time_ns for msg in rec.messages(kinds=["world_state"])}
    wall = (state_log[k_first] - state_log[k_last]) / 1e9
    rate = (k_first - k_last) / wall
    assert 0.75 / DT < rate < 1.25 / DT, f"{rate:.1f} ticks/s while agent {victim} was dead"
    # Its drone hovered through one unbroken block, from at most stale_after (+ slack) after its last
    # command until the restarted agent's first, and its pose stood still all along; the others flew.
    h0 = min((t for t in a.hover if t > k_last), default=None)
    assert h0 is not None and h0 < k_first, f"drone {victim} never hovered while its agent was dead"
    assert (h0 - k_last) * DT <= STALE_AFTER + 0.5, (
        f"hover began {(h0 - k_last) * DT:.2f} s after the last cmd"
    )
    holes = [t for t in range(h0, k_first) if t not in a.hover]
    assert not holes, f"drone {victim} flew at ticks {holes[:10]} with no agent alive"
    h1 = k_first - 1
    while h1 + 1 in a.hover:
        h1 += 1
    assert h1 <= k_first + 25, f"hover went on to tick {h1}; the first new command is of tick {k_first}"
    block = list(range(h0, h1 + 1))
    sb = {s.tick: s for s in states}
    assert same_pose(poses(sb[h0])[victim], poses(sb[h1 + 1])[victim])
    for i in others:
        assert len(applied[i].hover & set(block)) <= 0.1 * len(block) + 20, f"drone {i} hovered too"
        assert moved(poses(sb[h0])[i], poses(sb[h1])[i]) > 1e-3, (
            f"drone {i} stood still while {victim} was dead"
        )
        arrived = sum(1 for t in applied[i].cmd_ticks if h0 <= t <= h1)
        assert arrived >= 0.5 * len(block), f"drone {i}: {arrived} commands over {len(block)} ticks"
    # After the rejoin it flies again.
    after = range(h1 + 1, len(states) - 1)
    assert len(after) >= 50 and sum(1 for t in after if t in a.hover) <= 0.1 * len(after) + 20
    assert moved(poses(sb[h1 + 1])[victim], poses(states[-1])[victim]) > 1e-3
    # The metrics report the gap: hover ticks ~ dead time / dt (dead = last old -> first new command,
    # less stale_after), and agree with the world's own count.
    metrics = compute(rec)
    dead = (first_new_ns - last_old_ns) / 1e9 - STALE_AFTER
    expected = dead / DT
    assert abs(metrics.hover_ticks[victim] - int(done["hover_ticks"][str(victim)])) <= 1
    assert abs(len(block) - expected) <= 0.15 * expected + 15, (len(block), expected)
    assert metrics.hover_ticks[victim] >= len(block)
    # Liveliness: alive, gone at the kill, alive again after the restart.
    states_alive = [up for _, up in liveliness(rec, keys.drone_alive(p.run, victim))]
    assert states_alive[:3] == [True, False, True], states_alive

    figure("realtime: agent SIGKILL + restart", "ticks/s while dead", round(rate, 1))
    figure("realtime: agent SIGKILL + restart", "dead s (kill -> rejoin, wall)", round(t_rejoin - t_kill, 2))
    figure(
        "realtime: agent SIGKILL + restart",
        "hover ticks (metrics) / dead/dt",
        f"{metrics.hover_ticks[victim]} / {expected:.0f}",
    )
    figure("realtime: agent SIGKILL + restart", "restart -> first cmd s", round(t_rejoin - t_restart, 2))


# ======================================================================= 2. lockstep: dead, hung agent


@pytest.mark.timeout(150)
def test_lockstep_dead_and_hung_agents_do_not_deadlock_the_world(tmp_path: Path) -> None:
    timeout = 0.5
    scenario = write_scenario(tmp_path, "lockstep-timeout", agent_timeout=timeout)
    duration = 60.0
    ticks = round(duration / DT)
    dead, hung, fine = 0, 1, 2
    # The hung agent stays stopped this long (well inside Zenoh's 10 s lease): 1 s and 100 ticks leave
    # >= 1000 of the 3000 ticks for the rejoin even at 1,500 ticks/s.
    stop_s = 1.0
    with by_hand(tmp_path, mode="lockstep", duration=duration, scenario=scenario) as p:
        m = p.monitor
        m.wait_tick(200, START_TIMEOUT, "200 ticks", p.world)
        os.kill(p.agents[dead].pid, signal.SIGKILL)
        k_kill, t_kill = m.tick, time.monotonic()
        assert p.agents[dead].wait(10) == -signal.SIGKILL
        m.wait_tick(k_kill + 200, 30, "200 ticks without the dead agent", p.world)
        rate_dead = 200 / (time.monotonic() - t_kill)
        # Hung: SIGSTOP keeps its session and liveliness token (well within the Zenoh lease) but it
        # answers nothing; after agent_timeout the world goes on without it.
        os.kill(p.agents[hung].pid, signal.SIGSTOP)
        k_stop, t_stop = m.tick, time.monotonic()
        try:
            m.wait_tick(k_stop + 100, 30, "100 ticks with a hung agent", p.world)
            t_moved_on = time.monotonic()
            time.sleep(max(0.0, stop_s - (time.monotonic() - t_stop)))
            k_cont = m.tick
        finally:
            os.kill(p.agents[hung].pid, signal.SIGCONT)
        t_cont = time.monotonic()
        wait_for(lambda: m.cmd_tick.get(hung, -1) > k_cont, 20, "the resumed agent to answer again")
        t_rejoin = time.monotonic()
        codes = p.ps.wait_all([p.world, p.recorder, p.agents[hung], p.agents[fine]], EXIT_TIMEOUT + 60)
        logs = p.logs()
    assert codes == {"world": 0, "recorder": 0, f"agent-{hung}": 0, f"agent-{fine}": 0}, f"{codes}\n{logs}"
    done = world_done(p.world)
    assert done["reason"] == "duration" and done["ticks"] == ticks, done
    # The dead agent was noticed through its liveliness token (the world then stops waiting for it at
    # once; agent_timeout is the fallback if the token lingers); the hung one only by agent_timeout.
    assert "agent 0 is gone" in p.world.stderr()
    assert int(done["agent_timeouts"][str(dead)]) <= 1
    assert int(done["agent_timeouts"][str(hung)]) >= 1
    assert f"agent {hung} silent for {timeout:.1f} s" in p.world.stderr()

    rec = Recording.open(p.out)
    assert not rec.truncated
    sc = scenario_from_toml(rec.scenario_toml)
    assert sc.world.agent_timeout == timeout
    states = rec.world_states()
    assert [s.tick for s in states] == list(range(ticks))
    applied = applied_commands(rec, sc)  # lockstep: every non-hover tick flew exactly its own command
    for i, a in applied.items():
        assert all(used == t for t, used in a.applied.items()), f"drone {i} flew another tick's command"
    # Dead: hovers from its last command to the end, bit for bit in place.
    k_last = max(applied[dead].cmd_ticks)
    assert k_kill - 5 <= k_last <= k_kill + 25, (k_kill, k_last)
    assert set(range(k_last + 1, ticks - 1)) <= applied[dead].hover
    assert same_pose(poses(states[k_last + 1])[dead], poses(states[-1])[dead])
    metrics = compute(rec)
    assert metrics.hover_ticks[dead] == int(done["hover_ticks"][str(dead)]) >= ticks - 1 - k_last
    # Hung: one unbroken hover block from the stop until it answered again, then it flies.
    block = sorted(t for t in applied[hung].hover if t >= k_stop - 2)
    h0 = block[0]
    h1 = next((t for t, n in zip(block, block[1:], strict=False) if n != t + 1), block[-1])
    assert h0 <= k_stop + 25 and h1 >= k_cont - 2, (h0, h1, k_stop, k_cont)
    assert same_pose(poses(states[h0])[hung], poses(states[h1 + 1])[hung])
    after = range(h1 + 1, ticks - 1)
    assert len(after) >= 100, "the run ended too soon after the hung agent resumed"
    assert sum(1 for t in after if t in applied[hung].hover) <= 0.1 * len(after)
    assert moved(poses(states[h1 + 1])[hung], poses(states[-1])[hung]) > 1e-3
    # The survivor was never held up for long: it flew through both faults.
    assert len(applied[fine].hover) <= 0.05 * ticks
    assert moved(poses(states[k_kill])[fine], poses(states[h1])[fine]) > 1e-3
    # The hung agent's token never went: no liveliness change of drone 1 before the world's end.
    world_end = next((lt for lt, up in liveliness(rec, keys.world_alive(p.run)) if not up), None)
    hung_changes = [
        (lt, up) for lt, up in liveliness(rec, keys.drone_alive(p.run, hung)) if lt < (world_end or 0)
    ]
    assert [up for _, up in hung_changes] == [True], hung_changes
    assert superseded(p.agents[hung]) > 0, "the resumed agent answered stale detections one by one"

    figure("lockstep: agent SIGKILL", "world ticks/s after the kill", round(rate_dead))
    figure("lockstep: agent SIGKILL", "hover ticks (metrics)", metrics.hover_ticks[dead])
    figure("lockstep: agent SIGSTOP 1 s", "100 ticks past the stop after s", round(t_moved_on - t_stop, 2))
    figure("lockstep: agent SIGSTOP 1 s", "SIGCONT -> answering s", round(t_rejoin - t_cont, 2))
    figure(
        "lockstep: agent SIGSTOP 1 s",
        "hover ticks / agent_timeouts",
        f"{metrics.hover_ticks[hung]} / {done['agent_timeouts'][str(hung)]}",
    )
    figure(
        "lockstep: dead + hung",
        "run completed, world rc",
        f"{done['ticks']}/{ticks} ticks, rc {codes['world']}",
    )


# ============================================================================== 3. the world is killed


@pytest.mark.timeout(120)
def test_killed_world_every_client_leaves_within_2_s(tmp_path: Path) -> None:
    with by_hand(tmp_path, mode="realtime", duration=LONG) as p:
        p.monitor.wait_tick(50, START_TIMEOUT, "1 s of flight", p.world)
        family = family_of(p.spawned)
        clients = {"recorder": p.recorder, **{f"agent-{i}": a for i, a in p.agents.items()}}
        k_kill = p.monitor.tick
        exits = signal_and_time({"world": p.world, **clients}, signal.SIGKILL, p.world, 15.0)
        codes = {name: proc.poll() for name, proc in clients.items()}
        recovered = tmp_path / "recovered.mcap"
        rc_recover = swarm_recover(p.ps, p.out, recovered).returncode
        logs = p.logs()
        assert_no_orphans(p, family)
    assert p.world.returncode == -signal.SIGKILL
    # Every agent and the recorder noticed (the world's liveliness token went with its session) and
    # left by itself, with exit code 0: from where they stand the world ended.
    assert set(exits) == {"world", *clients}, (
        f"still running 15 s after the world died: {set(clients) - set(exits)}\n{logs}"
    )
    assert codes == dict.fromkeys(clients, 0), f"{codes}\n{logs}"
    slow = {n: round(t, 2) for n, t in exits.items() if t > 2.0}
    assert not slow, f"left more than 2 s after the world was killed: {slow}\n{logs}"
    # The recording is finished (the recorder closed it) or at least recoverable.
    rec = Recording.open(p.out)
    assert rc_recover in (0, 3)
    rec2 = Recording.open(recovered)
    assert not rec2.truncated and rec2.total == rec.total
    states = rec.world_states()
    assert states and states[-1].tick >= k_kill - 1
    assert [s.tick for s in states] == list(range(len(states)))

    figure(
        "world SIGKILL", "exit s after the kill", {n: round(t, 2) for n, t in exits.items() if n != "world"}
    )
    figure(
        "world SIGKILL",
        "recording",
        "truncated" if rec.truncated else f"finished, {rec.total} msgs; recover rc {rc_recover}",
    )


# =========================================================================== 4. the recorder is killed


@pytest.mark.timeout(120)
def test_killed_recorder_run_goes_on_and_recover_keeps_all_but_one_chunk(tmp_path: Path) -> None:
    duration = 6.0
    ticks = round(duration / DT)
    with by_hand(tmp_path, mode="realtime", duration=duration) as p:
        m = p.monitor
        m.wait_tick(100, START_TIMEOUT, "2 s of flight", p.world)
        os.kill(p.recorder.pid, signal.SIGKILL)
        k_kill, counts_at_kill = m.snapshot()
        t_kill = time.monotonic()
        assert p.recorder.wait(10) == -signal.SIGKILL
        size_at_kill = p.out.stat().st_size
        # The run goes on: --wait-recorder only holds tick 0; nothing waits for the recorder after.
        codes = p.ps.wait_all([p.world, *p.agents.values()], EXIT_TIMEOUT)
        t_end = time.monotonic()
        recovered = tmp_path / "recovered.mcap"
        rec_proc = swarm_recover(p.ps, p.out, recovered)
        logs = p.logs()
    assert codes == dict.fromkeys(codes, 0), f"{codes}\n{logs}"
    done = world_done(p.world)
    assert done["reason"] == "duration" and done["ticks"] == ticks
    assert p.world.stderr().count("recorder is gone") == 1
    assert t_end - t_kill < duration, "the world waited for the dead recorder"
    # The cut file is readable as it is (up to its last complete chunk), and `swarm recover` rebuilds it.
    cut = Recording.open(p.out)
    assert cut.truncated
    assert rec_proc.returncode in (0, 3), rec_proc.describe()
    rec = Recording.open(recovered)
    assert not rec.truncated and rec.total == cut.total
    assert rec.scenario_toml is not None and "kept" in rec_proc.stdout()
    with open(recovered, "rb") as fh:
        assert make_reader(fh).get_summary().statistics.message_count == rec.total
    states = [s.tick for s in rec.world_states()]
    assert states == list(range(len(states))), "the recovered states are not ticks 0..n-1"
    # Lost: at most what the recorder wrote after its last flush (one second at this rate, FLUSH_EVERY_S)
    # or one chunk / 1000 messages, whichever came first.
    data_keys = [k for k in counts_at_kill if keys.message_kind(k) is not None]
    seen = sum(counts_at_kill[k] for k in data_keys)
    kept = sum(rec.counts.get(k, 0) for k in data_keys)
    lost = seen - kept
    per_s = seen / (k_kill * DT)
    lost_ticks = k_kill - states[-1]
    assert lost >= 0 and kept > 0
    assert lost <= max(1000, 1.5 * per_s) + 50, f"lost {lost} of {seen} messages (~{per_s:.0f}/s)"
    assert lost_ticks * DT <= 1.5, f"lost {lost_ticks} ticks of world state"
    figure(
        "recorder SIGKILL (realtime, 2 s in)",
        "msgs lost / seen at kill",
        f"{lost} / {seen} ({lost_ticks} ticks)",
    )
    figure(
        "recorder SIGKILL (realtime, 2 s in)",
        "file at kill / recover rc",
        f"{size_at_kill} B / {rec_proc.returncode}",
    )
    figure("recorder SIGKILL (realtime, 2 s in)", "run went on", f"{done['ticks']}/{ticks} ticks, rc 0")


# ======================================================================== 5. SIGINT / SIGTERM, each part


@pytest.mark.timeout(150)
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=signal_name)
def test_signal_on_each_part_exits_cleanly(tmp_path: Path, sig: int) -> None:
    """An agent, then the recorder, then the world get ``sig``: each exits 128 + sig (the handler raises
    SystemExit(128 + signum) so ``with`` blocks close Zenoh and the file: deliberate, a shell's convention);
    the run survives the first two; a second recorder, started once the first has gone, finishes its
    file when the signalled world goes, and the agents left exit 0."""
    code = 128 + sig
    with by_hand(tmp_path, mode="realtime", duration=LONG) as p:
        m = p.monitor
        family = family_of(p.spawned)
        m.wait_tick(50, START_TIMEOUT, "1 s of flight", p.world)
        t_agent = signal_and_time({"agent": p.agents[0]}, sig, p.agents[0], 20.0)
        assert p.agents[0].poll() == code, p.agents[0].describe()
        k = m.tick
        wait_for(lambda: 0 in m.hovering(), 10, "drone 0 to hover")
        m.wait_tick(k + 25, 20, "the world to go on without agent 0", p.world)
        t_rec = signal_and_time({"recorder": p.recorder}, sig, p.recorder, 20.0)
        assert p.recorder.poll() == code, p.recorder.describe()
        k = m.tick
        m.wait_tick(k + 25, 20, "the world to go on without its recorder", p.world)
        out2 = tmp_path / "second.mcap"
        recorder2 = p.ps.spawn(
            "recorder-2", [*CLI, "record", "--connect", p.endpoint, "--out", str(out2), "--run", p.run]
        )
        p.spawned.append(recorder2)
        recorder2.wait_event("ready", START_TIMEOUT)
        wait_for(
            lambda: out2.stat().st_size > 8192 or recorder2.poll() is not None, 20, "the second recording"
        )
        family += family_of([recorder2])
        rest = {"world": p.world, "recorder-2": recorder2, "agent-1": p.agents[1], "agent-2": p.agents[2]}
        t_world = signal_and_time(rest, sig, p.world, 30.0)
        codes = {n: q.poll() for n, q in rest.items()}
        logs = p.logs()
        assert_no_orphans(p, family)
    assert codes == {"world": code, "recorder-2": 0, "agent-1": 0, "agent-2": 0}, f"{codes}\n{logs}"
    done = world_done(p.world)
    assert done["reason"] == "interrupted"
    # Both recordings are finished files (a summary and index that make_reader reads): the first one
    # closed on its signal, the second when the signalled world withdrew its token.
    for path in (p.out, out2):
        summary = summary_of(path)
        assert summary is not None and summary.statistics is not None and summary.statistics.message_count > 0
        rec = Recording.open(path)
        assert not rec.truncated and "recorder" in rec.metadata  # written at close
        states = [s.tick for s in rec.world_states()]
        assert states == list(range(states[0], states[0] + len(states))) and len(states) >= 25, path
    first, second = Recording.open(p.out), Recording.open(out2)
    assert first.world_states()[0].tick == 0
    assert liveliness(first, keys.drone_alive(p.run, 0))[-1][1] is False  # agent 0 withdrew its token
    # The second one holds the world's last tick and its goodbye.
    assert abs(second.world_states()[-1].tick - (done["ticks"] - 1)) <= 1
    assert liveliness(second, keys.world_alive(p.run))[-1][1] is False
    name = signal_name(sig)
    figure(
        f"{name} to each part",
        "exit s: agent / recorder / world",
        f"{t_agent['agent']:.2f} / {t_rec['recorder']:.2f} / {t_world['world']:.2f}",
    )
    figure(
        f"{name} to each part",
        "world -> others out s",
        {n: round(t, 2) for n, t in t_world.items() if n != "world"},
    )
    figure(f"{name} to each part", "exit codes", f"agent {code}, recorder {code}, world {code}, the rest 0")


@pytest.mark.timeout(150)
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=signal_name)
def test_signal_on_swarm_run_stops_every_child_and_finishes_the_recording(tmp_path: Path, sig: int) -> None:
    """``swarm run`` treats SIGTERM as Ctrl-C (cli.cmd_run: "SIGTERM behaves as Ctrl-C"): it stops its
    children in order, prints its summary of the partial run and exits 130 either way."""
    out = tmp_path / "run.mcap"
    with ProcessSet(tmp_path / "logs") as ps:
        run = ps.spawn(
            "swarm-run",
            [
                *CLI,
                "run",
                SCENARIO,
                "--mode",
                "realtime",
                "--duration",
                str(LONG),
                "--json",
                "--out",
                str(out),
            ],
        )

        def alive() -> bool:
            if run.poll() is not None:
                raise AssertionError(f"swarm run exited early\n{run.describe()}")
            return True

        wait_for(lambda: alive() and out.exists() and out.stat().st_size > 0, START_TIMEOUT, "the recording")
        size0 = out.stat().st_size
        wait_for(
            lambda: alive() and out.stat().st_size > size0 + 8192, START_TIMEOUT, "the recording to grow"
        )
        kids = children_of(run.pid)
        ps.adopt(kids)
        family = kids + [d for k in kids for d in descendants_of(k.pid)]
        names = {k.pid: cmdline(k.pid) for k in kids}
        assert len(kids) == 1 + len(IDS), f"children of swarm run (the world records): {names}"
        t0 = time.monotonic()
        run.popen.send_signal(sig)
        rc = run.wait(60)
        took = time.monotonic() - t0
        left = {k.pid: names.get(k.pid, "") for k in family if is_running(k)}
    assert rc == 130, run.describe()
    assert not left, f"left running after swarm run exited: {left}"
    summary = last_json_object(run.stdout())
    assert summary["completed"] is False and summary["ticks"] > 0
    mcap_summary = summary_of(out)
    assert mcap_summary is not None and mcap_summary.statistics.message_count > 0
    rec = Recording.open(out)
    assert not rec.truncated
    assert len(rec.world_states()) == summary["ticks"]
    figure(f"{signal_name(sig)} to swarm run", "exit s / rc", f"{took:.2f} / {rc}")


# ============================================================================= 6. slow agents, realtime


@pytest.mark.timeout(120)
def test_slow_agents_realtime_zero_order_hold_and_stale_hover(tmp_path: Path) -> None:
    """dt = 0.02 s, stale_after = 0.2 s. Agent 0 answers 0.05 s late (every answer misses its tick, but is
    fresh enough: zero-order hold, no hover); agent 1 answers 0.3 s late (every answer is older than
    stale_after when it lands: its drone hovers throughout); agent 2 is the control."""
    duration = 6.0
    ticks = round(duration / DT)
    late, stale, ref = 0, 1, 2
    delays = {late: 0.05, stale: 0.3}
    with by_hand(tmp_path, mode="realtime", duration=duration, delays=delays) as p:
        codes = p.ps.wait_all([p.world, p.recorder, *p.agents.values()], EXIT_TIMEOUT)
        logs = p.logs()
    assert codes == dict.fromkeys(codes, 0), f"{codes}\n{logs}"
    done = world_done(p.world)
    assert done["reason"] == "duration" and done["ticks"] == ticks
    late_ticks = {int(k): v for k, v in done["late_ticks"].items()}
    hover_ticks = {int(k): v for k, v in done["hover_ticks"].items()}
    # Missed deadlines: every tick of both slow agents (an answer takes >= 50 ms, a tick 20 ms).
    assert late_ticks[late] == ticks and late_ticks[stale] == ticks, late_ticks
    assert late_ticks[ref] < ticks / 2, late_ticks

    rec = Recording.open(p.out)
    assert not rec.truncated
    sc = scenario_from_toml(rec.scenario_toml)
    applied = applied_commands(rec, sc)
    metrics = compute(rec)
    assert {i: metrics.hover_ticks.get(i, 0) for i in IDS} == hover_ticks
    # 0.3 s > stale_after: every command is stale on arrival, the drone hovers every tick, never moves.
    assert hover_ticks[stale] == ticks
    states = rec.world_states()
    assert all(same_pose(poses(s)[stale], sc.drone(stale).pose) for s in states)

    # 0.05 s < stale_after: held (ZOH), hovering no more than the prompt agent does (machine stalls).
    # Counted from each drone's first flown command: before it, start-up order and import time decide.
    def hovers_after_first_command(drone: int) -> int:
        flags = [drone in s.extra.get("hover", []) for s in states]
        first = flags.index(False) if False in flags else len(flags)
        return sum(flags[first:])

    assert hovers_after_first_command(late) <= hovers_after_first_command(ref) + 0.05 * ticks, hover_ticks
    assert moved(poses(states[0])[late], poses(states[-1])[late]) > 1e-3
    # Nothing drifts: each tick flies the newest command the world had ...
    assert_latest_applied(rec, applied, (late, ref))
    held = Counter(t - used for t, used in applied[late].applied.items())
    assert max(held) * DT <= STALE_AFTER + 0.5, f"flew a command {max(held)} ticks old"
    # ... and the slow agents answer the newest detections, not a growing backlog of old ones.
    det_log = {}
    for msg in rec.messages(topics=[keys.detections(p.run, late)]):
        det_log[msg.decode().tick] = msg.log_time_ns
    a = applied[late]
    lags = sorted((lt - det_log[t]) / 1e9 for lt, t in zip(a.cmd_log, a.cmd_ticks, strict=True))
    assert lags[len(lags) // 2] < delays[late] + 0.1 and lags[-1] < 1.0, (
        f"answer lag p50 {lags[len(lags) // 2]:.3f} s, max {lags[-1]:.3f} s"
    )
    assert superseded(p.agents[late]) > 0 and superseded(p.agents[stale]) > 0
    assert len(a.cmd_ticks) < ticks * 0.6  # ~1 answer per 50 ms, not one per tick
    figure(
        "slow agent 0.05 s (dt 0.02, stale 0.2)",
        "late / hover ticks",
        f"{late_ticks[late]} / {hover_ticks[late]} of {ticks}",
    )
    figure(
        "slow agent 0.3 s (dt 0.02, stale 0.2)",
        "late / hover ticks",
        f"{late_ticks[stale]} / {hover_ticks[stale]} of {ticks}",
    )
    figure(
        "prompt agent (control)", "late / hover ticks", f"{late_ticks[ref]} / {hover_ticks[ref]} of {ticks}"
    )
    figure("slow agent 0.05 s", "answer lag p50 / max s", f"{lags[len(lags) // 2]:.3f} / {lags[-1]:.3f}")
    figure(
        "slow agent 0.05 s",
        "held command age p50 / max ticks",
        f"{sorted(held.elements())[len(applied[late].applied) // 2]} / {max(held)}",
    )


# ======================================================================= 7. realtime: the world stalls


@pytest.mark.timeout(120)
def test_a_stalled_world_is_told_from_a_slow_agent(tmp_path: Path) -> None:
    """The world frozen 0.5 s mid-run (SIGSTOP, then SIGCONT: a stall of the whole machine as the world
    sees it): every drone hovers for the stall, counted apart. Agent 1 answers 0.3 s late: its other
    hovers are its own (slow agent); the prompt agents have none of their own after their first command."""
    duration = 6.0
    ticks = round(duration / DT)
    slow, prompt = 1, (0, 2)
    with by_hand(tmp_path, mode="realtime", duration=duration, delays={slow: 0.3}) as p:
        p.monitor.wait_tick(100, 30, "tick 100 (2 s)", p.world)
        os.kill(p.world.pid, signal.SIGSTOP)
        try:
            time.sleep(0.5)
        finally:
            os.kill(p.world.pid, signal.SIGCONT)
        codes = p.ps.wait_all([p.world, p.recorder, *p.agents.values()], EXIT_TIMEOUT)
        logs = p.logs()
    assert codes == dict.fromkeys(codes, 0), f"{codes}\n{logs}"
    done = world_done(p.world)
    assert done["ticks"] == ticks
    rec = Recording.open(p.out)
    metrics = compute(rec)
    # the world's counts and the recording's (world/state "stalled") agree
    for name in ("hover_ticks", "stall_hover_ticks", "agent_hover_ticks"):
        counted = {int(k): v for k, v in done[name].items()}
        assert counted == {i: getattr(metrics, name).get(i, 0) for i in IDS}, name
    assert done["stalled_ticks"] == metrics.stalled_ticks >= 1
    stalled = [s.tick for s in rec.world_states() if s.extra.get("stalled")]
    assert len(stalled) == metrics.stalled_ticks and min(stalled) >= 100
    # the stall: every drone hovered for it, the prompt ones too
    assert all(metrics.stall_hover_ticks[i] >= 1 for i in IDS), metrics.stall_hover_ticks
    # the slow agent hovers every tick (its answers land 0.3 s > stale_after late): the others are its own
    assert metrics.hover_ticks[slow] == ticks
    assert metrics.agent_hover_ticks[slow] == ticks - metrics.stalled_ticks
    # the prompt agents: no hover of their own once flying (5 % allowed for a loaded machine's own stalls)
    states = rec.world_states()
    for i in prompt:
        flags = [i in s.extra.get("hover", []) and not s.extra.get("stalled") for s in states]
        flying = next(k for k, s in enumerate(states) if i not in s.extra.get("hover", []))
        assert sum(flags[flying:]) <= 0.05 * ticks, (i, metrics.agent_hover_ticks)
    figure(
        "world frozen 0.5 s (realtime, dt 0.02, stale 0.2)",
        "stalled ticks / stall hovers / slow-agent hovers",
        f"{metrics.stalled_ticks} / {sum(metrics.stall_hover_ticks.values())} / "
        f"{sum(metrics.agent_hover_ticks.values())} (agent 1 0.3 s late)",
    )
