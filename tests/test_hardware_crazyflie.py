"""The Crazyflie sink against a fake of cflib's ``Crazyflie`` object, through cflib's real SyncCrazyflie:
the exact calls, their units and their signs. No radio is touched (no drivers are initialised)."""

from __future__ import annotations

import math
import sys
import time
from unittest import mock

import pytest
from fake_crazyflie import FakeCrazyflie

from swarm_runtime.hardware.base import HardwareError, PoseSample
from swarm_runtime.hardware.crazyflie import CrazyflieSink

__all__ = ["FakeCrazyflie"]  # test_plant flies the sink over the same fake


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


# ------------------------------------------------------------------------------------------------------
# What each drone reports (a status log block through cflib's real Log / LogConfig), what left for it,
# and the links opened in parallel.

from fake_crazyflie import ARMED, FLYING, LOCKED, READY, TUMBLED, FakeRadio  # noqa: E402

from swarm_runtime.hardware.base import BatteryLimit  # noqa: E402


def _wait(predicate, timeout: float = 2.0, step: float = 0.01) -> float:
    """Seconds until ``predicate()`` held (AssertionError after ``timeout``)."""
    t0 = time.monotonic()
    while not predicate():
        if time.monotonic() - t0 > timeout:
            raise AssertionError(f"not within {timeout} s")
        time.sleep(step)
    return time.monotonic() - t0


def test_the_status_block_is_cflibs_log_config_and_decodes() -> None:
    sink, fakes = _sink(link_timeout=0.3)
    try:
        for f in fakes:
            (block,) = f.started_blocks()  # created and started through cflib's handshake
            assert [(v.name, v.fetch_as_string) for v in block.variables] == [
                ("supervisor.info", "uint16_t"),
                ("pm.vbat", "float"),
                ("pm.state", "int8_t"),
            ]
            assert block.period_in_ms == 100
        fakes[0].values.update({"supervisor.info": READY | ARMED | FLYING, "pm.vbat": 3.95})
        fakes[1].values.update({"supervisor.info": READY, "pm.vbat": 4.15})
        for f in fakes:
            f.tick()
        st = sink.vehicle_status()
        assert (st[0].mode, st[0].armed, st[0].offboard, st[0].landed) == ("flying", True, True, "in_air")
        assert st[0].battery_v_per_cell == pytest.approx(3.95) and st[0].battery_pct == pytest.approx(70.0)
        assert (st[1].mode, st[1].armed, st[1].landed) == ("ready", False, "on_ground")
        assert st[1].battery_pct == pytest.approx(95.0)
        assert st[0].link_ok and st[1].link_ok and st[0].failsafe is None
    finally:
        sink.close()
    assert all(f.sent_log_commands[-1][0] == 2 for f in fakes)  # the block deleted on close


def test_a_firmware_without_the_supervisor_log_is_watched_for_its_battery_only() -> None:
    made = []

    def factory():
        made.append(FakeCrazyflie(toc={"pm.vbat": "float", "pm.state": "int8_t"}))
        return made[-1]

    sink = CrazyflieSink({0: "radio://0/80/2M/A"}, cf_factory=factory)
    sink.start()
    try:
        made[0].tick()
        st = sink.vehicle_status()[0]
        assert st.mode is None and st.armed is None and st.battery_v == pytest.approx(4.05)
    finally:
        sink.close()


def test_a_battery_that_runs_down_and_a_tumble_are_seen_within_half_a_second() -> None:
    sink, fakes = _sink(link_timeout=0.3)
    limit = BatteryLimit(v_per_cell=3.3)
    try:
        fakes[0].values.update({"supervisor.info": READY | ARMED | FLYING, "pm.vbat": 3.7})
        with FakeRadio(fakes):
            _wait(lambda: sink.vehicle_status()[0].mode == "flying")
            for v in (3.6, 3.5, 3.4, 3.25):  # the drain under load
                fakes[0].values["pm.vbat"] = v
                dt = _wait(lambda v=v: sink.vehicle_status()[0].battery_v == pytest.approx(v))
                assert dt < 0.5
            st = sink.vehicle_status()[0]
            assert st.battery_pct == 0.0 and limit.breached(st.battery_v_per_cell, st.battery_pct)
            fakes[1].values["supervisor.info"] = ARMED | FLYING | TUMBLED
            dt = _wait(lambda: sink.vehicle_status()[1].failsafe is not None)
            st = sink.vehicle_status()[1]
            assert dt < 0.5 and st.mode == "tumbled" and st.offboard is False
            assert st.failsafe.startswith("tumbled") and st.link_ok
    finally:
        sink.close()


