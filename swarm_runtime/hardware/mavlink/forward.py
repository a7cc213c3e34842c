"""A motion-capture pose into a PX4 vehicle's estimator (``[mavlink] forward_mocap``), no lab bridge.

``"odometry"``: ODOMETRY, frame LOCAL_NED, child frame BODY_FRD, estimator type VISION (PX4's receiver
routes VISION / VIO / NAIVE / UNKNOWN to ``vehicle_visual_odometry``, which EKF2 fuses; MOCAP goes to
``vehicle_mocap_odometry``, which it does not), velocity unknown (NaN), quality 100. ``"vision"``:
VISION_POSITION_ESTIMATE (position and Euler angles). Covariances are sent as unknown (first element
NaN): EKF2 then uses its own ``EKF2_EVP_NOISE`` / ``EKF2_EVA_NOISE``. ``time_usec`` is the pose's receipt
time on this host's monotonic clock (the reader answers the vehicle's TIMESYNC so that PX4 can map it).
The frame conversion is :func:`~swarm_runtime.hardware.conversions.room_pose_to_ned`.
"""

from __future__ import annotations

import math

from ..base import PoseSample
from ..conversions import NedOrigin, quaternion_to_euler, room_pose_to_ned
from .link import Link, mavlink

__all__ = ["send_pose"]

_UNKNOWN_COVARIANCE = [math.nan] + [0.0] * 20


def send_pose(link: Link, how: str, origin: NedOrigin, pose: PoseSample) -> str:
    """Send one room-frame pose to the vehicle behind ``link`` (``how``: ``"odometry"`` or ``"vision"``);
    return ``"ok"`` or why it did not leave."""
    (n, e, d), q = room_pose_to_ned(origin, pose.x, pose.y, pose.z, pose.theta, pose.orientation)
    usec = int(pose.stamp * 1e6)
    if how == "odometry":
        nan = math.nan
        return link.send(
            "odometry_send",
            usec, mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_FRD, n, e, d, list(q),
            nan, nan, nan, nan, nan, nan, _UNKNOWN_COVARIANCE, _UNKNOWN_COVARIANCE,
            0, mavlink.MAV_ESTIMATOR_TYPE_VISION, 100,
        )  # fmt: skip
    roll, pitch, yaw = quaternion_to_euler(q)
    return link.send("vision_position_estimate_send", usec, n, e, d, roll, pitch, yaw, _UNKNOWN_COVARIANCE, 0)
