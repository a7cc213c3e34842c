"""Flying real drones: pose sources (motion capture, MAVLink estimates), command sinks (Crazyflie,
MAVLink), the hardware file, and a fake MAVLink vehicle for rehearsals and tests.

One concept a module: :mod:`.base` (the contracts: PoseSource, CommandSink, PoseSample, SupervisorLimits,
HardwareError, DryRunSink), :mod:`.config` (the hardware file: :func:`~.config.load_hardware`,
:class:`~.config.HardwareConfig`, :func:`~.config.build_source`, :func:`~.config.build_sink`),
:mod:`.conversions` (every frame conversion, once), :mod:`.mocap` (motioncapture), :mod:`.mavlink`
(pymavlink: PX4 / ArduPilot vehicles, source and sink in one), :mod:`.crazyflie` (cflib, an optional GPL
extra imported only there), :mod:`.fake` (fake PX4 / ArduCopter vehicles on loopback UDP) and :mod:`.commands`
(``swarm hardware check`` / ``fake``). Built-in hardware files are package data in ``files/``.
"""
