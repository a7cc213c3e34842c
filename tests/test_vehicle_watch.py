"""The supervisor watching what each vehicle reports (world_server.vehicle_watch through Supervisor.step),
and each vehicle's answer to an operator's stop / estop (world_server.request_acks), tick by tick on
made-up reports."""

from __future__ import annotations

import dataclasses

import pytest
from test_supervisor import START, Flight

from swarm_runtime.hardware.base import BatteryLimit, CommandAck, SendStats, VehicleStatus


class Watched(Flight):
    """A Flight whose vehicles report: every drone OFFBOARD, armed, in the air unless told otherwise."""

    def __init__(self, **limits) -> None:
        super().__init__(**limits)
        self.status = {i: VehicleStatus(i, self.now, "AUTO.LOITER", False, False, "on_ground") for i in START}
        self.sends = {i: SendStats(i) for i in START}
        self.acks: dict[int, CommandAck] = {}

    def report(self, drone: int, **fields) -> None:
        self.status[drone] = dataclasses.replace(
            self.status[drone], stamp=self.now, mode_stamp=self.now, **fields
        )

    def tick(self, request=None, dt=0.02):
        self.now += dt
        for i in START:
            if i not in self.frozen:
                self.stamp[i] = self.now
        from swarm_runtime.hardware.base import PoseSample

        poses = {
            i: PoseSample(i, self.xy[i][0], self.xy[i][1], 0.0, self.z[i], self.stamp[i], "test")
            for i in START
        }
        d = self.sup.step(
            self.now, poses, dict(self.links), dict(self.cmds), request,
            vehicles=dict(self.status), sends=dict(self.sends), acks=dict(self.acks),
        )  # fmt: skip
        self.events.extend(d.events)
        return d

    def flying(self):
        d = self.tick()
        assert d.phase == "takeoff"
        for i in START:  # the sink switched them to OFFBOARD and armed them
            self.report(i, mode="OFFBOARD", offboard=True, armed=True, landed="in_air")
        self.tick()
        self.z = dict.fromkeys(START, 0.95)
        d = self.tick()
        assert d.phase == "run", d.events
        d = self.tick()
        assert {a.kind for a in d.actions.values()} == {"velocity"}
        return d


def vehicle_events(f: Watched) -> list:
    return f.kinds("vehicle")


def test_a_pilot_switching_a_vehicle_to_land_takes_it_out_of_the_run_and_the_others_hold() -> None:
    f = Watched()
    f.flying()
    f.report(1, mode="AUTO.LAND", offboard=False)
    d = f.tick()  # the first tick after the report (one tick later): well within 0.5 s
    (ev,) = vehicle_events(f)
    assert ev.drones == (1,) and "OFFBOARD -> AUTO.LAND" in ev.reason and "reported 0.02 s ago" in ev.reason
    assert d.states[1] == "lost" and d.actions[1].kind == "release"
    assert d.states[0] == d.states[2] == "hovering" and d.actions[0].kind == "hover"
    (hold,) = f.kinds("hold")
    assert hold.drones == (0, 2)
    d = f.tick()
    assert d.actions[1].kind == "none" and d.states[1] == "lost"  # released once, then left alone
    assert not [e for e in f.kinds("land") if e.drones == (1,)]  # nobody lands a pilot's vehicle


@pytest.mark.parametrize("mode", ["POSCTL", "AUTO.RTL"])
def test_any_mode_the_supervisor_did_not_ask_for_is_a_loss(mode: str) -> None:
    f = Watched()
    f.flying()
    f.report(0, mode=mode, offboard=False)
    d = f.tick()
    assert d.states[0] == "lost" and f"OFFBOARD -> {mode}" in vehicle_events(f)[0].reason


def test_on_vehicle_lost_land_all_lands_the_others() -> None:
    f = Watched(on_vehicle_lost="land-all")
    f.flying()
    f.report(2, armed=False)
    d = f.tick()
    assert d.phase == "land" and d.states == {0: "landing", 1: "landing", 2: "lost"}
    assert "disarmed" in vehicle_events(f)[0].reason
    assert {e.drones for e in f.kinds("land")} == {(0,), (1,)}


def test_on_vehicle_lost_continue_lets_the_others_fly_on() -> None:
    f = Watched(on_vehicle_lost="continue")
    f.flying()
    f.report(0, landed="landing")
    d = f.tick()
    assert d.phase == "run" and d.states[0] == "lost"
    assert d.actions[1].kind == d.actions[2].kind == "velocity" and not f.kinds("hold")
    f.report(1, landed="on_ground")  # the second one: all the others gone -> the flight is over for them
    f.report(2, mode="POSCTL", offboard=False)
    d = f.tick()
    assert d.phase == "done" and set(d.states.values()) == {"lost"}


def test_a_failsafe_text_after_takeoff_is_a_loss_one_before_is_history() -> None:
    f = Watched()
    f.report(0, failsafe="Preflight Fail: baro", failsafe_stamp=f.now)  # before the takeoff
    f.flying()
    assert not vehicle_events(f)
    f.report(0, failsafe="Failsafe activated: Land", failsafe_stamp=f.now)
    d = f.tick()
    assert d.states[0] == "lost" and "Failsafe activated" in vehicle_events(f)[0].reason


