"""Tests of ``swarm replay``: real processes, real Zenoh on 127.0.0.1 (free ports), bounded waits.

One recording is made per module (``swarm run paper-validation --duration 2``); each test replays it
into a live recorder (and agents) and compares what arrived with what was recorded.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from helpers import clean_env, record_run

from swarm_runtime.bag import replay
from swarm_runtime.bag.recording import RecordedMessage, Recording
from swarm_runtime.bag.verify import verify_recording
from swarm_runtime.errors import RecordingError
from swarm_runtime.process import parse_status
from swarm_runtime.wire import keys, transport

PY = sys.executable
START_TIMEOUT = 30.0
#: ``--wait-timeout`` of the replays a recorder or agents attach to, s: how long they may take to start.
WAIT_SUBSCRIBERS = 30
DETECTIONS = "swarm/*/drone/*/detections"

pytestmark = pytest.mark.timeout(90)
#: Tests that start real processes (the module recording is made by `swarm run`).
slow = pytest.mark.slow


# ---------------------------------------------------------------------------------------------- helpers


class Procs:
    """Child processes of one test, each with stdout/stderr in files; all killed (by PID) at the end."""

    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        self.procs: dict[str, subprocess.Popen] = {}

    def start(self, name: str, *argv: str) -> subprocess.Popen:
        out = open(self.tmp / f"{name}.out", "wb")  # noqa: SIM115 - closed with the process
        err = open(self.tmp / f"{name}.err", "wb")  # noqa: SIM115
        proc = subprocess.Popen([PY, *argv], stdout=out, stderr=err, cwd=self.tmp, env=clean_env())
        out.close()
        err.close()
        self.procs[name] = proc
        return proc

    def stdout(self, name: str) -> str:
        return (self.tmp / f"{name}.out").read_text(errors="replace")

    def stderr(self, name: str) -> str:
        return (self.tmp / f"{name}.err").read_text(errors="replace")

    def statuses(self, name: str) -> list[dict]:
        return [s for s in map(parse_status, self.stdout(name).splitlines()) if s is not None]

    def wait(self, name: str, timeout: float = START_TIMEOUT) -> int:
        try:
            return self.procs[name].wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            pytest.fail(f"{name} did not exit within {timeout} s; stderr:\n{self.stderr(name)[-3000:]}")

    def wait_status(
        self, name: str, event: str, timeout: float = START_TIMEOUT, count: int = 1
    ) -> list[dict]:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            found = [s for s in self.statuses(name) if s.get("event") == event]
            if len(found) >= count:
                return found
            if self.procs[name].poll() is not None:
                break
            time.sleep(0.05)
        pytest.fail(
            f"{name}: no {count} x {event!r} status within {timeout} s; stderr:\n{self.stderr(name)[-3000:]}"
        )

    def kill_all(self) -> None:
        for proc in self.procs.values():
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + 5.0
        for proc in self.procs.values():
            try:
                proc.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=5.0)


@pytest.fixture
def procs(tmp_path: Path) -> Iterator[Procs]:
    p = Procs(tmp_path)
    try:
        yield p
    finally:
        p.kill_all()


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    tmp = tmp_path_factory.mktemp("rec")
    # 5 s of sim: at > 1,000 lockstep ticks/s a 2 s run spans < 0.1 s, too short to time a replay against.
    return record_run(tmp, "paper-validation", 5, "--json", timeout=60)


def _per_key(path: Path) -> dict[str, list[bytes]]:
    """Payloads per key in log-time order, liveliness channels left out."""
    out: dict[str, list[bytes]] = {}
    for msg in Recording.open(path).messages():
        if not replay.is_token_key(msg.topic):
            out.setdefault(msg.topic, []).append(msg.payload)
    return out


def _done(procs: Procs, name: str) -> dict:
    done = [s for s in procs.statuses(name) if s.get("event") == "done"]
    assert done, procs.stderr(name)
    return done[-1]


def _replay_into_recorder(procs: Procs, replay_argv: list[str], endpoint: str) -> Path:
    """Start a replay (router at ``endpoint``) and a recorder attached to it; both must exit 0."""
    out = procs.tmp / "replayed.mcap"
    # The recorder must be attached before the first message: wait for it as long as the re-drives do (the
    # 10 s default is short for a recorder's start on a loaded 2-core machine running the suite on 2 workers).
    procs.start("replay", *replay_argv, "--wait-timeout", str(WAIT_SUBSCRIBERS))
    procs.wait_status("replay", "listening")
    procs.start("recorder", "-m", "swarm_runtime.bag.recorder", "--connect", endpoint, "--out", str(out))
    assert procs.wait("replay") == 0, procs.stderr("replay")
    assert procs.wait("recorder") == 0, procs.stderr("recorder")
    return out


# ------------------------------------------------------------------------------------------ no network


@slow
def test_plan_selects_topics_and_skips_tokens(recording: Path) -> None:
    rec = Recording.open(recording)
    plan = replay.plan_replay(rec)
    run = rec.run_id
    assert plan.run == run
    assert plan.skipped_tokens and all(t.endswith("/alive") for t in plan.skipped_tokens)
    assert not any(t.endswith("/alive") for t in plan.topics)
    assert keys.config(run) in plan.topics and keys.world_state(run) in plan.topics
    assert plan.count == sum(rec.counts[t] for t in plan.topics)
    # The config served is the recorded one, byte for byte.
    (config_msg,) = list(rec.messages(topics=[keys.config(run)]))
    assert plan.config_payload == config_msg.payload
    assert plan.drones == (0, 1, 2)

    only = replay.plan_replay(rec, [DETECTIONS])
    assert only.topics == tuple(sorted(keys.detections(run, i) for i in (0, 1, 2)))
    assert only.detection_drones() == (0, 1, 2)
    two = replay.plan_replay(rec, ["*/drone/1/*", "*/world/state"])
    assert set(two.topics) == {keys.detections(run, 1), keys.cmd(run, 1), keys.world_state(run)}
    with pytest.raises(RecordingError, match="no key matches"):
        replay.plan_replay(rec, ["nothing/*"])


def test_pace_sleeps_to_absolute_deadlines() -> None:
    """Deadlines are start + offset / rate; a late put does not shift the later ones."""
    now = [100.0]
    sleeps: list[float] = []
    puts: list[tuple[float, int]] = []

    def sleep(s: float) -> None:
        sleeps.append(s)
        now[0] += s

    def put(msg: RecordedMessage) -> None:
        puts.append((now[0], msg.sequence))
        if msg.sequence == 1:
            now[0] += 0.5  # a put that blocks for 0.5 s

    base = 1_000_000_000_000
    msgs = [RecordedMessage("a", None, base + int(k * 0.2e9), 0, k, b"") for k in range(5)]
    stats = replay.ReplayStats()
    assert replay.pace(msgs, 2.0, put, stats, clock=lambda: now[0], sleep=sleep)
    # Offsets 0, 0.2, 0.4, 0.6, 0.8 s at rate 2: deadlines 100.0, 100.1, 100.2, 100.3, 100.4; message 1's
    # put ends at 100.6, so 2 and 3 go at once (late), 4 too.
    assert [t for t, _ in puts] == pytest.approx([100.0, 100.1, 100.6, 100.6, 100.6])
    assert sleeps == pytest.approx([0.1])
    assert stats.published == 5 and stats.passes == 1
    assert stats.span_ns == int(0.8e9)
    assert stats.behind_max_s == pytest.approx(0.4)

    # Fast rate, nothing late: each message exactly on its deadline.
    now[0], sleeps[:], puts[:] = 0.0, [], []
    msgs2 = [RecordedMessage("a", None, base + int(k * 0.2e9), 0, 0, b"") for k in range(4)]
    replay.pace(msgs2, 4.0, put, replay.ReplayStats(), clock=lambda: now[0], sleep=sleep)
    assert [t for t, _ in puts] == pytest.approx([0.0, 0.05, 0.1, 0.15])


def _bad(tmp_path: Path, *argv: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [PY, "-m", "swarm_runtime.cli", "replay", *argv],
        cwd=tmp_path,
        env=clean_env(),
        capture_output=True,
        text=True,
        timeout=30,
    )


@slow
def test_bad_input_exits_2(tmp_path: Path, recording: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from swarm_runtime.cli import main as cli_main

    ep = transport.free_tcp_endpoint()
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    text = tmp_path / "notes.mcap"
    text.write_text("not an mcap file\n")
    cases = [
        ([str(tmp_path / "missing.mcap"), "--listen", ep], "no such file"),
        ([str(empty), "--listen", ep], "empty"),
        ([str(text), "--listen", ep], "not an MCAP file"),
        ([str(recording)], "--connect"),  # neither endpoint
        ([str(recording), "--listen", ep, "--connect", ep], "--connect"),  # both
        ([str(recording), "--listen", ep, "--rate", "0"], "--rate"),
        ([str(recording), "--listen", ep, "--topics", "no/such/*"], "no key matches"),
    ]
    for argv, what in cases:  # in-process: each fails before any network
        capsys.readouterr()
        assert cli_main(["replay", *argv]) == 2, argv
        lines = capsys.readouterr().err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("swarm: "), (argv, lines)
        assert what in lines[0], (argv, lines[0])
    # One through a real process: one line, no traceback.
    proc = _bad(tmp_path, str(text), "--listen", ep)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [f"swarm: {text}: not an MCAP file (bad magic b'not an m')"]


@slow
def test_non_swarm_mcap_exits_2(tmp_path: Path) -> None:
    from mcap.writer import Writer

    path = tmp_path / "other.mcap"
    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start(profile="", library="test")
        ch = w.register_channel(topic="/camera", message_encoding="json", schema_id=0)
        w.add_message(channel_id=ch, log_time=1, data=b"{}", publish_time=1)
        w.finish()
    proc = _bad(tmp_path, str(path), "--listen", transport.free_tcp_endpoint())
    assert proc.returncode == 2
    assert proc.stderr.startswith("swarm: ") and "not a swarm recording" in proc.stderr
    assert "Traceback" not in proc.stderr


# ------------------------------------------------------------------------------------------ round trips


@slow
def test_round_trip_every_message_rate_10(procs: Procs, recording: Path) -> None:
    """`swarm replay --listen E --rate 10` into `swarm record --connect E`: every message, in order."""
    ep = transport.free_tcp_endpoint()
    out = _replay_into_recorder(
        procs, ["-m", "swarm_runtime.cli", "replay", str(recording), "--listen", ep, "--rate", "10"], ep
    )
    original, replayed = _per_key(recording), _per_key(out)
    assert replayed.keys() == original.keys()
    for key in original:
        assert replayed[key] == original[key], key
    # The recorder learnt the scenario from the replay's config queryable.
    assert Recording.open(out).scenario_toml == Recording.open(recording).scenario_toml

    done = _done(procs, "replay")
    span, publish = done["span_s"], done["publish_s"]
    assert done["published"] == sum(map(len, original.values())) and done["passes"] == 1
    # Absolute deadlines: never faster than span / rate; the lockstep recording's bursts (~20 us apart
    # at 1/10) cannot be kept by ~25-40 us puts, so allow it to be slower, up to 0.3 x the recording.
    assert span / 10 * 0.98 <= publish <= 0.3 * span + 0.2, done


@slow
def test_rate_one_is_timed_as_recorded(procs: Procs, recording: Path) -> None:
    ep = transport.free_tcp_endpoint()
    argv = [
        "-m",
        "swarm_runtime.bag.replay",
        str(recording),
        "--listen",
        ep,
        "--rate",
        "1",
        "--start-delay",
        "0.2",
    ]
    out = _replay_into_recorder(procs, argv, ep)
    original, replayed = _per_key(recording), _per_key(out)
    assert replayed == original
    done = _done(procs, "replay")
    span, publish = done["span_s"], done["publish_s"]
    assert span > 0.1
    assert span * 0.98 <= publish <= span + 0.3, done
    # The new recording's spacing follows the original's: compare the log-time span of its data.
    rec = Recording.open(out)
    times = [m.log_time_ns for m in rec.messages() if not replay.is_token_key(m.topic)]
    # (loose: the first sample's receipt may lag its publication by scheduling noise on a busy machine)
    assert span * 0.95 - 0.05 <= (times[-1] - times[0]) / 1e9 <= span + 0.35


def _redrive(procs: Procs, recording: Path, drones: tuple[int, ...], creds: Path | None = None) -> Path:
    """Replay only the detections of ``drones`` into live agents and a recorder; return the new recording."""
    ep = transport.free_tcp_endpoint()
    out = procs.tmp / "redriven.mcap"
    topics = [DETECTIONS] if drones == (0, 1, 2) else [f"swarm/*/drone/{i}/detections" for i in drones]
    argv = [
        "-m",
        "swarm_runtime.bag.replay",
        str(recording),
        "--listen",
        ep,
        # Agents answer the newest detections they hold (a slow agent never works through a backlog),
        # so re-driving goes in lockstep: each drone's next detections once it answered the last.
        "--rate",
        "1000",
        "--lockstep",
        "--topics",
        *topics,
    ]
    argv += [
        "--wait-agents",
        "--wait-recorder",
        "--wait-timeout",
        str(WAIT_SUBSCRIBERS),
        "--start-delay",
        "0.3",
        "--settle",
        "1.0",
    ]
    if creds is not None:
        argv += ["--credentials", str(creds / "run.json")]
    procs.start("replay", *argv)
    procs.wait_status("replay", "listening")
    rec_argv = ["-m", "swarm_runtime.bag.recorder", "--connect", ep, "--out", str(out)]
    procs.start("recorder", *rec_argv, *(["--credentials", str(creds / "recorder.json")] if creds else []))
    for i in drones:
        agent = ["-m", "drone_agent", "--id", str(i), "--connect", ep]
        procs.start(
            f"agent{i}", *agent, *(["--credentials", str(creds / f"drone-{i}.json")] if creds else [])
        )
    assert procs.wait("replay", 60) == 0, procs.stderr("replay")
    assert procs.wait("recorder") == 0, procs.stderr("recorder")
    for i in drones:
        assert procs.wait(f"agent{i}") == 0, procs.stderr(f"agent{i}")
    return out


def _assert_same_commands(recording: Path, out: Path, drones: tuple[int, ...]) -> None:
    orig, new = Recording.open(recording), Recording.open(out)
    run = orig.run_id
    assert keys.world_state(run) not in new.counts and keys.config(run) not in new.counts
    old_cmds, new_cmds = orig.commands(), new.commands()
    assert tuple(sorted(new_cmds)) == drones
    for drone in drones:
        recorded = dict(old_cmds[drone])
        answered = dict(new_cmds[drone])
        assert sorted(answered) == sorted(recorded), f"drone {drone}: ticks differ"
        for tick, cmd in recorded.items():
            for a, b in zip(answered[tick].u, cmd.u, strict=True):
                assert abs(a - b) <= 1e-9, (drone, tick, answered[tick].u, cmd.u)
    # ... and the re-driven recording verifies on its own.
    report = verify_recording(new, 1e-9)
    assert report.ok and report.compared == sum(len(old_cmds[i]) for i in drones)


@slow
def test_redrive_agents_with_replayed_detections(procs: Procs, recording: Path) -> None:
    """Only the detections are replayed; live agents answer them with the recorded commands, exactly."""
    out = _redrive(procs, recording, (0, 1, 2))
    _assert_same_commands(recording, out, (0, 1, 2))


@slow
def test_redrive_behind_access_control(
    procs: Procs, recording: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The replay as an access-controlled router (run credentials): one agent, its own credentials."""
    from swarm_runtime.cli import main as cli_main

    creds = procs.tmp / "creds"
    run = Recording.open(recording).run_id
    assert cli_main(["credentials", "paper-validation", "--run", run, "--out", str(creds)]) == 0
    out = _redrive(procs, recording, (0,), creds)
    _assert_same_commands(recording, out, (0,))


