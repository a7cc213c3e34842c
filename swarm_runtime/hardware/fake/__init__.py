"""Fake MAVLink autopilots on loopback UDP (a PX4 or an ArduCopter per drone): a rehearsal without drones,
and what the hardware tests fly.

- :mod:`.protocol`: :class:`FakeVehicle`, the MAVLink side (messages, parameters, commands and ACKs);
  :mod:`.link` its UDP socket; :mod:`.telemetry` the messages it streams; :mod:`.params` its parameters.
- :mod:`.model`: :class:`VehicleModel`, the vehicle (modes, arming, failsafes) with :mod:`.lag` (its
  velocity response), :mod:`.battery` and :mod:`.estimator`.
- :mod:`.process`: :func:`run_fakes` and the entry point (``swarm hardware fake``,
  ``python -m swarm_runtime.hardware.fake``); :mod:`.pilot`: a second client that switches a mode.
"""

from .link import PortInUseError
from .model import Change, VehicleModel
from .process import FakeOptions, fake_endpoint, run_fakes
from .protocol import FakeVehicle

__all__ = [
    "Change",
    "FakeOptions",
    "FakeVehicle",
    "PortInUseError",
    "VehicleModel",
    "fake_endpoint",
    "run_fakes",
]
