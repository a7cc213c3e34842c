"""Tests of swarm_runtime.bag.recording: the MCAP layout, reading back, truncation, recovery, SIGKILL."""

from __future__ import annotations

import json
import math
import os
import random
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

from swarm_runtime.bag.recording import Recording, RecordingWriter, RecoverReport, recover
from swarm_runtime.errors import RecordingError
from swarm_runtime.wire import keys, messages

REPO = Path(__file__).resolve().parents[1]
RUN = "t1"
DRONES = (0, 1, 2)
TICKS = 200
BASE_NS = 1_700_000_000_000_000_000
SCENARIO = 'name = "unit"\ndt = 0.02\nduration = 4.0\nseed = 0\nmode = "lockstep"\n'
KIND_TITLES = {kind: schema["title"] for kind, schema in messages.SCHEMAS.items()}


# ---------------------------------------------------------------------------------------------- fixtures


def _detections(tick: int, drone: int) -> messages.Detections:
    others = tuple((j, 1.0 + 0.01 * tick, 0.1 * j - 0.05 * drone) for j in DRONES if j != drone)
    return messages.Detections(tick, tick * 0.02, (drone + 0.001 * tick, 2.0, 0.01 * tick), others)


def _command(tick: int, drone: int) -> messages.Command:
    qp = messages.QpReport(
        status=messages.QP_STATUSES[tick % 4],
        solve_us=10.0 + tick % 13,
        used=tuple(j for j in DRONES if j != drone),
        h=tuple((j, 0.1 * tick, 0.2, 0.3 + j) for j in DRONES if j != drone),
    )
    return messages.Command(tick, tick * 0.02, (0.05, -0.01 * drone, 0.1), (0.1, 0.0, 0.0), qp)


def _world_state(tick: int) -> messages.WorldState:
    poses = tuple((i, i + 0.001 * tick, 2.0, 0.01 * tick) for i in DRONES)
    return messages.WorldState(tick, tick * 0.02, poses, ((0, 1), (1, 2), (2, 0)))


def _samples() -> list[tuple[str, bytes, int, int | None]]:
    """``(key, payload, log_time_ns, publish_time_ns)`` of a small synthetic run, in log-time order."""
    out: list[tuple[str, bytes, int, int | None]] = []
    t = BASE_NS
    out.append((keys.config(RUN), messages.encode_config({"name": "unit", "dt": 0.02}), t, None))
    out.append((keys.world_alive(RUN), b"", t + 1, None))
    out.append((f"swarm/{RUN}/unknown/thing", b"\x01\x02", t + 2, None))
    for tick in range(TICKS):
        t = BASE_NS + 1_000_000 * (tick + 1)
        out.append((keys.world_state(RUN), messages.encode_world_state(_world_state(tick)), t, None))
        for d in DRONES:
            out.append(
                (keys.detections(RUN, d), messages.encode_detections(_detections(tick, d)), t + 10 + d, t)
            )
        for d in DRONES:
            out.append((keys.cmd(RUN, d), messages.encode_cmd(_command(tick, d)), t + 100 + d, t + 50 + d))
    return out


def _write(path: Path, samples, *, chunk_size: int = 4096, stats: bool = True) -> RecordingWriter:
    with RecordingWriter(path, chunk_size=chunk_size, flush_every=100) as w:
        w.set_scenario(SCENARIO)  # early: the metadata record lands before the data
        for key, payload, log_ns, pub_ns in samples:
            w.write(key, payload, log_time_ns=log_ns, publish_time_ns=pub_ns)
        if stats:
            w.add_metadata("recorder", {"received": str(w.total), "dropped": 0})
    return w


@pytest.fixture(scope="module")
def samples():
    return _samples()


@pytest.fixture(scope="module")
def recorded(tmp_path_factory, samples) -> Path:
    path = tmp_path_factory.mktemp("rec") / "run.mcap"
    w = _write(path, samples)
    assert w.closed and w.total == len(samples)
    return path


