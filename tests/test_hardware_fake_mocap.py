"""The fake mocap stream (``[source] system = "fake"``): the datagram, the reader a MocapSource uses in
place of motioncapture, the fake vehicles' streamer of their TRUE poses, and the hardware file's checks."""

from __future__ import annotations

import math
import socket

import pytest
from helpers import wait_for
from test_fly import free_udp_port

from swarm_runtime.errors import ScenarioError
from swarm_runtime.hardware.config import hardware_from_map, load_hardware
from swarm_runtime.hardware.fake.mocap_stream import MocapStreamer
from swarm_runtime.hardware.fake.protocol import FakeVehicle
from swarm_runtime.hardware.fake_mocap import decode_frame, encode_frame
from swarm_runtime.hardware.mocap import MocapSource
from swarm_runtime.hardware.registry import build_source


def _fake_map(**options: str) -> dict:
    return {
        "name": "t",
        "source": {"kind": "mocap", "system": "fake", "options": options},
        "sink": {"kind": "mavlink"},
        "mavlink": {"forward_mocap": "odometry"},
        "drones": [{"id": 0, "body": "fake_1", "system_id": 1, "endpoint": "udpout:127.0.0.1:14600"}],
    }


def test_a_frame_round_trips_and_a_malformed_one_is_refused() -> None:
    bodies = decode_frame(encode_frame(1.5, {"a": (1.0, 2.0, 0.5, 1.0, 0.0, 0.0, 0.0)}))
    assert bodies["a"].position == (1.0, 2.0, 0.5) and bodies["a"].rotation.w == 1.0
    for bad in (
        b"not json",
        b'{"t": 1}',
        b'{"bodies": {"a": [1, 2]}}',
        b'{"bodies": {"a": [1,2,3,1,0,0,"x"]}}',
    ):
        with pytest.raises(ValueError):
            decode_frame(bad)


def test_the_mocap_source_reads_the_stream_in_the_room_frame_and_hands_each_frame_on() -> None:
    port = free_udp_port()
    hw = hardware_from_map(_fake_map(port=str(port)), "t")
    src = build_source(hw)
    assert isinstance(src, MocapSource)
    frames: list[dict] = []
    src.on_frame = frames.append
    src.start()
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
            yaw = math.pi / 2
            tx.sendto(b"garbage", ("127.0.0.1", port))  # dropped, the reader goes on
            send = encode_frame(0.0, {"fake_1": (2.0, 3.0, 1.0, math.cos(yaw / 2), 0, 0, math.sin(yaw / 2)),
                                      "other": (0, 0, 0, 1, 0, 0, 0)})  # fmt: skip
            got = wait_for(
                lambda: tx.sendto(send, ("127.0.0.1", port)) and src.latest().get(0), 5.0, "a pose"
            )
        assert (got.x, got.y, got.z, got.theta) == pytest.approx((2.0, 3.0, 1.0, yaw), abs=1e-9)
        assert got.source == "mocap" and set(src.bodies_seen()) == {"fake_1", "other"}
        assert frames and set(frames[0]) == {0}
    finally:
        src.close()


@pytest.mark.parametrize(
    ("options", "field"),
    [
        ({}, "source.options.port"),
        ({"port": "x"}, "source.options.port"),
        ({"port": "70000"}, "source.options.port"),
        ({"port": "14650", "host": "10.0.0.2"}, "source.options.host"),
        ({"port": "14650", "rate": "100"}, "source.options.rate"),
    ],
)
def test_a_bad_fake_mocap_option_is_named(options: dict, field: str) -> None:
    with pytest.raises(ScenarioError) as info:
        hardware_from_map(_fake_map(**options), "t")
    assert info.value.field == field


def test_the_rehearsal_file_flies_fakes_on_their_own_mocap_with_forwarding() -> None:
    hw = load_hardware("px4-mocap-fake")
    assert (hw.source.kind, hw.source.system, hw.sink.kind) == ("mocap", "fake", "mavlink")
    assert hw.mavlink.forward_mocap == "odometry" and hw.mavlink.autopilot == "px4"
    assert all(d.body for d in hw.drones) and all(
        d.endpoint.startswith("udpout:127.0.0.1:") for d in hw.drones
    )


def test_the_streamer_sends_the_true_pose_not_the_estimate() -> None:
    vehicle = FakeVehicle(
        1, f"udpin:127.0.0.1:{free_udp_port()}", (2.0, 3.0, 0.0), drone=0, estimator="vision"
    )
    vehicle.start()
    port = free_udp_port()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as rx:
        rx.bind(("127.0.0.1", port))
        rx.settimeout(5.0)
        streamer = MocapStreamer([vehicle], {0: "fake_1"}, port, rate=100.0)
        try:
            vehicle.model.estimator.bias = [0.5, 0.5, 0.0]  # its estimate is off; the stream must not be
            streamer.start()
            body = decode_frame(rx.recv(65536))["fake_1"]
            assert body.position == pytest.approx((2.0, 3.0, 0.0), abs=1e-9)
            assert vehicle.model.estimate()[0][:2] != pytest.approx([2.0, 3.0])
            wait_for(lambda: streamer.frames >= 20, 5.0, "20 frames")
        finally:
            streamer.stop()
            vehicle.stop()
