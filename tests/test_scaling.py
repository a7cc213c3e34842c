"""Big-simulation features end to end: grouped agents (several drones a process, each with its own
session) and the world's own recording, with real processes over Zenoh on loopback and recordings read
back. Short runs: these check behaviour, the benchmarks measure speed."""

from __future__ import annotations

import os
import secrets
import signal
from pathlib import Path

import pytest
from helpers import CLI, ProcessSet, free_endpoint, last_json_object, per_tick_counts, wait_for

from swarm_runtime.bag.recording import Recording, recover
from swarm_runtime.scenario import load_scenario, with_overrides
from swarm_runtime.wire import keys, messages

pytestmark = pytest.mark.slow

RUN_TIMEOUT = 150.0
PART_TIMEOUT = 90.0
#: ring-12 for 3 s: 150 ticks of twelve drones, some relaxed QPs (a warm start that must match).
RING_DURATION = 3.0


def _run(tmp: Path, name: str, *args: str) -> tuple[dict, Recording, str]:
    out = tmp / f"{name}.mcap"
    with ProcessSet(tmp / f"{name}-logs") as ps:
        proc = ps.spawn(name, [*CLI, "run", *args, "--json", "--out", str(out)])
        rc = proc.wait(RUN_TIMEOUT)
        log = proc.describe()
    assert rc == 0, log
    return last_json_object(proc.stdout()), Recording.open(out), log


def _generic_counts(rec: Recording) -> dict[str, int]:
    return {t.replace(rec.run_id, "<run>"): n for t, n in rec.counts.items() if not t.endswith("/alive")}


def _assert_lossless(rec: Recording, ticks: int, ids: tuple[int, ...]) -> None:
    assert not rec.truncated and rec.decode_errors == 0
    assert [s.tick for s in rec.world_states()] == list(range(ticks))
    for kind in ("detections", "cmd"):
        counts = per_tick_counts(rec, kind)
        assert sorted(counts) == sorted(ids), kind
        for drone, per_tick in counts.items():
            assert per_tick == {k: 1 for k in range(ticks)}, f"drone {drone} {kind}: not one per tick"


@pytest.mark.timeout(400)
def test_grouped_agents_equal_one_process_per_drone_and_in_world_equals_process_recording(
    tmp_path: Path,
) -> None:
    """ring-12 with 4 drones a process and the world recording, against one process per drone and a
    separate recorder: both lossless, the same detections (bit for bit) and commands tick for tick, the
    same messages per channel."""
    sc = with_overrides(load_scenario("ring-12"), duration=RING_DURATION)
    ticks, ids = sc.ticks, sc.drone_ids
    dur = str(RING_DURATION)
    g_sum, grouped, g_log = _run(
        tmp_path, "grouped", "ring-12", "--duration", dur, "--drones-per-process", "4"
    )
    s_sum, single, _ = _run(tmp_path, "single", "ring-12", "--duration", dur, "--recorder", "process")
    assert g_sum["completed"] and s_sum["completed"]
    _assert_lossless(grouped, ticks, ids)
    _assert_lossless(single, ticks, ids)
    assert grouped.metadata["recorder"]["by"] == "world"
    assert single.metadata["recorder"]["by"] == "swarm record"
    assert _generic_counts(grouped) == _generic_counts(single)
    for kind in ("detections", "cmd"):
        a = {(keys.parse(m.topic)[2], m.decode().tick): m for m in grouped.messages(kinds=[kind])}
        b = {(keys.parse(m.topic)[2], m.decode().tick): m for m in single.messages(kinds=[kind])}
        assert a.keys() == b.keys()
        if kind == "detections":
            differ = [k for k in a if a[k].payload != b[k].payload]
        else:
            da, db = (
                {k: (c := m.decode()).u + c.u_des + (c.qp.status,) for k, m in x.items()} for x in (a, b)
            )
            differ = [k for k in da if da[k] != db[k]]
        assert not differ, f"{kind}: {len(differ)} (drone, tick) differ, first {sorted(differ)[:3]}\n{g_log}"
    # The world's own recording stamps what it publishes at the put and what it receives at receipt.
    for m in grouped.messages(kinds=["cmd"]):
        assert m.log_time_ns > 0 and m.publish_time_ns > 0
        break


def _world_ticks(world) -> int:
    ticks = [e["tick"] for e in world.status_events() if e.get("event") == "tick"]
    return max(ticks, default=-1)