def _cut(src: Path, dst: Path, fraction: float) -> Path:
    data = src.read_bytes()
    dst.write_bytes(data[: int(len(data) * fraction)])
    return dst


def _read_all(path: Path):
    """Everything make_reader (not our reader) sees: header, summary, metadata, attachments, messages."""
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        header = reader.get_header()
        summary = reader.get_summary()
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        attachments = {a.name: a for a in reader.iter_attachments()}
        msgs = list(reader.iter_messages(log_time_order=True))
    return header, summary, metadata, attachments, msgs


# ---------------------------------------------------------------------------------------------- layout


def test_layout_as_read_by_plain_mcap(recorded, samples):
    header, summary, metadata, attachments, msgs = _read_all(recorded)
    assert header.profile == "swarm"
    assert header.library.startswith("swarm_runtime ")

    by_topic = {ch.topic: ch for ch in summary.channels.values()}
    assert set(by_topic) == {key for key, *_ in samples}
    for topic, ch in by_topic.items():
        assert ch.message_encoding == "msgpack"
        kind = keys.message_kind(topic)
        if kind is None:
            assert ch.schema_id == 0, topic
            continue
        schema = summary.schemas[ch.schema_id]
        assert schema.name == KIND_TITLES[kind]
        assert schema.encoding == "jsonschema"
        assert json.loads(schema.data) == messages.SCHEMAS[kind]
    # one schema per kind, shared by its channels
    assert len(summary.schemas) == 4
    assert len({by_topic[keys.cmd(RUN, d)].schema_id for d in DRONES}) == 1

    assert metadata["scenario"] == {"toml": SCENARIO}
    assert metadata["recorder"] == {"received": str(len(samples)), "dropped": "0"}
    att = attachments["scenario.toml"]
    assert att.media_type == "application/toml"
    assert att.data.decode() == SCENARIO

    stats = summary.statistics
    assert stats.message_count == len(samples)
    assert stats.message_start_time == samples[0][2]
    assert stats.message_end_time == samples[-1][2]
    assert len(summary.chunk_indexes) > 5  # small chunks: many of them

    assert len(msgs) == len(samples)
    seq: dict[str, int] = {}
    for (_, channel, msg), (key, payload, log_ns, pub_ns) in zip(msgs, samples, strict=True):
        assert channel.topic == key
        assert msg.data == payload
        assert msg.log_time == log_ns
        assert msg.publish_time == (log_ns if pub_ns is None else pub_ns)
        assert msg.sequence == seq.get(key, 0)  # per channel, from 0
        seq[key] = msg.sequence + 1
    assert seq[keys.cmd(RUN, 1)] == TICKS


def test_writer_counts_and_lifecycle(tmp_path, samples):
    path = tmp_path / "sub" / "dir" / "w.mcap"  # parents are created
    w = RecordingWriter(path, scenario_toml=SCENARIO)
    for key, payload, log_ns, pub_ns in samples[:50]:
        w.write(key, payload, log_time_ns=log_ns, publish_time_ns=pub_ns)
    assert w.total == 50
    assert sum(w.counts.values()) == 50
    assert w.counts[keys.world_state(RUN)] == sum(1 for k, *_ in samples[:50] if k == keys.world_state(RUN))
    with pytest.raises(RecordingError, match="already set"):
        w.set_scenario("name = 'again'\n")
    with pytest.raises(RecordingError, match="reserved"):
        w.add_metadata("scenario", {"toml": "x"})
    with pytest.raises(RecordingError, match="negative"):
        w.write(keys.cmd(RUN, 0), b"", log_time_ns=-1)
    w.write(keys.cmd(RUN, 0), bytearray(b"\x80"), log_time_ns=BASE_NS + 10**12)  # bytes-like accepted
    w.close()
    w.close()  # idempotent
    with pytest.raises(RecordingError, match="closed"):
        w.write(keys.cmd(RUN, 0), b"", log_time_ns=1)
    with pytest.raises(RecordingError, match="closed"):
        w.set_scenario(SCENARIO)
    with pytest.raises(RecordingError):
        RecordingWriter(tmp_path / "x.mcap", chunk_size=0)
    rec = Recording.open(path)
    assert rec.scenario_toml == SCENARIO and rec.total == 51 and not rec.truncated


