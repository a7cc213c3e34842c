"""The world's sensor model: what each drone's camera and proximity sensor deliver, given the truth. Pure.

:class:`~world_server.model.WorldModel` decides from the true poses which neighbours each drone's camera
covers (its FOV sector within ``detection_range``) and which its proximity sensor covers (within
``proximity_range``). With a ``[sensor]`` table (:mod:`swarm_runtime.scenario.sensing`) this module turns
that truth into measurements, per drone and per sensor:

- **Frames.** A sensor takes a frame at ticks 0, k, 2k, ... (``period_ticks`` k, the same phase on every
  drone). A frame holds the neighbours the sensor covered at that tick, each detected with probability
  ``p_detect`` at range 0 falling linearly to ``p_detect_far`` at the sensor's range, drawn independently
  per neighbour and frame; no false detections are made.
- **Noise.** A detected neighbour at true range r and bearing b (the drone's body frame at the capture
  tick) is measured at range ``r (1 + range_std z1)`` (clamped at 0) and bearing ``b + bearing_std z2``,
  with z1, z2 standard normal: ``(x, y) = r' (cos b', sin b')``. Without noise the true ``(x, y)`` pass
  through bit for bit.
- **Latency.** A frame captured at tick c is delivered from tick ``c + latency_ticks`` on; each tick the
  drone gets the newest delivered frame, so between frames the same neighbours repeat. Its positions
  stay relative to the drone's pose at tick c (what a camera gives), while the message's ``pose`` is the
  current odometry; the message says ``captured = c`` (``proximity_captured`` for the proximity sensor)
  whenever the sensor is late or slower than the tick. Before its first frame arrives a sensor delivers
  nothing (no neighbours, no ``captured``).

Randomness: one :class:`numpy.random.Generator` per drone and sensor, seeded ``[seed, drone id, stream]``
(stream 0 the camera, 1 the proximity sensor); each frame draws ``m`` uniforms (detection) then ``2 m``
normals (range, bearing) for its ``m`` covered neighbours in id order, whatever is detected. A drone's
draws depend only on its own truth, never on the order in which drones are served, so a lockstep run is
deterministic for a seed and the in-process engine (``swarm_runtime.sweep.engine``), which calls
:func:`tick_detections` as the world server does, is bit-identical to ``swarm run``. The world state
(poses, edges) and every metric stay on the truth.

A perfect sensor (the defaults, or no ``[sensor]`` table) passes the truth through untouched and draws
nothing: its messages are byte-identical to those of the world without a sensor model. Without a proximity
sensor (``proximity_range = 0``) ``[sensor.proximity]`` has nothing to act on and is ignored.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from swarm_runtime.control.types import Detections
from swarm_runtime.scenario import Scenario
from swarm_runtime.scenario.sensing import SensorChannel

from .model import WorldModel

__all__ = ["CAMERA_STREAM", "PROXIMITY_STREAM", "ChannelModel", "SensorModel", "tick_detections"]

#: The seed streams of the two sensors: ``np.random.default_rng([seed, drone, stream])``.
CAMERA_STREAM, PROXIMITY_STREAM = 0, 1

Points = tuple[tuple[int, float, float], ...]


@dataclass(frozen=True)
class Frame:
    """What one sensor of one drone measured at tick ``captured``: ``(id, x, y)`` in its body frame then."""

    captured: int
    points: Points


def detection_probability(channel: SensorChannel, r: float, reach: float) -> float:
    """``p_detect`` at range 0, ``p_detect_far`` at ``reach``, linear in between (clamped beyond)."""
    if reach <= 0.0 or channel.p_detect == channel.p_detect_far:
        return channel.p_detect
    f = min(max(r / reach, 0.0), 1.0)
    return channel.p_detect + (channel.p_detect_far - channel.p_detect) * f


class ChannelModel:
    """One sensor of every drone: frames, dropouts, noise and latency (see the module docstring).

    Parameters
    ----------
    channel : SensorChannel
        The sensor's error model.
    reach : float
        The sensor's range, m (``detection_range`` or ``proximity_range``): where ``p_detect_far`` holds.
    seed : int
        The run's seed.
    ids : iterable of int
        The drones.
    stream : int
        :data:`CAMERA_STREAM` or :data:`PROXIMITY_STREAM`.
    """

    def __init__(
        self, channel: SensorChannel, reach: float, seed: int, ids: Iterable[int], stream: int
    ) -> None:
        self.channel = channel
        self.reach = reach
        ids = tuple(ids)
        self._rng = {i: np.random.default_rng([seed, i, stream]) for i in ids}
        self._in_flight: dict[int, deque[Frame]] = {i: deque() for i in ids}
        self._delivered: dict[int, Frame | None] = dict.fromkeys(ids)
        self._bearing_std = math.radians(channel.bearing_std_deg)

    def capture(self, drone_id: int, tick: int, truth: Points) -> Frame:
        """The frame drone ``drone_id``'s sensor takes at ``tick`` of the neighbours it covers (``truth``)."""
        m = len(truth)
        if m == 0:
            return Frame(tick, ())
        rng = self._rng[drone_id]
        u = rng.random(m).tolist()
        z = rng.standard_normal((2, m)).tolist()
        ch, noiseless = self.channel, self.channel.noiseless
        points = []
        for k, (j, x, y) in enumerate(truth):
            r = math.hypot(x, y)
            if u[k] >= detection_probability(ch, r, self.reach):
                continue
            if not noiseless:
                b = math.atan2(y, x) + self._bearing_std * z[1][k]
                r = max(r * (1.0 + ch.range_std * z[0][k]), 0.0)
                x, y = r * math.cos(b), r * math.sin(b)
            points.append((j, x, y))
        return Frame(tick, tuple(points))

    def measure(self, drone_id: int, tick: int, truth: Points) -> tuple[int | None, Points]:
        """What the sensor delivers at ``tick``: ``(captured, points)``.

        ``truth`` is what it covers at ``tick``. ``captured`` is None for a sensor that is neither late nor
        slow (its frame is this tick's) and before the first frame arrives (then ``points`` is empty).
        """
        ch = self.channel
        if ch.perfect:
            return None, truth
        if tick % ch.period_ticks == 0:
            self._in_flight[drone_id].append(self.capture(drone_id, tick, truth))
        queue = self._in_flight[drone_id]
        while queue and queue[0].captured + ch.latency_ticks <= tick:
            self._delivered[drone_id] = queue.popleft()
        frame = self._delivered[drone_id]
        if frame is None:
            return None, ()
        return (frame.captured if ch.timed else None), frame.points


