"""``swarm fly`` of PX4 on motion capture, rehearsed against the fakes (issue 20: "px4-mocap flies the fakes
with motion capture forwarded into the estimator"). The fake vehicles (vision estimator) also play the mocap
system (``[source] system = "fake"``: their TRUE poses at 100 Hz on a loopback port); the world reads that
stream as a lab's mocap and forwards each fresh pose into each vehicle's estimator (``forward_mocap``).

With forwarding the vehicles arm, take off, fly the run and land; with ``forward_mocap = "off"`` (the same
mocap, the same vehicles) they refuse to arm, since their local position is never valid: the forwarding is
what makes them fly. Real processes on loopback, free ports, bounded waits, everything stopped by PID.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from pathlib import Path

import pytest
from helpers import CLI, ProcessSet
from test_fly import SUPERVISOR, Flight, assert_down, free_udp_port, phases

from swarm_runtime.bag.recording import Recording
from swarm_runtime.wire import messages

pytestmark = pytest.mark.slow

SCENARIO = "paper-validation"
RUN_S = 10.0


def mocap_hardware_file(path: Path, forward: str) -> Path:
    """px4-mocap-fake on free loopback ports, ``forward_mocap = forward``."""
    lines = [
        f'[source]\nkind = "mocap"\nsystem = "fake"\noptions = {{ port = "{free_udp_port()}" }}\n',
        '[sink]\nkind = "mavlink"\n',
        f'[mavlink]\nautopilot = "px4"\nforward_mocap = "{forward}"\n',
        "[supervisor]",
        *(f"{k} = {v}" for k, v in SUPERVISOR.items()),
    ]
    for i in (0, 1, 2):
        lines.append(f'\n[[drones]]\nid = {i}\nbody = "fake_{i + 1}"\nsystem_id = {i + 1}\n'
                     f'endpoint = "udpout:127.0.0.1:{free_udp_port()}"')  # fmt: skip
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


@contextlib.contextmanager
def flight(tmp: Path, forward: str) -> Iterator[Flight]:
    hw = mocap_hardware_file(tmp / "hw.toml", forward)
    out = tmp / "fly.mcap"
    with ProcessSet(tmp / "logs") as ps:
        fakes = ps.spawn("fakes", [*CLI, "hardware", "fake", SCENARIO, "--hardware", str(hw)])
        fakes.wait_event("fake_ready", 30.0)
        argv = [*CLI, "fly", SCENARIO, "--hardware", str(hw), "--duration", str(RUN_S), "--out", str(out)]
        yield Flight(ps, ps.spawn("fly", argv, cwd=tmp), [fakes], out)


def mocap_status(f: Flight) -> dict:
    finals = [e for e in f.fakes[0].status_events() if e.get("event") == "fake_status" and e.get("final")]
    return finals[-1]["mocap"]


@pytest.mark.timeout(150)
def test_px4_on_forwarded_mocap_flies_the_fakes(tmp_path: Path) -> None:
    with flight(tmp_path, "odometry") as f:
        rc = f.finish()
    assert rc == 0, f.fly.describe()
    events, states = f.recording()
    assert phases(events) == ["preflight", "takeoff", "run", "land", "done"], events
    report = messages.decode_pose_report(next(Recording.open(f.out).messages(kinds=["world_poses"])).payload)
    assert report.source == "mocap"  # the world flew on the fakes' mocap stream, not on their estimates
    run = [st for st in states if st.extra.get("phase") == "run"]
    x0 = [dict((int(r[0]), r[1]) for r in st.poses)[0] for st in run]
    assert x0[-1] - x0[0] > 0.4, (x0[0], x0[-1])  # towards its goal at (8, 3), at up to 0.1 m/s for 10 s
    for i in (0, 1, 2):
        s = f.status[i]
        assert s["commands"].get("400") == 1 and s["failsafes"] == 0, s  # armed once, no failsafe
        assert "Arming denied: local position invalid" not in s["texts"], s
        assert_down(f.status, i)
        # each fresh mocap frame forwarded as it arrives (100 Hz), not once a world tick (50 Hz)
        assert s["vision"].get("fused", 0) > 1.2 * len(states), (s["vision"], len(states))
        # flown on the forwarded poses: the estimate ends where the vehicle truly is
        assert abs(s["estimate"][0] - s["pose"][0]) < 0.05 and abs(s["estimate"][1] - s["pose"][1]) < 0.05, s
    assert f.status[0]["moved"] > 0.4 and f.status[1]["moved"] < 0.05 and f.status[2]["moved"] < 0.05
    assert mocap_status(f)["frames"] > 0 and mocap_status(f)["send_errors"] == 0


@pytest.mark.timeout(150)
def test_without_forwarding_the_same_fakes_refuse_to_arm(tmp_path: Path) -> None:
    with flight(tmp_path, "off") as f:
        rc = f.finish()
    assert rc != 0, f.fly.describe()
    events, _ = f.recording()
    assert "run" not in phases(events), events
    assert "refused command 400" in f.fly.stderr()
    report = messages.decode_pose_report(next(Recording.open(f.out).messages(kinds=["world_poses"])).payload)
    assert report.source == "mocap" and report.poses  # the world saw the poses; the vehicles never got them
    denied = 0
    for i in (0, 1, 2):
        s = f.status[i]
        assert s["vision"] == {} and not s["armed"] and s["moved"] == 0.0 and s["z"] == 0.0, s
        denied += "Arming denied: local position invalid" in s["texts"]
    assert denied >= 1  # the first refusal stops the flight: the others may never be asked