def test_scenario_set_late_and_closed_on_exception(tmp_path, samples):
    path = tmp_path / "late.mcap"
    with pytest.raises(RuntimeError), RecordingWriter(path) as w:
        for key, payload, log_ns, pub_ns in samples[:30]:
            w.write(key, payload, log_time_ns=log_ns, publish_time_ns=pub_ns)
        w.set_scenario(SCENARIO)  # any time before close
        raise RuntimeError("boom")
    assert w.closed
    _, summary, metadata, attachments, msgs = _read_all(path)  # finished despite the exception
    assert len(msgs) == 30 and metadata["scenario"]["toml"] == SCENARIO and "scenario.toml" in attachments


# ---------------------------------------------------------------------------------------------- reading


def test_recording_round_trip(recorded, samples):
    rec = Recording.open(recorded)
    assert not rec.truncated
    assert rec.path == recorded
    assert rec.scenario_toml == SCENARIO
    assert rec.metadata["scenario"] == {"toml": SCENARIO}
    assert rec.metadata["recorder"]["dropped"] == "0"
    assert rec.attachments["scenario.toml"] == SCENARIO.encode()
    assert rec.run_id == RUN
    assert rec.start_ns == samples[0][2] and rec.end_ns == samples[-1][2]
    assert rec.total == len(samples)

    channels = {c.topic: c for c in rec.channels}
    cmd0 = channels[keys.cmd(RUN, 0)]
    assert tuple(cmd0) == (keys.cmd(RUN, 0), "msgpack", "swarm.Command", "jsonschema", TICKS)
    assert channels[keys.world_alive(RUN)][2:4] == ("", "")

    got = list(rec.messages())
    assert [(m.topic, m.payload, m.log_time_ns) for m in got] == [(k, p, t) for k, p, t, _ in samples]
    assert all(
        m.publish_time_ns == (t if p is None else p) for m, (_, _, t, p) in zip(got, samples, strict=True)
    )
    assert [m.log_time_ns for m in got] == sorted(m.log_time_ns for m in got)
    assert got[0].kind == "config" and got[1].kind is None

    only = list(rec.messages(topics=[keys.cmd(RUN, 2)]))
    assert len(only) == TICKS and [m.sequence for m in only] == list(range(TICKS))
    assert {m.topic for m in rec.messages(kinds=["detections"])} == {keys.detections(RUN, d) for d in DRONES}
    assert list(rec.messages(topics=["no/such/topic"])) == []
    t_lo, t_hi = BASE_NS + 1_000_000 * 11, BASE_NS + 1_000_000 * 21
    window = list(rec.messages(kinds=["world_state"], starting_at=t_lo, ending_before=t_hi))
    assert [m.decode().tick for m in window] == list(range(10, 20))

    dets = rec.detections()
    assert sorted(dets) == list(DRONES)
    assert [tick for tick, _ in dets[1]] == list(range(TICKS))
    assert dets[1][7][1] == messages.decode_detections(messages.encode_detections(_detections(7, 1)))
    cmds = rec.commands()
    assert cmds[2][33][1] == messages.decode_cmd(messages.encode_cmd(_command(33, 2)))
    states = rec.world_states()
    assert [s.tick for s in states] == list(range(TICKS))
    assert states[5].poses == _world_state(5).poses
    assert rec.config() == {"name": "unit", "dt": 0.02}
    assert rec.decode_errors == 0


