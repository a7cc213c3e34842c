"""A fake MAVLink vehicle in a wind (a test fixture run as a process of its own): ``swarm hardware fake``'s
vehicles, but once a vehicle is above ``WIND_FROM`` m a steady wind pushes it north (room +x) at ``WIND``
m/s, whatever it is told. It lets a test push a drone out of the room.

usage: python tests/windy_fake.py SCENARIO HARDWARE_FILE WIND_M_S DRONE_ID...
"""

from __future__ import annotations

import sys

from swarm_runtime.hardware.config import load_hardware
from swarm_runtime.hardware.fake import FakeVehicle, VehicleModel, run_fakes
from swarm_runtime.scenario import load_scenario

#: Height above which the wind blows, m (it starts once the climb is nearly done).
WIND_FROM = 0.4


def windy(wind: float) -> type[FakeVehicle]:
    class WindyModel(VehicleModel):
        def step(self, now: float, dt: float) -> None:
            super().step(now, dt)
            if not self.landed and -self.pos[2] >= WIND_FROM:
                self.pos[0] += wind * dt

    class WindyVehicle(FakeVehicle):
        def __init__(self, *args, **kwargs) -> None:
            super().__init__(*args, **kwargs)
            self.model.__class__ = WindyModel

    return WindyVehicle


def main(argv: list[str]) -> int:
    scenario, hardware, wind, *only = argv
    return run_fakes(
        load_scenario(scenario),
        load_hardware(hardware),
        [int(i) for i in only],
        vehicle_class=windy(float(wind)),
    )


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