@pytest.mark.timeout(300)
def test_killing_one_group_process_hovers_exactly_its_drones(tmp_path: Path) -> None:
    """ring-12 lockstep, three agent processes of four drones; SIGKILL the middle one mid-run: the run
    goes on to the end, drones 4-7 hover from then on and the others never do."""
    sc = load_scenario("ring-12")
    endpoint, run = free_endpoint(), f"group-{secrets.token_hex(3)}"
    out = tmp_path / "group-kill.mcap"
    victim = list(range(4, 8))
    with ProcessSet(tmp_path / "logs") as ps:
        world = ps.spawn(
            "world",
            [*CLI, "world", "ring-12", "--listen", endpoint, "--run", run, "--record", str(out)]
            + ["--duration", "20"],
        )
        groups = {
            lo: ps.spawn(f"agents-{lo}", [*CLI, "agent", "--ids", f"{lo}-{lo + 3}", "--connect", endpoint])
            for lo in (0, 4, 8)
        }
        world.wait_event("started", PART_TIMEOUT)
        wait_for(lambda: _world_ticks(world) >= 100, 60, "100 ticks")
        os.kill(groups[4].pid, signal.SIGKILL)
        assert groups[4].wait(10) == -signal.SIGKILL
        rc = world.wait(RUN_TIMEOUT)
        codes = {name: p.wait(PART_TIMEOUT) for name, p in (("agents-0", groups[0]), ("agents-8", groups[8]))}
        logs = "\n\n".join(p.describe() for p in (world, *groups.values()))
    assert rc == 0 and codes == {"agents-0": 0, "agents-8": 0}, logs
    done = next(e for e in world.status_events() if e.get("event") == "done")
    assert done["reason"] == "duration" and done["ticks"] == with_overrides(sc, duration=20).ticks
    rec = Recording.open(out)
    assert not rec.truncated
    hovers = [(s.tick, sorted(s.extra.get("hover", []))) for s in rec.world_states()]
    first = next(k for k, h in hovers if h)
    assert first >= 100, f"a drone hovered before the kill (tick {first})"
    # At the tick of the kill some of the group may have answered already; from the next one on,
    # exactly the group's drones hover, and nobody else ever does.
    assert all(h == victim for k, h in hovers if k > first), f"after the kill: {hovers[first : first + 5]}"
    assert all(set(h) <= set(victim) for _, h in hovers)
    # The survivors answered every tick; the victims none after they were killed.
    cmds = per_tick_counts(rec, "cmd")
    for i in sc.drone_ids:
        n = sum(cmds.get(i, {}).values())
        if i in victim:
            assert n <= first + 1
        else:
            assert n == done["ticks"], f"drone {i} answered {n} of {done['ticks']} ticks"


@pytest.mark.timeout(300)
def test_killed_world_with_record_leaves_a_readable_recoverable_file(tmp_path: Path) -> None:
    sc = load_scenario("paper-validation")
    endpoint, run = free_endpoint(), f"wkill-{secrets.token_hex(3)}"
    out = tmp_path / "world-kill.mcap"
    with ProcessSet(tmp_path / "logs") as ps:
        world = ps.spawn(
            "world",
            [*CLI, "world", "paper-validation", "--listen", endpoint, "--run", run, "--record", str(out)]
            + ["--duration", "120"],
        )
        agents = [
            ps.spawn(f"agent-{i}", [*CLI, "agent", "--id", str(i), "--connect", endpoint])
            for i in sc.drone_ids
        ]
        world.wait_event("started", PART_TIMEOUT)
        # Past the first writer-thread flush (1 s): some chunks are complete on disk.
        wait_for(lambda: _world_ticks(world) >= 300 and out.stat().st_size > 16384, 60, "300 ticks on disk")
        os.kill(world.pid, signal.SIGKILL)
        assert world.wait(10) == -signal.SIGKILL
        codes = [a.wait(PART_TIMEOUT) for a in agents]
    assert codes == [0] * len(agents), "agents leave by themselves once the world is gone"
    rec = Recording.open(out)
    assert rec.truncated and rec.total > 0
    states = [s.tick for s in rec.world_states()]
    assert states and states == list(range(len(states)))
    assert rec.scenario_toml is not None
    fixed = tmp_path / "recovered.mcap"
    report = recover(out, fixed)
    again = Recording.open(fixed)
    assert not again.truncated and again.total == rec.total == report.messages_kept
    # Every tick the file holds, it holds whole (one detections per drone, in order).
    dets = per_tick_counts(again, "detections")
    last = states[-1]
    for i in sc.drone_ids:
        assert all(dets[i][k] == 1 for k in range(last)), f"drone {i}"
    assert isinstance(again.world_states()[0], messages.WorldState)