def test_undecodable_payloads_are_skipped_and_counted(tmp_path, samples):
    bad = [
        (keys.cmd(RUN, 0), b"\xc1garbage", BASE_NS + 10**10, None),
        (keys.cmd(RUN, 0), messages.encode_config({"tick": 1}), BASE_NS + 10**10 + 1, None),  # missing fields
        (keys.world_state(RUN), b"", BASE_NS + 10**10 + 2, None),
    ]
    path = tmp_path / "bad.mcap"
    _write(path, samples + bad)
    rec = Recording.open(path)
    assert len(rec.commands()[0]) == TICKS
    assert rec.decode_errors == 2
    assert len(rec.world_states()) == TICKS
    assert rec.decode_errors == 3
    rec.commands()  # cached: not counted twice
    assert rec.decode_errors == 3
    assert keys.cmd(RUN, 0) in rec.decode_error_reasons


# ---------------------------------------------------------------------------------------------- truncation


def test_truncated_file_reads_a_prefix(recorded, tmp_path, samples):
    cut = _cut(recorded, tmp_path / "cut.mcap", 0.6)
    with pytest.raises(Exception):  # noqa: B017 - plain mcap cannot read it: that is the point
        _read_all(cut)
    rec = Recording.open(cut)
    assert rec.truncated
    assert rec.scenario_toml == SCENARIO  # written before the data
    assert "recorder" not in rec.metadata  # written at close, after the cut
    got = list(rec.messages())
    assert 0.3 * len(samples) < len(got) < len(samples)
    assert [(m.topic, m.payload, m.log_time_ns) for m in got] == [
        (k, p, t) for k, p, t, _ in samples[: len(got)]
    ]
    assert rec.total == len(got) and rec.run_id == RUN
    assert rec.end_ns == got[-1].log_time_ns
    assert len(rec.world_states()) == sum(1 for m in got if m.kind == "world_state")


def test_recover_truncated(recorded, tmp_path, samples):
    cut = _cut(recorded, tmp_path / "cut.mcap", 0.6)
    n_prefix = Recording.open(cut).total
    out = tmp_path / "fixed.mcap"
    report = recover(cut, out)
    assert isinstance(report, RecoverReport)
    assert report.truncated and report.lost_bytes > 0 and report.lossy
    assert report.messages_kept == n_prefix
    assert report.chunks_kept > 1
    assert report.metadata_kept == 1 and report.attachments_kept == 1  # the scenario; not the close stats
    assert report.schemas_kept == 4 and report.channels_kept == len({k for k, *_ in samples})

    header, summary, metadata, attachments, msgs = _read_all(out)  # a finished, indexed file
    assert header.profile == "swarm"
    assert summary is not None and summary.statistics.message_count == n_prefix
    assert len(summary.chunk_indexes) >= 1
    assert metadata == {"scenario": {"toml": SCENARIO}}
    assert attachments["scenario.toml"].data == SCENARIO.encode()
    assert attachments["scenario.toml"].media_type == "application/toml"
    assert len(msgs) == n_prefix
    for (schema, channel, msg), (key, payload, log_ns, pub_ns) in zip(msgs, samples, strict=False):
        assert (channel.topic, msg.data, msg.log_time) == (key, payload, log_ns)
        assert msg.publish_time == (log_ns if pub_ns is None else pub_ns)
        kind = keys.message_kind(key)
        assert (schema.name if schema else None) == (KIND_TITLES[kind] if kind else None)
    rec = Recording.open(out)
    assert not rec.truncated and rec.scenario_toml == SCENARIO


def test_recover_complete_file_is_lossless(recorded, tmp_path, samples):
    out = tmp_path / "copy.mcap"
    report = recover(recorded, out)
    assert not report.truncated and report.lost_bytes == 0 and not report.lossy
    assert report.messages_kept == len(samples) and report.metadata_kept == 2
    a, b = Recording.open(recorded), Recording.open(out)
    assert a.channels == b.channels and a.metadata == b.metadata and a.attachments == b.attachments
    assert list(a.messages()) == list(b.messages())


