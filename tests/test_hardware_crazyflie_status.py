"""A Crazyflie's reports decoded (swarm_runtime.hardware.crazyflie.status): the supervisor bits, the battery
curve, the landed state, and what the link confirms of a land or an estop. Pure: no cflib, no radio."""

from __future__ import annotations

import math

import pytest
from fake_crazyflie import ARMED, CAN_FLY, CRASHED, FLYING, LOCKED, READY, TUMBLED

from swarm_runtime.hardware.base import BatteryLimit
from swarm_runtime.hardware.crazyflie import status as cs
from swarm_runtime.hardware.crazyflie.status import AckWatch, CrazyflieStatus, SupervisorBits, battery_percent


def test_the_bit_positions_are_cflibs() -> None:
    from cflib.crazyflie import supervisor as cflib_supervisor

    for name in ("CAN_BE_ARMED", "IS_ARMED", "CAN_FLY", "IS_FLYING", "IS_TUMBLED", "IS_LOCKED", "IS_CRASHED"):
        assert getattr(cs, f"BIT_{name}") == getattr(cflib_supervisor, f"BIT_{name}"), name


@pytest.mark.parametrize(
    ("value", "mode", "armed", "takes", "failsafe"),
    [
        (0, "not ready", False, False, None),
        (READY, "ready", False, False, None),
        (READY | ARMED, "armed", True, True, None),
        (READY | ARMED | FLYING, "flying", True, True, None),
        (ARMED | FLYING | TUMBLED, "tumbled", True, False, "tumbled"),
        (LOCKED, "locked", False, False, "locked"),
        (ARMED | LOCKED | CRASHED, "crashed", True, False, "crashed; locked"),
    ],
)
def test_supervisor_bits_name_the_worst_state(value, mode, armed, takes, failsafe) -> None:
    bits = SupervisorBits(value)
    assert (bits.mode, bits.armed, bits.takes_setpoints) == (mode, armed, takes)
    if failsafe is None:
        assert bits.failsafe is None
    else:
        assert bits.failsafe is not None and bits.failsafe.startswith(failsafe)
    assert bits.mode in cs.CRAZYFLIE_MODES


def test_the_lipo_curve() -> None:
    assert battery_percent(4.25) == 100.0 and battery_percent(4.20) == 100.0
    assert battery_percent(3.0) == 0.0 and battery_percent(3.27) == 0.0
    assert battery_percent(3.84) == pytest.approx(50.0)
    assert battery_percent(3.83) == pytest.approx(47.5)  # halfway between 3.82 (45 %) and 3.84 (50 %)
    volts = [3.2 + 0.005 * k for k in range(220)]
    pct = [battery_percent(v) for v in volts]
    assert all(b >= a for a, b in zip(pct, pct[1:], strict=False))
    assert math.isnan(battery_percent(math.nan))


def test_a_status_from_reports() -> None:
    st = CrazyflieStatus(4)
    empty = st.status(link_ok=True)
    assert (empty.drone, empty.mode, empty.armed, empty.landed) == (4, None, None, None)
    st.report(10.0, {"supervisor.info": READY | ARMED, "pm.vbat": 4.0, "pm.state": 0})
    s = st.status(link_ok=True)
    assert (s.mode, s.offboard, s.armed, s.landed) == ("armed", True, True, "on_ground")
    assert s.battery_v == s.battery_v_per_cell == 4.0 and s.battery_pct == pytest.approx(77.5)
    assert s.stamp == s.mode_stamp == 10.0 and s.failsafe is None
    st.report(10.1, {"supervisor.info": READY | ARMED | FLYING, "pm.vbat": 3.9, "pm.state": 0})
    assert st.status(link_ok=True, takeoff=True).landed == "takeoff"
    assert st.status(link_ok=True).landed == "in_air"
    assert st.status(link_ok=True, landing=True).landed == "landing"
    assert st.status(link_ok=False).link_ok is False
    # the firmware's low-power state is the battery limit's to answer (landing), not a failsafe (lost)
    st.report(10.2, {"pm.vbat": 3.1, "pm.state": 3})
    s = st.status(link_ok=True)
    assert s.failsafe is None and st.pm_state == 3
    assert s.mode_stamp == 10.1  # no supervisor.info since
    assert BatteryLimit(v_per_cell=3.3).breached(s.battery_v_per_cell, s.battery_pct) is not None


