"""MAVLink vehicles (PX4 OFFBOARD, ArduPilot GUIDED) through pymavlink: a pose source and a command sink in
one object (:class:`MavlinkVehicles`), one connection per endpoint serving both.

One concept a module: :mod:`.link` (a connection whose every send is counted below pymavlink),
:mod:`.modes` (mode names), :mod:`.telemetry` (what a vehicle reports: pose, mode, armed, landed state,
battery, failsafe text), :mod:`.acks` (commands re-sent until acknowledged), :mod:`.streamer` (the
fixed-rate setpoint stream) and :mod:`.vehicles` (the source and sink itself).

Pose source: each vehicle's own estimate, LOCAL_POSITION_NED (position) with ATTITUDE (yaw), or ODOMETRY
(position and quaternion, ``frame_id`` LOCAL_NED / LOCAL_FRD), converted to the room frame through the
vehicle's NED-origin placement (:func:`~swarm_runtime.hardware.conversions.ned_to_room`). A sample's
``stamp`` is when the older of its position and yaw arrived.

Command sink: ``SET_POSITION_TARGET_LOCAL_NED`` with type mask 1479 (position, acceleration and yaw
ignored: velocity + yaw rate) in ``MAV_FRAME_BODY_NED`` (8), converted by
:func:`~swarm_runtime.hardware.conversions.body_to_mavlink_body_ned` (``vx, -vy, -omega``); ``vz`` holds
the height: ``vz = -clip(k (altitude - z))`` on the newest height (the vehicle's own estimate, or the mocap
pose handed to :meth:`MavlinkVehicles.forward_poses`).

What the autopilots do with the frames (read from their sources, December 2026):

- ArduPilot Copter (``GCS_MAVLink_Copter.cpp``, ``handle_message_set_position_target_local_ned``):
  accepts LOCAL_NED (1), LOCAL_OFFSET_NED (7), BODY_NED (8) and BODY_OFFSET_NED (9), only in GUIDED (or
  Auto-Guided); for 8 and 9 velocities (and positions) are rotated by the current heading
  (``rotate_body_frame_to_NE``: yaw only, not tilt), and positions in 7, 8 and 9 are offsets from the
  current position; a yaw in 8 / 9 is relative. Any other frame stops the vehicle.
- PX4 (``mavlink_receiver.cpp``, ``handle_message_set_position_target_local_ned``, as stored at commit
  d96ba2d): accepts LOCAL_NED (1) and BODY_NED (8) only; any other frame, 9 included, is logged
  "coordinate frame unsupported" and dropped (it does not even keep the offboard stream alive). For 8 it
  rotates the velocity by the full attitude (``R = Dcmf(vehicle_attitude.q)``: roll and pitch too), so
  while the vehicle tilts to accelerate a little of the forward velocity becomes vertical and the
  height-hold ``vz`` leaks into the horizontal (about sin(tilt): 3 % at 2 deg, 17 % at 10 deg).

So frame 8 means the same on both only for a level vehicle. ``[mavlink] frame = "local_ned"`` sends
LOCAL_NED (1) instead, rotated here by the vehicle's own newest ATTITUDE yaw (yaw only, the same on both
autopilots); the default stays ``"body_ned"`` (8).

The setpoint stream: the world's tick only updates each vehicle's target; one thread sends every target at
``[mavlink] setpoint_rate`` (50 Hz) on monotonic deadlines, whatever the tick's jitter, and stops a
vehicle's stream only when the world has not updated it for ``[mavlink] stall_timeout`` s (the world
itself stalled: the autopilot's own failsafe takes over). Every send is counted by the socket's own result
(pymavlink's UDP ``write()`` swallows errors): :meth:`MavlinkVehicles.send_stats` (sent, failed and why,
the largest gap between two setpoints that left).

Mocap into PX4's estimator (``[mavlink] forward_mocap = "odometry" | "vision"``): each fresh mocap pose
handed to :meth:`MavlinkVehicles.forward_poses` is sent as ODOMETRY (frame LOCAL_NED, child BODY_FRD,
estimator type VISION: PX4 routes it to ``vehicle_visual_odometry``, which EKF2 fuses; MOCAP would go
to ``vehicle_mocap_odometry``, which it does not) or VISION_POSITION_ESTIMATE, converted by
:func:`~swarm_runtime.hardware.conversions.room_pose_to_ned`; ``time_usec`` is this host's monotonic
clock, and TIMESYNC requests are answered so that PX4 can map it.

Arming and modes: :meth:`MavlinkVehicles.arm_and_takeoff` streams zero setpoints for
:data:`PRESTREAM_TIME` s (PX4 accepts OFFBOARD only once setpoints stream, at > 2 Hz), switches mode
(PX4 OFFBOARD: ``MAV_CMD_DO_SET_MODE`` with custom main mode 6; ArduPilot GUIDED: custom mode 4) and arms
(``MAV_CMD_COMPONENT_ARM_DISARM``), waiting for each COMMAND_ACK. PX4 then climbs on the streamed
setpoints' ``vz`` (the caller streams :meth:`hover` / :meth:`send_velocity` every tick); ArduPilot is
sent ``MAV_CMD_NAV_TAKEOFF`` to the altitude (it does not lift off on velocity setpoints). :meth:`land`
sends ``MAV_CMD_NAV_LAND``; :meth:`estop` force-disarms (``MAV_CMD_COMPONENT_ARM_DISARM``, param1 = 0,
param2 = 21196: motors off, even in the air). Both are sent without blocking the tick and re-sent by the
reader thread until acknowledged, as MAVSDK does (0.5 s, 3 retries, ``confirmation`` counting up): each
drone's answer is a :class:`~swarm_runtime.hardware.base.CommandAck` (:meth:`MavlinkVehicles.acks`). A land or estop while ``arm_and_takeoff`` runs on another thread is
never overtaken by it: no mode, arm or takeoff command goes to that drone afterwards.

When setpoints stop (the world died, or hangs):

- PX4: after ``COM_OF_LOSS_T`` (1.0 s by default in v1.16) without an offboard setpoint it runs
  ``COM_OBL_RC_ACT`` (default 0 = Position hold; set 4 = Land for a lab without an RC pilot);
- ArduPilot: after ``GUID_TIMEOUT`` (3 s by default, per the hardware notes; not re-read in its source)
  without a velocity setpoint GUIDED stops the vehicle (it holds position; it does not land).

Link state: a vehicle's link is up while its last HEARTBEAT is younger than ``link_timeout``. One reader
thread per connection parses everything and also sends our ground-station HEARTBEAT at 1 Hz (a vehicle on
a ``udpin`` endpoint, such as :mod:`~swarm_runtime.hardware.fake`, learns our address from it).
"""

from __future__ import annotations

from .link import CountingPort, Link, VehicleLink
from .modes import copter_mode_name, px4_mode_name
from .telemetry import VehicleState, VehicleTelemetry
from .vehicles import FORWARD_MOCAP, PRESTREAM_TIME, TYPE_MASK_VELOCITY_YAW_RATE, MavlinkVehicles

__all__ = [
    "FORWARD_MOCAP",
    "PRESTREAM_TIME",
    "TYPE_MASK_VELOCITY_YAW_RATE",
    "CountingPort",
    "Link",
    "MavlinkVehicles",
    "VehicleLink",
    "VehicleState",
    "VehicleTelemetry",
    "copter_mode_name",
    "px4_mode_name",
]
