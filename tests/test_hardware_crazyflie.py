"""The Crazyflie sink against a fake of cflib's ``Crazyflie`` object, through cflib's real SyncCrazyflie:
the exact calls, their units and their signs. No radio is touched (no drivers are initialised)."""

from __future__ import annotations

import math
import sys
import time
from unittest import mock

import pytest

from swarm_runtime.hardware.base import HardwareError, PoseSample
from swarm_runtime.hardware.crazyflie import CrazyflieSink


class _Caller:
    """cflib.utils.callbacks.Caller's shape: add / remove / call."""

    def __init__(self) -> None:
        self.callbacks = []

    def add_callback(self, cb) -> None:
        if cb not in self.callbacks:
            self.callbacks.append(cb)

    def remove_callback(self, cb) -> None:
        self.callbacks.remove(cb)

    def call(self, *args) -> None:
        for cb in list(self.callbacks):
            cb(*args)


class FakeCrazyflie:
    """What SyncCrazyflie and the sink use of cflib's Crazyflie; every command part is a Mock."""

    def __init__(self, fail: str | None = None) -> None:
        self.fail = fail
        for name in (
            "connected",
            "connection_failed",
            "disconnected",
            "fully_connected",
            "connection_lost",
            "packet_received",
        ):
            setattr(self, name, _Caller())
        self.commander = mock.Mock()
        self.high_level_commander = mock.Mock()
        self.supervisor = mock.Mock()
        self.extpos = mock.Mock()
        self.param = mock.Mock()
        self.opened: list[str] = []
        self.closed = 0

    def open_link(self, uri: str) -> None:
        self.opened.append(uri)
        if self.fail:
            self.connection_failed.call(uri, self.fail)
        else:
            self.connected.call(uri)

    def close_link(self) -> None:
        self.closed += 1
        self.disconnected.call(self.opened[-1])


def _sink(n: int = 2, **kwargs):
    fakes: list[FakeCrazyflie] = []

    def factory():
        fakes.append(FakeCrazyflie())
        return fakes[-1]

    uris = {i: f"radio://0/80/2M/E7E7E7E70{i}" for i in range(n)}
    sink = CrazyflieSink(uris, cf_factory=factory, **kwargs)
    sink.start()
    return sink, fakes


def test_links_open_through_sync_crazyflie_and_the_estimator_is_set() -> None:
    sink, fakes = _sink()
    try:
        assert [f.opened for f in fakes] == [["radio://0/80/2M/E7E7E7E700"], ["radio://0/80/2M/E7E7E7E701"]]
        for f in fakes:
            f.param.set_value.assert_called_once_with("stabilizer.estimator", "2")
        assert sink.links_up() == {0: True, 1: True}
    finally:
        sink.close()
    assert sink.links_up() == {0: False, 1: False}  # closed: the disconnected callbacks mark them down
    assert all(f.closed == 1 for f in fakes)


def test_a_link_that_fails_to_open_names_the_drone_and_closes_the_others() -> None:
    made = []

    def factory():
        made.append(FakeCrazyflie(fail="Too many packets lost" if len(made) == 1 else None))
        return made[-1]

    sink = CrazyflieSink({0: "radio://0/80/2M/A", 1: "radio://0/80/2M/B"}, cf_factory=factory)
    with pytest.raises(HardwareError, match="drone 1.*radio://0/80/2M/B.*Too many packets lost"):
        sink.start()
    assert made[0].closed == 1 and sink.links_up() == {0: False, 1: False}


def test_link_state_follows_packets_and_loss() -> None:
    sink, fakes = _sink(link_timeout=0.2)
    try:
        time.sleep(0.3)
        assert sink.links_up() == {0: False, 1: False}  # no packet within 0.2 s
        fakes[0].packet_received.call(None)
        assert sink.links_up() == {0: True, 1: False}
        fakes[0].connection_lost.call("radio://0/80/2M/E7E7E7E700", "lost")
        assert sink.links_up()[0] is False
    finally:
        sink.close()


def test_takeoff_velocity_units_and_signs_land_estop() -> None:
    sink, fakes = _sink(extpos=True)
    cf0, cf1 = fakes
    try:
        sink.arm_and_takeoff([0, 1], 0.8, 0.3)
        for f in fakes:
            assert f.param.set_value.call_args_list[1:] == [
                mock.call("kalman.resetEstimation", "1"),
                mock.call("kalman.resetEstimation", "0"),
            ]
            f.supervisor.send_arming_request.assert_called_once_with(True)
            f.high_level_commander.takeoff.assert_called_once_with(0.8, 0.3)
        sink.hover(0)  # the high-level takeoff is climbing: nothing streamed over it
        cf0.commander.send_hover_setpoint.assert_not_called()
        time.sleep(0.35)
        sink.hover(0)
        cf0.commander.send_hover_setpoint.assert_called_once_with(0.0, 0.0, 0.0, 0.8)
        # body x forward / y left / omega CCW rad/s -> hover vx, vy (m/s), yawrate deg/s CCW, absolute height
        sink.send_velocity(1, 0.3, -0.2, math.pi / 6)
        vx, vy, yawrate, z = cf1.commander.send_hover_setpoint.call_args.args
        assert (vx, vy, z) == (0.3, -0.2, 0.8) and yawrate == pytest.approx(30.0)
        sink.send_velocity(1, 0.0, 0.0, -0.5)
        assert cf1.commander.send_hover_setpoint.call_args.args[2] == pytest.approx(-math.degrees(0.5))
        # land: hand back to the high-level commander first, then land from the measured height
        sink.forward_poses({0: PoseSample(0, 1.0, 2.0, 0.0, 0.6, time.monotonic(), "mocap")})
        manager = mock.Mock()
        manager.attach_mock(cf0.commander.send_notify_setpoint_stop, "stop")
        manager.attach_mock(cf0.high_level_commander.land, "land")
        sink.land(0)
        assert manager.mock_calls == [mock.call.stop(), mock.call.land(0.0, pytest.approx(2.0))]
        n = cf0.commander.send_hover_setpoint.call_count
        sink.send_velocity(0, 0.5, 0.0, 0.0)
        sink.hover(0)
        assert cf0.commander.send_hover_setpoint.call_count == n  # landing: nothing more streamed
        sink.estop(1)
        cf1.supervisor.send_emergency_stop.assert_called_once_with()
        cf0.supervisor.send_emergency_stop.assert_not_called()
    finally:
        sink.close()