def test_recover_in_place(recorded, tmp_path):
    cut = _cut(recorded, tmp_path / "cut.mcap", 0.5)
    n = Recording.open(cut).total
    report = recover(cut, cut)
    assert report.messages_kept == n
    rec = Recording.open(cut)
    assert not rec.truncated and rec.total == n


@pytest.mark.parametrize("fraction", [0.02, 0.1, 0.35, 0.75, 0.95, 0.999])
def test_any_cut_is_readable_and_recoverable(recorded, tmp_path, samples, fraction):
    cut = _cut(recorded, tmp_path / "cut.mcap", fraction)
    report = recover(cut, tmp_path / "fixed.mcap")
    assert report.truncated
    _, summary, _, _, msgs = _read_all(tmp_path / "fixed.mcap")
    assert len(msgs) == report.messages_kept
    rec = Recording.open(cut)  # the swarm profile is recognised even before the first chunk
    assert rec.truncated and rec.total == report.messages_kept
    assert [m.payload for m in rec.messages()] == [p for _, p, *_ in samples[: rec.total]]


def test_cut_in_summary_loses_no_data(recorded, tmp_path, samples):
    cut = recorded.read_bytes()[:-40]  # footer and magic gone, data section whole
    (tmp_path / "c.mcap").write_bytes(cut)
    report = recover(tmp_path / "c.mcap", tmp_path / "f.mcap")
    assert report.truncated and report.lost_bytes == 0 and not report.lossy
    assert report.messages_kept == len(samples) and report.metadata_kept == 2


# ---------------------------------------------------------------------------------------------- SIGKILL

_CHILD = textwrap.dedent(
    """
    import math, sys, time
    from swarm_runtime.wire import keys, messages
    from swarm_runtime.bag.recording import RecordingWriter

    payloads = [
        messages.encode_cmd(messages.Command(i, i * 0.02, (math.sin(i), math.cos(i), 0.001 * i), (0.1, 0.0, 0.0),
                            messages.QpReport("optimal", 10.0 + i % 17, (1, 2), ((1, 0.01 * i, 0.2, 0.3),))))
        for i in range(997)
    ]
    topics = [keys.cmd("kill", d) for d in range(4)] + [keys.world_state("kill")]
    with RecordingWriter(sys.argv[1], scenario_toml="name = 'kill'\\n", chunk_size=64 * 1024,
                         flush_every=1000) as w:
        t0 = time.time_ns()
        for i in range(100_000):
            w.write(topics[i % 5], payloads[i % 997], log_time_ns=t0 + i)
            if (i + 1) % 1000 == 0:  # the write above flushed: these messages are on disk
                print(i + 1, flush=True)
                time.sleep(0.005)
    print("done", flush=True)
    """
)


def test_sigkill_mid_run_loses_at_most_the_open_chunk(tmp_path):
    path = tmp_path / "killed.mcap"
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    child = subprocess.Popen(
        [sys.executable, "-c", _CHILD, str(path)], stdout=subprocess.PIPE, text=True, cwd=REPO, env=env
    )
    try:
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline and child.poll() is None:
            if path.exists() and path.stat().st_size > 1_500_000:  # roughly a third of the full run
                break
            time.sleep(0.001)
        assert child.poll() is None, "the writer finished (or died) before it could be killed"
        os.kill(child.pid, signal.SIGKILL)
        out, _ = child.communicate(timeout=10)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
    assert child.returncode == -signal.SIGKILL
    progress = [int(line) for line in out.split() if line.isdigit()]
    assert "done" not in out and progress, out
    flushed = progress[-1]  # at least this many were written and flushed; at most 1000 more were written
    assert 1000 <= flushed < 100_000

    rec = Recording.open(path)
    assert rec.truncated and rec.scenario_toml == "name = 'kill'\n"
    report = recover(path, tmp_path / "recovered.mcap")
    assert report.truncated
    assert flushed <= report.messages_kept <= flushed + 1000  # all but the open chunk survive
    assert report.messages_kept == rec.total
    assert report.metadata_kept == 1 and report.attachments_kept == 1

    _, summary, metadata, attachments, msgs = _read_all(tmp_path / "recovered.mcap")
    assert len(msgs) == report.messages_kept
    assert metadata["scenario"]["toml"] == "name = 'kill'\n" and "scenario.toml" in attachments
    seqs: dict[str, list[int]] = {}
    for _, channel, msg in msgs:
        seqs.setdefault(channel.topic, []).append(msg.sequence)
    for topic, seq in seqs.items():  # only the tail is lost: no gaps
        assert seq == list(range(len(seq))), topic


