"""The fake vehicle's battery: a pack that drains with flight time, and what it reads as.

The pack holds ``capacity_mah``; flying draws ``flight_current`` A, armed on the ground a tenth of it,
disarmed ``idle_current``. ``flight_time`` (s of hover on a full pack) sets the flight current, so a test
can make a battery that is empty in 20 s. The cell voltage is linear in the charge between the empty and
the charged voltage, sagging ``sag`` V per cell under the flight current.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

__all__ = ["Battery", "copter_battery_level", "px4_battery_level"]


@dataclass
class Battery:
    """A drained pack (all values SI but the capacity, mAh as MAVLink's).

    Parameters
    ----------
    cells : int
        Cells in series.
    capacity_mah : float
        Full charge.
    flight_time : float
        s of flight from full to empty.
    remaining : float
        Initial charge, 0-1.
    v_charged, v_empty : float
        Cell voltage full / empty.
    sag : float
        V per cell lost under the flight current.
    idle_current : float
        A drawn while disarmed.
    """

    cells: int = 4
    capacity_mah: float = 5000.0
    flight_time: float = 600.0
    remaining: float = 1.0
    v_charged: float = 4.05
    v_empty: float = 3.6
    sag: float = 0.1
    idle_current: float = 0.3
    current: float = 0.0
    consumed_mah: float = 0.0

    @property
    def flight_current(self) -> float:
        """A drawn in flight (what empties the pack in ``flight_time``)."""
        return self.capacity_mah / 1000.0 * 3600.0 / max(self.flight_time, 1e-3)

    def step(self, dt: float, armed: bool, flying: bool) -> None:
        """Drain ``dt`` s of the present load."""
        if flying:
            self.current = self.flight_current
        elif armed:
            self.current = 0.1 * self.flight_current
        else:
            self.current = self.idle_current
        used = self.current * dt / 3.6  # mAh
        self.consumed_mah += used
        self.remaining = max(0.0, self.remaining - used / self.capacity_mah)

    @property
    def cell_voltage(self) -> float:
        """V of one cell now (under load)."""
        load = self.current / self.flight_current if self.flight_current > 0 else 0.0
        return self.v_empty + (self.v_charged - self.v_empty) * self.remaining - self.sag * min(load, 1.0)

    @property
    def voltage(self) -> float:
        """V of the pack now."""
        return self.cells * self.cell_voltage


class _Params(Protocol):
    def get(self, name: str) -> float: ...


def px4_battery_level(battery: Battery, params: _Params) -> int:
    """PX4's warning level of ``battery``: 0 none, 1 low, 2 critical, 3 emergency (BAT_*_THR on the charge)."""
    rem = battery.remaining
    if rem < params.get("BAT_EMERGEN_THR"):
        return 3
    if rem < params.get("BAT_CRIT_THR"):
        return 2
    return 1 if rem < params.get("BAT_LOW_THR") else 0


def copter_battery_level(battery: Battery, params: _Params) -> int:
    """ArduCopter's level of ``battery``: 0 none, 1 low, 2 critical (BATT_*_VOLT, and BATT_*_MAH when > 0)."""
    left = battery.capacity_mah * battery.remaining
    crit_mah, low_mah = params.get("BATT_CRT_MAH"), params.get("BATT_LOW_MAH")
    if battery.voltage < params.get("BATT_CRT_VOLT") or (crit_mah > 0 and left < crit_mah):
        return 2
    if battery.voltage < params.get("BATT_LOW_VOLT") or (low_mah > 0 and left < low_mah):
        return 1
    return 0
