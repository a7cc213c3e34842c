"""Tests of ``swarm verify``: the recorded commands are what the controllers compute from the detections."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest
from helpers import clean_env, record_run

from swarm_runtime.bag.recording import RecordedMessage, Recording, RecordingWriter
from swarm_runtime.bag.verify import verify_recording
from swarm_runtime.cli import main as cli_main
from swarm_runtime.wire import keys, messages

PY = sys.executable
ALTERED_DRONE, ALTERED_TICK = 1, 37

pytestmark = [pytest.mark.timeout(90), pytest.mark.slow]  # the module recording is made by `swarm run`


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    tmp = tmp_path_factory.mktemp("rec")
    return record_run(tmp, "paper-validation", 2, "--json", timeout=60)


def _rewrite(
    src: Path, dst: Path, edit: Callable[[RecordedMessage], bytes | None], *, scenario: bool = True
) -> Path:
    """Copy a recording message by message; ``edit`` returns the payload to write (None: drop it)."""
    rec = Recording.open(src)
    with RecordingWriter(dst, scenario_toml=rec.scenario_toml if scenario else None) as w:
        for msg in rec.messages():
            payload = edit(msg)
            if payload is not None:
                w.write(msg.topic, payload, log_time_ns=msg.log_time_ns, publish_time_ns=msg.publish_time_ns)
    return dst


def _is(msg: RecordedMessage, kind: str, drone: int, tick: int) -> bool:
    if msg.kind != kind:
        return False
    _, _, d = keys.parse(msg.topic)
    return d == drone and msg.decode().tick == tick


def _altered(recording: Path, tmp_path: Path, delta: float = 1e-3) -> Path:
    def edit(msg: RecordedMessage) -> bytes:
        if _is(msg, "cmd", ALTERED_DRONE, ALTERED_TICK):
            cmd = messages.decode_cmd(msg.payload)
            u = (cmd.u[0] + delta, cmd.u[1], cmd.u[2])
            return messages.encode_cmd(dataclasses.replace(cmd, u=u))
        return msg.payload

    return _rewrite(recording, tmp_path / "altered.mcap", edit)


def _run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    capsys.readouterr()
    rc = cli_main(["verify", *argv])
    out = capsys.readouterr()
    return rc, out.out, out.err


# ---------------------------------------------------------------------------------------------- tests


def test_fresh_recording_verifies(recording: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc, out, err = _run(capsys, str(recording))
    assert rc == 0, out + err
    assert "OK" in out and "300 ticks" in out

    rc, out, _ = _run(capsys, str(recording), "--json")
    assert rc == 0
    report = json.loads(out)
    assert report["ok"] is True and report["compared"] == 300 and report["missing_cmds"] == 0
    assert [d["drone"] for d in report["drones"]] == [0, 1, 2]
    assert all(d["compared"] == 100 and d["max_du"] <= 1e-9 for d in report["drones"])


def test_verify_recording_is_exact(recording: Path) -> None:
    report = verify_recording(Recording.open(recording), tolerance=0.0)
    assert report.ok, report.failure_reason()
    assert report.compared == 300
    for d in report.drones.values():
        assert d.detections == d.compared == 100
        assert d.max_du == 0.0 and d.max_du_des == 0.0  # same controller, same warm starts: bit for bit
        assert d.status_mismatches == 0 and d.missing_cmds == [] and d.extra_cmds == []


def test_one_altered_u_fails_naming_tick_and_drone(
    recording: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    altered = _altered(recording, tmp_path)
    rc, out, err = _run(capsys, str(altered))
    assert rc == 1
    assert f"drone {ALTERED_DRONE} differs first at tick {ALTERED_TICK}" in err
    assert err.startswith("swarm: ") and len(err.strip().splitlines()) == 1

    rc, out, _ = _run(capsys, str(altered), "--json")
    assert rc == 1
    report = json.loads(out)
    assert report["ok"] is False
    first = report["first_mismatch"]
    assert (first["tick"], first["drone"]) == (ALTERED_TICK, ALTERED_DRONE)
    assert first["du"] == pytest.approx(1e-3, rel=1e-6)
    by_drone = {d["drone"]: d for d in report["drones"]}
    assert by_drone[ALTERED_DRONE]["mismatches"] == 1  # the re-run's warm start is its own: one tick only
    assert by_drone[ALTERED_DRONE]["first_bad_tick"] == ALTERED_TICK
    assert all(by_drone[i]["ok"] for i in by_drone if i != ALTERED_DRONE)

    # A tolerance above the change lets it pass.
    assert _run(capsys, str(altered), "--tolerance", "1e-2")[0] == 0


def test_missing_and_extra_cmds_are_reported(recording: Path, tmp_path: Path) -> None:
    def edit(msg: RecordedMessage) -> bytes | None:
        if _is(msg, "cmd", 2, 50):
            return None  # the command of drone 2 at tick 50 never reached the recorder
        if _is(msg, "detections", 0, 99):
            return None  # and drone 0's last detections were lost
        return msg.payload

    path = _rewrite(recording, tmp_path / "gaps.mcap", edit)
    report = verify_recording(Recording.open(path), 1e-6)
    assert report.drones[2].missing_cmds == [50]
    assert report.drones[0].extra_cmds == [99]
    assert report.missing_cmds == 1
    assert report.ok  # gaps are reported, not differences
    rc = cli_main(["verify", str(path)])
    assert rc == 0


def test_bad_input_exits_2(tmp_path: Path, recording: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from mcap.writer import Writer

    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    text = tmp_path / "notes.mcap"
    text.write_text("hello\n")
    other = tmp_path / "other.mcap"
    with open(other, "wb") as fh:
        w = Writer(fh)
        w.start(profile="", library="test")
        ch = w.register_channel(topic="/camera", message_encoding="json", schema_id=0)
        w.add_message(channel_id=ch, log_time=1, data=b"{}", publish_time=1)
        w.finish()
    no_scenario = _rewrite(
        recording,
        tmp_path / "no-scenario.mcap",
        lambda m: None if m.kind == "config" else m.payload,
        scenario=False,
    )
    cases = [
        ([str(tmp_path / "missing.mcap")], "no such file"),
        ([str(empty)], "empty file"),
        ([str(text)], "not an MCAP file"),
        ([str(other)], "not a swarm recording"),
        ([str(no_scenario)], "holds no scenario"),
        ([str(recording), "--tolerance", "-1"], "--tolerance"),
    ]
    for argv, what in cases:
        rc, out, err = _run(capsys, *argv)
        assert rc == 2, (argv, err)
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("swarm: ") and what in lines[0], (argv, lines)
        assert out == ""

    # Through the installed entry point too: exit 2, one line, no traceback.
    proc = subprocess.run(
        [PY, "-m", "swarm_runtime.cli", "verify", str(other)],
        capture_output=True,
        text=True,
        timeout=30,
        env=clean_env(),
    )
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1 and proc.stderr.startswith("swarm: ")
    assert "Traceback" not in proc.stderr