# ---------------------------------------------------------------------------------------------- bad inputs


def test_missing_file(tmp_path):
    with pytest.raises(RecordingError, match="no such file"):
        Recording.open(tmp_path / "nope.mcap")
    with pytest.raises(RecordingError, match="no such file"):
        recover(tmp_path / "nope.mcap", tmp_path / "out.mcap")
    with pytest.raises(RecordingError, match="not a regular file"):
        Recording.open(tmp_path)


def test_empty_file(tmp_path):
    (tmp_path / "empty.mcap").write_bytes(b"")
    with pytest.raises(RecordingError, match="empty file"):
        Recording.open(tmp_path / "empty.mcap")
    with pytest.raises(RecordingError, match="empty file"):
        recover(tmp_path / "empty.mcap", tmp_path / "out.mcap")
    assert not (tmp_path / "out.mcap").exists()


def test_random_bytes(tmp_path):
    (tmp_path / "junk.mcap").write_bytes(random.Random(0).randbytes(5000))
    with pytest.raises(RecordingError, match="not an MCAP file"):
        Recording.open(tmp_path / "junk.mcap")
    with pytest.raises(RecordingError, match="not an MCAP file"):
        recover(tmp_path / "junk.mcap", tmp_path / "out.mcap")
    (tmp_path / "short.mcap").write_bytes(b"\x89MC")
    with pytest.raises(RecordingError, match="not an MCAP file"):
        Recording.open(tmp_path / "short.mcap")


def test_magic_then_garbage_is_not_a_swarm_recording(tmp_path):
    good = b"\x89MCAP0\r\n"
    (tmp_path / "g.mcap").write_bytes(good + random.Random(1).randbytes(3000))
    with pytest.raises(RecordingError, match="not a swarm recording"):
        Recording.open(tmp_path / "g.mcap")
    report = recover(tmp_path / "g.mcap", tmp_path / "out.mcap")
    assert report.truncated and report.messages_kept == 0


def test_unrelated_mcap_is_rejected(tmp_path):
    path = tmp_path / "other.mcap"
    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start(profile="", library="other")
        sid = w.register_schema("Foo", "jsonschema", b"{}")
        cid = w.register_channel("/camera/image", "json", sid)
        for i in range(10):
            w.add_message(cid, log_time=i, data=b"{}", publish_time=i)
        w.add_metadata("info", {"a": "b"})
        w.finish()
    with pytest.raises(RecordingError, match=r"not a swarm recording.*/camera/image"):
        Recording.open(path)
    report = recover(path, tmp_path / "copy.mcap")  # recovery itself is generic
    assert not report.truncated and report.messages_kept == 10


def test_swarm_topics_without_scenario_are_accepted(tmp_path):
    path = tmp_path / "plain.mcap"
    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start(profile="", library="other")
        cid = w.register_channel(keys.world_state("x"), "msgpack", 0)
        w.add_message(cid, log_time=5, data=messages.encode_world_state(_world_state(0)), publish_time=5)
        w.finish()
    rec = Recording.open(path)
    assert rec.scenario_toml is None and rec.run_id == "x" and len(rec.world_states()) == 1
    assert math.isclose(rec.world_states()[0].poses[1][1], 1.0)