@slow
def test_loop_repeats_until_stopped(procs: Procs, recording: Path) -> None:
    ep = transport.free_tcp_endpoint()
    out = procs.tmp / "looped.mcap"
    argv = ["-m", "swarm_runtime.bag.replay", str(recording), "--listen", ep, "--rate", "1000", "--loop"]
    procs.start(
        "replay", *argv, "--start-delay", "0.2", "--wait-timeout", str(WAIT_SUBSCRIBERS),
        "--topics", "*/world/state", "*/config",
    )  # fmt: skip
    procs.wait_status("replay", "listening")
    procs.start("recorder", "-m", "swarm_runtime.bag.recorder", "--connect", ep, "--out", str(out))
    procs.wait_status("replay", "pass", count=3)
    procs.procs["replay"].send_signal(signal.SIGINT)
    assert procs.wait("replay") == 130, procs.stderr("replay")
    assert procs.wait("recorder") == 0, procs.stderr("recorder")
    done = _done(procs, "replay")
    assert done["interrupted"] and done["passes"] >= 3

    original, replayed = _per_key(recording), _per_key(out)
    assert set(replayed) == {k for k in original if k.endswith(("/world/state", "/config"))}
    for key, payloads in replayed.items():
        want = original[key]
        full, rest = divmod(len(payloads), len(want))
        assert full >= 3, key
        assert payloads == want * full + want[:rest], key
