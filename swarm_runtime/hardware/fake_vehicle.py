"""Deprecated location: the fake vehicles live in :mod:`swarm_runtime.hardware.fake`, the mode names in
:mod:`swarm_runtime.hardware.autopilot_modes`.

Kept only for ``hardware/mavlink.py``'s ``from .fake_vehicle import copter_mode_name, px4_mode_name``
(another engineer's module); once that imports :mod:`.autopilot_modes`, delete this file.
"""

from .autopilot_modes import copter_mode_name, px4_mode_name

__all__ = ["copter_mode_name", "px4_mode_name"]
