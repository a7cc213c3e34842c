"""A fake MAVLink vehicle whose battery runs down (a test fixture run as a process of its own, until the
fake vehicle has a drain model of its own): ``swarm hardware fake``'s vehicles, plus a 3-cell
BATTERY_STATUS at 10 Hz, full (``FULL`` V/cell) until the vehicle is armed, then draining at ``RATE`` V/cell
per s.

usage: python tests/battery_fake.py SCENARIO HARDWARE_FILE RATE DRONE_ID...
"""

from __future__ import annotations

import math
import sys

from swarm_runtime.hardware import fake_vehicle
from swarm_runtime.hardware.config import load_hardware
from swarm_runtime.scenario import load_scenario

FULL = 4.0  # V per cell
CELLS = 3


def draining(rate: float) -> type:
    class DrainingVehicle(fake_vehicle.FakeVehicle):
        armed_at = math.inf
        next_battery = 0.0

        def _report(self, now: float) -> None:
            super()._report(now)
            if self.armed and self.armed_at == math.inf:
                self.armed_at = now
            if now < self.next_battery:
                return
            self.next_battery = now + 0.1
            cell = max(3.0, FULL - rate * max(0.0, now - self.armed_at)) if self.armed_at < now else FULL
            remaining = int(100 * (cell - 3.0) / (FULL - 3.0))
            mv = [int(cell * 1000)] * CELLS + [0xFFFF] * (10 - CELLS)
            self._send("battery_status_send", 0, 0, 0, 2500, mv, -1, -1, -1, remaining)

    return DrainingVehicle


def main(argv: list[str]) -> int:
    scenario, hardware, rate, *only = argv
    fake_vehicle.FakeVehicle = draining(float(rate))  # type: ignore[misc]
    return fake_vehicle.run_fakes(load_scenario(scenario), load_hardware(hardware), [int(i) for i in only])


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