def test_a_low_battery_lands_that_drone_and_the_others_follow_the_policy() -> None:
    f = Watched(battery_land=BatteryLimit(v_per_cell=3.5, percent=15.0))
    f.flying()
    f.report(1, battery_v_per_cell=3.6, battery_pct=14.0)
    d = f.tick()
    assert d.states[1] == "landing" and d.actions[1].kind == "land"
    (land,) = [e for e in f.kinds("land") if e.drones == (1,)]
    assert "battery 14 % < battery_land 15 %" in land.reason
    assert not vehicle_events(f)  # the supervisor's decision, not the vehicle's
    assert f.kinds("hold")[0].drones == (0, 2)


def test_preflight_waits_for_a_battery_and_an_armed_vehicle() -> None:
    f = Watched(battery_land=BatteryLimit(v_per_cell=3.5))
    f.report(0, battery_v_per_cell=3.4)
    f.report(2, armed=True)
    for _ in range(3):
        d = f.tick()
        assert d.phase == "preflight"
    said = [e.reason for e in vehicle_events(f)]
    assert len(said) == 2 and any("3.40 V/cell" in r for r in said) and any("armed before" in r for r in said)
    f.report(0, battery_v_per_cell=3.9)
    f.report(2, armed=False)
    assert f.tick().phase == "takeoff"


def test_a_run_of_failed_sends_is_a_vehicle_event_and_lands_it() -> None:
    f = Watched(send_fail_limit=5)
    f.flying()
    f.sends[2] = SendStats(2, sent=100, failed=4, consecutive_failed=4, failures={"ENOBUFS": 4})
    assert f.tick().states[2] == "flying"
    f.sends[2] = SendStats(2, sent=100, failed=5, consecutive_failed=5, failures={"ENOBUFS": 5})
    d = f.tick()
    assert d.states[2] == "landing" and "5 setpoint sends in a row failed" in vehicle_events(f)[0].reason
    assert "ENOBUFS x5" in vehicle_events(f)[0].reason


def test_a_height_out_of_its_band_for_too_long_lands_it() -> None:
    f = Watched(height_band=0.3, height_band_time=0.1)
    f.flying()
    f.z[0] = 0.6
    for _ in range(5):
        assert f.tick().states[0] == "flying"  # out of the band for 0.08 s < 0.1 s
    d = f.tick(dt=0.05)
    assert d.states[0] == "landing" and "height 0.60 m" in vehicle_events(f)[0].reason


def test_a_vehicle_leaving_offboard_during_takeoff_aborts_it() -> None:
    f = Watched()
    f.tick()
    f.report(0, mode="OFFBOARD", offboard=True, armed=True, landed="takeoff")
    f.tick()
    f.report(0, mode="AUTO.LAND", offboard=False)
    d = f.tick()
    assert d.phase == "land" and d.states == {0: "lost", 1: "landing", 2: "landing"}


def test_a_second_mode_change_while_landing_is_a_loss() -> None:
    f = Watched()
    f.flying()
    d = f.tick(request="stop")
    assert d.states[0] == "landing"
    f.report(0, mode="AUTO.LAND", offboard=False)  # what the land asked for
    assert f.tick().states[0] == "landing"
    f.report(0, mode="POSCTL")  # a pilot takes it
    d = f.tick()
    assert d.states[0] == "lost" and "AUTO.LAND -> POSCTL while landing" in vehicle_events(f)[0].reason


def test_a_stop_is_acknowledged_per_vehicle() -> None:
    f = Watched()
    f.flying()
    d = f.tick(request="stop")
    assert d.waiting and not f.kinds("ack")
    f.acks = {0: CommandAck(0, "land", "accepted", 1), 1: CommandAck(1, "land", "accepted", 2)}
    f.acks[2] = CommandAck(2, "land", "pending", 3)
    assert not f.tick().events
    f.acks[2] = CommandAck(2, "land", "unanswered", 4, "no COMMAND_ACK after 4 sends over 2.0 s")
    d = f.tick()
    (nack,) = f.kinds("nack")
    (ack,) = f.kinds("ack")
    assert ack.drones == (0, 1) and nack.drones == (2,) and not d.waiting
    assert nack.reason.startswith("stop: not acknowledged: drone 2: unanswered after 4 sends")
    assert ack.reason == "stop: acknowledged by drones [0, 1]"


def test_an_estop_keeps_the_world_ticking_until_every_vehicle_answered_or_3_s() -> None:
    f = Watched()
    f.flying()
    d = f.tick(request="estop")
    assert d.phase == "done" and d.waiting and not d.done
    f.acks = {i: CommandAck(i, "estop", "accepted", 1) for i in (0, 1)}
    f.acks[2] = CommandAck(2, "land", "accepted", 1)  # an older answer to another command: not this one
    for _ in range(10):
        assert not f.tick().done
    d = f.tick(dt=3.0)
    assert d.done and f.kinds("ack")[0].drones == (0, 1)
    assert "drone 2: no answer within 3 s" in f.kinds("nack")[0].reason


def test_a_dry_run_is_acknowledged_at_once() -> None:
    f = Flight(dry_run=True)
    f.tick()
    f.tick(request="stop")
    d = f.tick()
    assert f.kinds("ack")[0].drones == (0, 1, 2) and not f.kinds("nack")
    assert d.done or d.phase == "land"