def test_an_auto_arming_crazyflie_counts_as_disarmed_on_the_ground() -> None:
    auto = 1 << cs.BIT_IS_AUTO_ARMED
    assert SupervisorBits(READY | ARMED | auto).armed is False  # armed by itself, nothing spins
    assert SupervisorBits(READY | ARMED | auto | FLYING).armed is True
    assert SupervisorBits(READY | ARMED | auto | FLYING).takes_setpoints is True
    assert SupervisorBits(READY | ARMED).armed is True  # armed on request: armed


def test_a_tumble_is_a_failsafe_and_no_longer_takes_setpoints() -> None:
    st = CrazyflieStatus(0)
    st.report(1.0, {"supervisor.info": READY | ARMED | FLYING})
    st.report(1.1, {"supervisor.info": ARMED | FLYING | TUMBLED})
    s = st.status(link_ok=True)
    assert s.mode == "tumbled" and s.offboard is False and s.failsafe.startswith("tumbled")
    assert s.failsafe_stamp == 1.1
    st.report(1.2, {"supervisor.info": READY})  # back on its feet: the text stays, with its stamp
    assert st.status(link_ok=True).failsafe.startswith("tumbled")


def test_acks_of_land_and_estop() -> None:
    flying = SupervisorBits(READY | ARMED | FLYING)
    land = AckWatch(0, "land", 5.0, timeout=1.0, settle=0.1)
    land.on_report(5.05, flying)  # too soon: may have ridden on a packet queued ahead of the land
    assert land.ack().result == "pending"
    land.on_report(5.15, flying)
    assert land.ack().result == "accepted" and land.ack().stamp == 5.15

    estop = AckWatch(1, "estop", 5.0, timeout=1.0, settle=0.1)
    estop.on_report(5.2, flying)
    estop.check(5.5, link_ok=True)
    assert estop.ack().result == "pending"
    estop.on_report(5.3, SupervisorBits(LOCKED))
    ack = estop.ack()
    assert (ack.drone, ack.command, ack.result, ack.tries) == (1, "estop", "accepted", 1)
    assert "locked" in ack.detail and "disarmed" in ack.detail

    stubborn = AckWatch(2, "estop", 5.0, timeout=1.0, settle=0.1)
    stubborn.resent()
    stubborn.on_report(5.2, flying)
    stubborn.check(6.0, link_ok=True)
    assert stubborn.ack().result == "refused" and stubborn.ack().tries == 2

    silent = AckWatch(3, "estop", 5.0, timeout=1.0, settle=0.1)
    silent.check(6.0, link_ok=True)
    assert silent.ack().result == "unanswered" and "no status report" in silent.ack().detail
    lost = AckWatch(4, "land", 5.0, timeout=1.0, settle=0.1)
    lost.check(5.3, link_ok=False)
    assert lost.ack().result == "unanswered" and "link went down" in lost.ack().detail
    lost.on_report(5.4, flying)  # decided: stays decided
    assert lost.ack().result == "unanswered"


def test_the_status_block_fits_one_log_packet() -> None:
    from cflib.crazyflie.log import LogConfig, LogTocElement

    size = sum(
        LogTocElement.get_size_from_id(LogTocElement.get_id_from_cstring(t)) for _, t in cs.STATUS_VARIABLES
    )
    assert size <= LogConfig.MAX_LEN
    assert 0 < cs.STATUS_PERIOD_MS // 10 < 0xFF  # cflib's period field, in 10 ms


def test_can_fly_alone_is_ready() -> None:
    assert SupervisorBits(CAN_FLY).mode == "ready"