def test_an_estop_during_the_takeoff_is_not_overtaken_by_the_arming() -> None:
    import threading

    sink, (cf0, cf1) = _sink()
    try:
        takeoff = threading.Thread(target=sink.arm_and_takeoff, args=([0, 1], 0.8, 2.0))
        takeoff.start()
        time.sleep(0.05)  # inside the estimator reset
        sink.estop(0)
        takeoff.join(timeout=5)
        cf0.supervisor.send_emergency_stop.assert_called_once_with()
        cf0.supervisor.send_arming_request.assert_not_called()
        cf0.high_level_commander.takeoff.assert_not_called()
        cf1.high_level_commander.takeoff.assert_called_once_with(0.8, 2.0)
    finally:
        sink.close()


def test_forward_poses_sends_each_fresh_mocap_pose_once() -> None:
    sink, (cf0, cf1) = _sink()
    try:
        now = time.monotonic()
        s = math.sqrt(0.5)
        pose = PoseSample(0, 1.0, 2.0, math.pi / 2, 0.5, now, "mocap", (s, 0.0, 0.0, s))
        sink.forward_poses({0: pose, 1: PoseSample(1, 3.0, 4.0, 0.0, 0.7, now, "mocap")})
        # room frame; cflib's order: x, y, z, qx, qy, qz, qw
        cf0.extpos.send_extpose.assert_called_once_with(1.0, 2.0, 0.5, 0.0, 0.0, s, s)
        cf1.extpos.send_extpos.assert_called_once_with(3.0, 4.0, 0.7)  # no orientation measured
        sink.forward_poses({0: pose})  # the same (ageing) sample is not sent again
        assert cf0.extpos.send_extpose.call_count == 1
        sink.forward_poses({0: PoseSample(0, 1.1, 2.0, 0.0, 0.5, now + 0.01, "mocap", (1.0, 0.0, 0.0, 0.0))})
        assert cf0.extpos.send_extpose.call_count == 2
    finally:
        sink.close()


def test_without_extpos_nothing_is_forwarded_nor_the_estimator_touched() -> None:
    sink, (cf0, _) = _sink(extpos=False)
    try:
        sink.forward_poses({0: PoseSample(0, 1.0, 2.0, 0.0, 0.5, time.monotonic(), "mocap")})
        cf0.extpos.send_extpose.assert_not_called()
        cf0.extpos.send_extpos.assert_not_called()
        cf0.param.set_value.assert_not_called()
    finally:
        sink.close()


def test_without_cflib_start_says_how_to_install_it(monkeypatch: pytest.MonkeyPatch) -> None:
    for name in [m for m in list(sys.modules) if m == "cflib" or m.startswith("cflib.")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "cflib", None)  # import cflib -> ImportError
    sink = CrazyflieSink({0: "radio://0/80/2M/E7E7E7E7E7"}, cf_factory=FakeCrazyflie)
    with pytest.raises(HardwareError, match=r"pip install 'swarm-runtime\[crazyflie\]'"):
        sink.start()


def test_cflib_yaw_sign_is_what_the_sink_assumes() -> None:
    """The installed cflib: a left (counter-clockwise) turn is a positive yaw rate, sent unchanged on a
    current firmware (and negated for the legacy decoder, which negates it back)."""
    import struct

    from cflib.crazyflie.commander import TYPE_HOVER, TYPE_HOVER_LEGACY, Commander
    from cflib.positioning.motion_commander import MotionCommander

    for protocol, kind, sign in ((9, TYPE_HOVER, 1.0), (8, TYPE_HOVER_LEGACY, -1.0)):
        cf = mock.Mock()
        cf.platform.get_protocol_version.return_value = protocol
        Commander(cf).send_hover_setpoint(0.1, 0.2, 30.0, 0.5)
        packet = cf.send_packet.call_args.args[0]
        assert struct.unpack("<Bffff", packet.data) == pytest.approx((kind, 0.1, 0.2, sign * 30.0, 0.5))
    mc = MotionCommander(mock.Mock())
    with mock.patch.object(mc, "_set_vel_setpoint") as set_vel:
        mc.start_turn_left(20.0)
    set_vel.assert_called_once_with(0.0, 0.0, 0.0, 20.0)
