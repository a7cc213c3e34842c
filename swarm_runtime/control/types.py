"""What one drone's controller takes in and gives out: its detections and its command.

Plain frozen dataclasses, transport-free: :mod:`swarm_runtime.wire.messages` encodes and decodes them as
the ``detections`` and ``cmd`` messages of DESIGN.md, and re-exports them.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Detections:
    """What drone ``id`` senses at tick ``tick``: own odometry pose (world) and body-frame neighbours.

    ``neighbors`` are what the camera detects (the FOV sector within ``detection_range``); ``proximity``
    what the all-round proximity sensor senses (every drone within ``world.proximity_range``, any
    direction; empty without the sensor, and when an older message lacks the field).
    ``captured`` / ``proximity_captured``: the tick at which the camera's / the proximity sensor's frame was
    taken, when the world's sensor model delays frames or takes them less often than every tick (None:
    this tick's); the frame's positions are relative to the drone's pose at that tick.
    ``twist``: the drone's own measured velocity ``(vx, vy, omega)`` in its body frame (odometry), with a
    world plant other than kinematic; None otherwise (the flown velocity is the command) and in older
    messages.
    """

    tick: int
    t: float
    pose: tuple[float, float, float]
    neighbors: tuple[tuple[int, float, float], ...]
    proximity: tuple[tuple[int, float, float], ...] = ()
    captured: int | None = None
    proximity_captured: int | None = None
    twist: tuple[float, float, float] | None = None


@dataclass(frozen=True)
class QpReport:
    """Diagnostics of one CBF QP solve, as carried in the cmd message.

    ``used``: the FOV neighbours that entered with their three rows, four with the range row (``h`` their
    eq. (3) values ``(id, h1, h2, h3)``, and the range barrier h4 with the range row);
    ``proximity``: the sensed drones that entered with the distance row only; ``slack_fov`` /
    ``slack_distance``: how much the FOV and the distance rows were loosened (``qp.slack``; 0 unless
    relaxed, and when an older message lacks the fields). ``inputs``: with tracks or the estimated
    neighbour model, ``[id, x, y, r, vx, vy, e]`` per used neighbour, what its rows were built from
    (``qp.inputs``; None, absent from the message, otherwise). ``twist``: with ``cbf.dynamics = "lag"``, the
    drone's own body-frame velocity ``(vx, vy, omega)`` the second-order rows were built on (``qp.twist``;
    the detections' measured twist, or the last command without one; None, absent, otherwise).
    """

    status: str
    solve_us: float
    used: tuple[int, ...] = ()
    h: tuple[tuple[float, ...], ...] = ()
    proximity: tuple[int, ...] = ()
    slack_fov: float = 0.0
    slack_distance: float = 0.0
    inputs: tuple[tuple[int, float, float, float, float, float, float], ...] | None = None
    twist: tuple[float, float, float] | None = None


@dataclass(frozen=True)
class Command:
    """The body-frame command of one drone for tick ``tick``."""

    tick: int
    t: float
    u: tuple[float, float, float]
    u_des: tuple[float, float, float]
    qp: QpReport