def test_a_link_that_goes_silent_is_down_within_half_a_second() -> None:
    sink, fakes = _sink(link_timeout=0.3)
    try:
        with FakeRadio(fakes):
            _wait(lambda: all(s.stamp > 0 for s in sink.vehicle_status().values()))
            assert sink.links_up() == {0: True, 1: True}
            t0 = time.monotonic()
            fakes[1].silent = True  # out of range, switched off: no packet, no report
            dt = _wait(lambda: not sink.vehicle_status()[1].link_ok, timeout=2.0)
            assert time.monotonic() - t0 < 0.5 and dt < 0.5
            assert sink.links_up() == {0: True, 1: False}
            assert sink.vehicle_status()[0].link_ok
    finally:
        sink.close()


def test_a_status_block_that_stops_while_packets_flow_is_link_down() -> None:
    sink, fakes = _sink(link_timeout=0.3)
    try:
        fakes[0].tick()
        assert sink.vehicle_status()[0].link_ok
        t0 = time.monotonic()
        while time.monotonic() - t0 < 0.5:
            for f in fakes:
                f.tick(with_report=False)  # the radio answers, the log block does not
            time.sleep(0.02)
        assert sink.links_up() == {0: False, 1: True}  # drone 1 never reported: its packets decide
    finally:
        sink.close()


def test_send_stats_count_what_left_and_what_failed() -> None:
    sink, (cf0, cf1) = _sink(extpos=False)
    try:
        sink.arm_and_takeoff([0, 1], 0.8, 0.2)
        time.sleep(0.25)
        for _ in range(5):
            sink.hover(0)
            sink.send_velocity(1, 0.1, 0.0, 0.0)
            time.sleep(0.02)
        time.sleep(0.1)
        sink.hover(0)
        stats = sink.send_stats()
        assert (stats[0].sent, stats[0].failed, stats[1].sent) == (6, 0, 5)
        assert 0.1 <= stats[0].max_gap < 0.3 and stats[1].max_gap < 0.1
        assert stats[0].last_sent is not None
        cf1.commander.send_hover_setpoint.side_effect = OSError("radio unplugged")
        sink.send_velocity(1, 0.1, 0.0, 0.0)
        cf1.commander.send_hover_setpoint.side_effect = None
        cf1.link = None  # cflib closed it after a link error: its send would drop the packet silently
        sink.send_velocity(1, 0.1, 0.0, 0.0)
        cf0.connection_lost.call("radio://0/80/2M/E7E7E7E700", "Too many packets lost")
        sink.hover(0)
        stats = sink.send_stats()
        assert (stats[1].sent, stats[1].failed, stats[1].consecutive_failed) == (5, 2, 2)
        assert stats[1].failures == {"OSError": 1, "link closed": 1}
        assert stats[0].failures == {"link lost": 1} and stats[0].sent == 6
        assert cf1.commander.send_hover_setpoint.call_count == 6  # the closed link was not called
        # a landing ends the stretch: the gap to the next takeoff's setpoints is not a streaming gap
        sink.land(0)
        assert sink.send_stats()[0].max_gap < 0.3
    finally:
        sink.close()


