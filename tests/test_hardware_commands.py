"""`hardware check` against fake vehicles (MAVLink) and the mock mocap, and `hardware fake` as a process of
its own with --only."""

from __future__ import annotations

import io
import math
import os
import signal
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from swarm_runtime.errors import ScenarioError
from swarm_runtime.hardware.commands import hardware_check
from swarm_runtime.hardware.fake import FakeVehicle
from swarm_runtime.process import parse_status
from swarm_runtime.scenario import scenario_from_map

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = scenario_from_map(
    {
        "name": "two",
        "drones": [{"id": 0, "pose": [1.0, 2.0, 0.0]}, {"id": 1, "pose": [3.0, 2.0, math.pi / 2]}],
    }
)


def _ports(n: int) -> list[int]:
    socks = []
    for _ in range(n):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        socks.append(s)
    ports = [s.getsockname()[1] for s in socks]
    for s in socks:
        s.close()
    return ports


def _mavlink_file(tmp_path: Path, ports: list[int]) -> Path:
    path = tmp_path / "fake.toml"
    path.write_text(
        '[source]\nkind = "mavlink"\n[sink]\nkind = "mavlink"\n'
        + "".join(
            f'[[drones]]\nid = {i}\nsystem_id = {i + 1}\nendpoint = "udpout:127.0.0.1:{p}"\n'
            for i, p in enumerate(ports)
        )
    )
    return path


def _fakes(ports: list[int], which: list[int]) -> list[FakeVehicle]:
    fakes = []
    for i in which:
        fake = FakeVehicle(i + 1, f"udpin:127.0.0.1:{ports[i]}", SCENARIO.drone(i).pose, drone=i)
        fake.start()
        fakes.append(fake)
    return fakes


def test_check_sees_every_fake_vehicle(tmp_path: Path) -> None:
    ports = _ports(2)
    fakes = _fakes(ports, [0, 1])
    try:
        out = io.StringIO()
        assert hardware_check(str(_mavlink_file(tmp_path, ports)), SCENARIO, timeout=5.0, out=out) == 0
    finally:
        for f in fakes:
            f.stop()
    text = out.getvalue()
    assert "every drone is there" in text
    assert "drone 0: sysid 1" in text and "mode AUTO.LOITER, disarmed" in text
    rows = [line.split() for line in text.splitlines() if line.strip().startswith(("0 ", "1 "))]
    assert [r[0] for r in rows] == ["0", "1"]
    assert [float(v) for v in rows[1][1:4]] == pytest.approx([3.0, 2.0, 90.0], abs=0.1)
    assert rows[0][6:8] == ["up", "in"]


def test_check_fails_naming_the_missing_vehicle(tmp_path: Path) -> None:
    ports = _ports(2)
    fakes = _fakes(ports, [0])
    try:
        out = io.StringIO()
        assert hardware_check(str(_mavlink_file(tmp_path, ports)), SCENARIO, timeout=1.5, out=out) == 1
    finally:
        for f in fakes:
            f.stop()
    text = out.getvalue()
    assert "not ready: drone(s) 1" in text and "never heard" in text and "<- no pose" in text


def test_check_mock_mocap_with_a_mavlink_sink(tmp_path: Path) -> None:
    (port,) = _ports(1)
    path = tmp_path / "mocap.toml"
    path.write_text(
        '[source]\nkind = "mocap"\nsystem = "mock"\n'
        'options = { rigid_bodies = "uav1(1,2,0.5,1,0,0,0);other(0,0,0,1,0,0,0)", frequency = "100" }\n'
        '[sink]\nkind = "mavlink"\n'
        f'[[drones]]\nid = 0\nbody = "uav1"\nsystem_id = 1\nendpoint = "udpout:127.0.0.1:{port}"\n'
    )
    one = scenario_from_map({"name": "one", "drones": [{"id": 0, "pose": [1.0, 2.0, 0.0]}]})
    out = io.StringIO()
    assert hardware_check(str(path), one, timeout=1.5, out=out) == 1  # no vehicle answers yet
    assert "link down" in out.getvalue()
    fakes = _fakes([port], [0])
    try:
        out = io.StringIO()
        assert hardware_check(str(path), one, timeout=5.0, out=out) == 0
    finally:
        for f in fakes:
            f.stop()
    text = out.getvalue()
    assert "body uav1" in text and "drone 0" in text and "body other" in text and "(not mapped)" in text


def test_check_bad_file_or_mapping_raises(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text('[source]\nkind = "mavlink"\n[sink]\nkind = "teleport"\n')
    with pytest.raises(ScenarioError) as info:
        hardware_check(str(bad))
    assert info.value.field == "sink.kind"
    with pytest.raises(ScenarioError) as info:
        hardware_check(str(_mavlink_file(tmp_path, _ports(1))), SCENARIO)
    assert info.value.field == "drones"


def test_hardware_fake_process_with_only(tmp_path: Path) -> None:
    ports = _ports(2)
    hw = _mavlink_file(tmp_path, ports)
    scenario = tmp_path / "two.toml"
    scenario.write_text(
        "[[drones]]\nid = 0\npose = [1.0, 2.0, 0.0]\n[[drones]]\nid = 1\npose = [3.0, 2.0, 1.5]\n"
    )
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "swarm_runtime.hardware.fake",
            str(scenario),
            "--hardware",
            str(hw),
            "--only",
            "1",
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )
    try:
        ready = parse_status(proc.stdout.readline())
        assert ready["vehicles"] == [{"drone": 1, "endpoint": f"udpin:127.0.0.1:{ports[1]}"}]
        out = io.StringIO()
        assert hardware_check(str(hw), None, timeout=1.5, out=out) == 1  # drone 0 has no fake
        assert "not ready: drone(s) 0" in out.getvalue()
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=10)
        assert proc.returncode == 0, stderr
        final = parse_status(stdout.strip().splitlines()[-1])
        assert [v["drone"] for v in final["vehicles"]] == [1] and final["vehicles"][0]["setpoints"] == 0
        assert "fake vehicle: drone 1, sysid 2" in stderr
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=5)


def test_hardware_fake_refuses_a_scenario_it_does_not_map(tmp_path: Path) -> None:
    hw = _mavlink_file(tmp_path, _ports(1))
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "swarm_runtime.hardware.fake",
            "paper-validation",
            "--hardware",
            str(hw),
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=30,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )
    assert proc.returncode == 2 and "drones" in proc.stderr