class SensorModel:
    """Both sensors of every drone of a scenario (``scenario.sensor``; None for perfect sensing).

    Parameters
    ----------
    scenario : Scenario
        Seed, drones, ranges and the ``[sensor]`` table.
    """

    def __init__(self, scenario: Scenario) -> None:
        camera, proximity = _channels(scenario)
        ids = scenario.drone_ids
        self.camera = ChannelModel(camera, scenario.world.detection_range, scenario.seed, ids, CAMERA_STREAM)
        self.proximity = ChannelModel(
            proximity, scenario.world.proximity_range, scenario.seed, ids, PROXIMITY_STREAM
        )

    @staticmethod
    def of(scenario: Scenario) -> SensorModel | None:
        """The scenario's sensor model, or None when it senses perfectly (no ``[sensor]``, or a perfect one)."""
        if scenario.sensor is None or all(ch.perfect for ch in _channels(scenario)):
            return None
        return SensorModel(scenario)


def _channels(scenario: Scenario) -> tuple[SensorChannel, SensorChannel]:
    """The camera's and the proximity sensor's models; a drone without a proximity sensor
    (``proximity_range = 0``) has a perfect one: nothing to sense, no frames, no ``proximity_captured``."""
    config = scenario.sensor
    if config is None:
        return SensorChannel(), SensorChannel()
    proximity = config.proximity if scenario.world.proximity_range > 0.0 else SensorChannel()
    return config.camera, proximity


def tick_detections(
    model: WorldModel, sensor: SensorModel | None, tick: int, t: float
) -> tuple[dict[int, list[tuple[int, float, float]]], dict[int, Detections]]:
    """Every drone's detections message of tick ``tick`` and the true camera detections (for the edges).

    The one place where the world server (``WorldServer._publish_detections``) and the in-process engine
    build detections, so that both make the same draws in the same order.

    Parameters
    ----------
    model : WorldModel
        The world's truth at tick ``tick``.
    sensor : SensorModel or None
        The sensor model (:meth:`SensorModel.of`); None passes the truth through.
    tick, t : int, float
        The tick and its sim time.

    Returns
    -------
    seen : dict of int to list
        The true camera detections (world/state's edges are made from these).
    messages : dict of int to Detections
        What each drone is sent (with its measured ``twist`` when the plant is not kinematic).
    """
    seen, near = model.all_sensed()
    out: dict[int, Detections] = {}
    dynamic = model.dynamics is not None  # a plant with dynamics: each drone's odometry also gives its twist
    for i in model.ids:
        pose = model.poses[i]
        twist = model.twist(i) if dynamic else None
        if sensor is None:
            out[i] = Detections(tick, t, pose, tuple(seen[i]), tuple(near[i]), None, None, twist)
            continue
        captured, neighbors = sensor.camera.measure(i, tick, tuple(seen[i]))
        near_captured, proximity = sensor.proximity.measure(i, tick, tuple(near[i]))
        out[i] = Detections(tick, t, pose, neighbors, proximity, captured, near_captured, twist)
    return seen, out
