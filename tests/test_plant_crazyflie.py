"""Crazyflies watched like vehicles, end to end in process: the world's hardware plant and its supervisor
(world_server.plant, .vehicle_watch) over the real CrazyflieSink, over fakes of cflib's ``Crazyflie``
whose fake firmware reports its supervisor bits and battery through cflib's real log block at 10 Hz
(tests/fake_crazyflie.py). What the vehicle does on its own is seen within half a second of its report:
a tumble makes that drone lost (a ``vehicle`` event; it is sent nothing more) while the others hold; a
battery that runs down lands that drone; a link that goes silent lands it; an estop is confirmed per
drone by what the link reports. No radio is touched."""

from __future__ import annotations

import time

import pytest

pytest.importorskip("world_server.vehicle_watch", reason="needs the supervisor's vehicle watch (branch vsup)")

from fake_crazyflie import ARMED, FLYING, LOCKED, READY, TUMBLED, FakeRadio  # noqa: E402
from test_plant import Rig, hovers_only, landed  # noqa: E402

FLYING_BITS = READY | ARMED | FLYING


@pytest.fixture
def rig():
    r = Rig()
    radio = FakeRadio(r.fakes)
    try:
        with radio:
            yield r
    finally:
        r.close()


def _fly(rig: Rig) -> None:
    """To the run phase, the fakes reporting armed and flying from the takeoff on."""
    for cf in rig.fakes:
        cf.values["supervisor.info"] = FLYING_BITS
    rig.to_run()
    for _ in range(10):  # a few run ticks: the watch has seen everyone flying
        rig.step()


def _until(rig: Rig, predicate, timeout: float = 2.0) -> float:
    t0 = time.monotonic()
    while not predicate():
        assert time.monotonic() - t0 < timeout, "not within the timeout"
        rig.step()
    return time.monotonic() - t0


def _events(rig: Rig, kind: str) -> list:
    return [e for e in rig.events() if e.kind == kind]


def test_a_tumble_is_a_vehicle_event_within_half_a_second_and_the_others_hold(rig: Rig) -> None:
    _fly(rig)
    rig.fakes[1].values["supervisor.info"] = ARMED | FLYING | TUMBLED
    dt = _until(rig, lambda: _events(rig, "vehicle"))
    print(f"tumble seen {dt:.3f} s after the firmware's bits changed")
    assert dt < 0.5, f"seen {dt:.2f} s after the drone's report"
    (event,) = _events(rig, "vehicle")
    assert event.drones == (1,) and "tumbled" in event.reason
    assert any(e.kind == "hold" and set(e.drones) == {0, 2} for e in rig.events())  # on_vehicle_lost
    counts = [cf.commander.send_hover_setpoint.call_count for cf in rig.fakes]
    for _ in range(10):
        rig.step()
    assert rig.fakes[1].commander.send_hover_setpoint.call_count == counts[1]  # released: nothing sent
    assert not landed(rig.fakes[1])
    assert hovers_only(rig.fakes[0], counts[0]) and hovers_only(rig.fakes[2], counts[2])
    assert not landed(rig.fakes[0]) and not landed(rig.fakes[2])


def test_a_battery_that_runs_down_lands_that_drone(rig: Rig) -> None:
    _fly(rig)
    for v in (3.6, 3.45, 3.35, 3.25):
        rig.fakes[0].values["pm.vbat"] = v
        for _ in range(8):
            rig.step()
    _until(rig, lambda: landed(rig.fakes[0]))
    assert not landed(rig.fakes[1]) and not landed(rig.fakes[2])
    assert any(0 in e.drones and "battery" in e.reason for e in rig.events())


def test_a_silent_link_lands_that_drone(rig: Rig) -> None:
    _fly(rig)
    rig.fakes[2].silent = True
    down = _until(rig, lambda: not rig.sink.vehicle_status()[2].link_ok)
    assert down < 0.6  # the sink's link_timeout, 0.5 s
    dt = down + _until(rig, lambda: landed(rig.fakes[2]), timeout=3.0)
    # then the supervisor's own link_timeout (1.0 s here) before it lands the drone
    assert dt < 0.6 + rig.plant.limits.link_timeout + 0.2, dt
    assert not landed(rig.fakes[0]) and not landed(rig.fakes[1])


def test_an_estop_is_confirmed_per_drone_by_what_the_link_reports(rig: Rig) -> None:
    _fly(rig)
    rig.fakes[2].silent = True  # it cannot answer
    time.sleep(0.1)
    rig.plant.request("estop", "test")
    rig.step()
    for cf in rig.fakes[:2]:
        cf.values["supervisor.info"] = LOCKED  # the firmware stopped the motors
    _until(rig, lambda: all(a.done for a in rig.sink.acks().values()) and len(rig.sink.acks()) == 3, 3.0)
    acks = rig.sink.acks()
    assert {d: a.result for d, a in acks.items()} == {0: "accepted", 1: "accepted", 2: "unanswered"}