def test_the_link_confirms_an_estop_and_a_land_per_drone() -> None:
    sink, fakes = _sink(n=3, link_timeout=0.3)
    try:
        for f in fakes:
            f.values["supervisor.info"] = READY | ARMED | FLYING
        with FakeRadio(fakes):
            _wait(lambda: all(s.mode == "flying" for s in sink.vehicle_status().values()))
            assert sink.acks() == {}
            fakes[2].silent = True  # its process stopped: it cannot answer
            sink.estop(0)
            sink.estop(2)
            sink.land(1)
            fakes[0].values["supervisor.info"] = LOCKED  # the firmware stopped the motors
            _wait(lambda: all(a.done for a in sink.acks().values()), timeout=3.0)
            acks = sink.acks()
        assert {d: (a.command, a.result) for d, a in acks.items()} == {
            0: ("estop", "accepted"),
            1: ("land", "accepted"),
            2: ("estop", "unanswered"),
        }
        assert "locked" in acks[0].detail and acks[2].stamp is not None
    finally:
        sink.close()


def test_an_estop_the_drone_ignores_is_refused() -> None:
    sink, fakes = _sink(n=1, link_timeout=0.3, ack_timeout=0.4)
    try:
        fakes[0].values["supervisor.info"] = READY | ARMED | FLYING
        with FakeRadio(fakes):
            sink.estop(0)
            sink.estop(0)  # sent again while pending: a retry
            _wait(lambda: sink.acks()[0].done)
        ack = sink.acks()[0]
        assert (ack.result, ack.tries) == ("refused", 2)
    finally:
        sink.close()


def test_a_released_drone_is_sent_nothing_but_an_estop() -> None:
    sink, (cf0, _) = _sink(extpos=False)
    try:
        sink.arm_and_takeoff([0], 0.8, 0.0)
        sink.hover(0)
        n = cf0.commander.send_hover_setpoint.call_count
        sink.release(0)
        sink.release(0)
        sink.hover(0)
        sink.send_velocity(0, 0.1, 0.0, 0.0)
        sink.land(0)
        assert cf0.commander.send_hover_setpoint.call_count == n
        cf0.high_level_commander.land.assert_not_called()
        sink.estop(0)
        cf0.supervisor.send_emergency_stop.assert_called_once_with()
    finally:
        sink.close()


def _timed_start(n: int, delay: float, **kwargs) -> tuple[float, CrazyflieSink, list[FakeCrazyflie]]:
    made: list[FakeCrazyflie] = []

    def factory():
        made.append(FakeCrazyflie(open_delay=delay))
        return made[-1]

    sink = CrazyflieSink(
        {i: f"radio://0/80/2M/E7E7E7E7{i:02d}" for i in range(n)}, cf_factory=factory, **kwargs
    )
    t0 = time.perf_counter()
    sink.start()
    return time.perf_counter() - t0, sink, made


def test_ten_links_open_in_the_time_of_one() -> None:
    elapsed, sink, made = _timed_start(10, 0.3)
    try:
        assert sink.links_up() == dict.fromkeys(range(10), True)
        assert [f.opened for f in made] == [[f"radio://0/80/2M/E7E7E7E7{i:02d}"] for i in range(10)]
        assert elapsed < 1.2, f"10 links of 0.3 s each opened in {elapsed:.2f} s (in sequence: 3 s)"
    finally:
        sink.close()


def test_a_link_that_never_opens_times_out_naming_it_and_the_others_are_closed() -> None:
    made: list[FakeCrazyflie] = []

    def factory():
        made.append(FakeCrazyflie(hang=len(made) == 2, open_delay=0.05))
        return made[-1]

    sink = CrazyflieSink({i: f"radio://0/80/2M/{i}" for i in range(4)}, cf_factory=factory, open_timeout=0.5)
    t0 = time.monotonic()
    with pytest.raises(
        HardwareError, match=r"drone 2: cannot open radio://0/80/2M/2: not open after 0.5 s"
    ) as exc:
        sink.start()
    assert time.monotonic() - t0 < 2.0
    assert "drone 0" not in str(exc.value) and "drone 3" not in str(exc.value)
    _wait(lambda: made[2].closed == 1)  # the hung one released: SyncCrazyflie closes it on its thread
    assert [f.closed for f in made] == [1, 1, 1, 1]
    assert sink.links_up() == dict.fromkeys(range(4), False)
