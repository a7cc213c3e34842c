"""The mocap source against motioncapture's mock backend (static bodies): poses through the room transform,
a body missing from the frames, and a body that drops out of a (fake) stream keeping its ageing sample."""

from __future__ import annotations

import math
import time
from types import SimpleNamespace

import pytest
from helpers import wait_for

from swarm_runtime.hardware.base import HardwareError
from swarm_runtime.hardware.config import hardware_from_map
from swarm_runtime.hardware.conversions import RoomTransform, quaternion_yaw
from swarm_runtime.hardware.mocap import MocapSource
from swarm_runtime.hardware.registry import build_source
from swarm_runtime.scenario import scenario_from_map

S = math.sqrt(0.5)
# cf1 at (1, 2, 0.5) facing mocap +x; cf2 at (3, -1, 0) turned +90 deg about z (w, x, y, z = S, 0, 0, S)
MOCK = {"rigid_bodies": f"cf1(1,2,0.5,1,0,0,0);cf2(3,-1,0,{S},0,0,{S})", "frequency": "200"}


def _source(transform: RoomTransform | None = None, bodies=None) -> MocapSource:
    return MocapSource(bodies or {0: "cf1", 1: "cf2"}, "mock", MOCK, transform)


def test_mock_poses_in_the_room_frame() -> None:
    src = _source()
    src.start()
    try:
        got = wait_for(lambda: len(src.latest()) == 2 and src.latest(), 5.0, "both bodies")
        assert (got[0].x, got[0].y, got[0].z, got[0].theta) == pytest.approx((1.0, 2.0, 0.5, 0.0), abs=1e-6)
        assert (got[1].x, got[1].y, got[1].theta) == pytest.approx((3.0, -1.0, math.pi / 2), abs=1e-6)
        assert got[0].source == "mocap" and time.monotonic() - got[0].stamp < 1.0
        assert got[1].orientation == pytest.approx((S, 0.0, 0.0, S), abs=1e-6)
        assert set(src.bodies_seen()) == {"cf1", "cf2"} and src.frames > 0
        # samples are renewed frame by frame
        first = got[0].stamp
        wait_for(lambda: src.latest()[0].stamp > first, 2.0, "a newer frame")
    finally:
        src.close()


def test_mock_poses_through_a_room_transform() -> None:
    # the mocap frame turned +90 deg in the room, its origin at room (10, 0, 0.1)
    src = _source(RoomTransform(yaw=math.pi / 2, translation=(10.0, 0.0, 0.1)))
    src.start()
    try:
        got = wait_for(lambda: len(src.latest()) == 2 and src.latest(), 5.0, "both bodies")
        # mocap (1, 2) -> rotated (-2, 1) -> + (10, 0)
        assert (got[0].x, got[0].y, got[0].z) == pytest.approx((8.0, 1.0, 0.6), abs=1e-6)
        assert got[0].theta == pytest.approx(math.pi / 2, abs=1e-6)
        assert got[1].theta == pytest.approx(math.pi, abs=1e-6) or got[1].theta == pytest.approx(
            -math.pi, abs=1e-6
        )
        assert quaternion_yaw(*got[0].orientation) == pytest.approx(math.pi / 2, abs=1e-6)
    finally:
        src.close()


def test_a_body_missing_from_the_frames_is_absent_and_the_others_flow() -> None:
    src = _source(bodies={0: "cf1", 2: "cf9"})
    src.start()
    try:
        wait_for(lambda: src.frames >= 5, 5.0, "frames")
        assert set(src.latest()) == {0}  # cf9 never seen: drone 2 has no pose
        assert "cf9" not in src.bodies_seen() and "cf2" in src.bodies_seen()  # unmapped bodies are listed
    finally:
        src.close()


class _FakeMocap:
    """A mocap stream whose body 'b' drops out after 3 frames (what occlusion looks like)."""

    def __init__(self) -> None:
        self.n = 0

    def waitForNextFrame(self) -> None:  # noqa: N802 (libmotioncapture's name)
        time.sleep(0.01)
        self.n += 1

    @property
    def rigidBodies(self):  # noqa: N802
        rot = SimpleNamespace(w=1.0, x=0.0, y=0.0, z=0.0)
        bodies = {"a": SimpleNamespace(name="a", position=(0.0, 0.0, 1.0), rotation=rot)}
        if self.n <= 3:
            bodies["b"] = SimpleNamespace(name="b", position=(1.0, 1.0, 1.0), rotation=rot)
        return bodies


def test_an_occluded_body_keeps_its_last_sample_which_ages() -> None:
    fake = _FakeMocap()
    src = MocapSource({0: "a", 1: "b"}, "vicon", {}, connect=lambda system, options: fake)
    src.start()
    try:
        wait_for(lambda: fake.n > 10, 5.0, "frames")
        got = src.latest()
        assert set(got) == {0, 1}
        assert (got[1].x, got[1].y) == (1.0, 1.0)
        assert got[0].stamp - got[1].stamp > 0.05  # b's sample is from frame 3; a's is fresh
    finally:
        src.close()


def test_connect_failure_and_built_source() -> None:
    def refuse(system, options):
        raise RuntimeError("no route to host")

    with pytest.raises(HardwareError, match="no route to host"):
        MocapSource({0: "a"}, "vicon", {"hostname": "10.0.0.1"}, connect=refuse).start()
    hw = hardware_from_map(
        {
            "source": {"kind": "mocap", "system": "mock", "options": MOCK},
            "sink": {"kind": "crazyflie"},
            "mocap_to_room": {"yaw_deg": 180},
            "drones": [{"id": 4, "body": "cf2", "uri": "radio://0/80/2M/E7E7E7E7E7"}],
        },
        default_name="lab",
    )
    scenario = scenario_from_map({"name": "one", "drones": [{"id": 4, "pose": [0, 0, 0]}]})
    src = build_source(hw, scenario)
    assert isinstance(src, MocapSource)
    src.start()
    try:
        got = wait_for(lambda: src.latest().get(4), 5.0, "drone 4")
        assert (got.x, got.y) == pytest.approx((-3.0, 1.0), abs=1e-6)
        assert got.theta == pytest.approx(-math.pi / 2, abs=1e-6)
    finally:
        src.close()
