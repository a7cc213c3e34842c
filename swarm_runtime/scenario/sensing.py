"""The ``[sensor]`` table of a scenario: how noisy, lossy and late each drone's sensors are.

Absent, the world senses perfectly (the paper's mocap-derived detections, bit for bit). Present, it has one
sub-table per sensor, every field optional (the defaults are a perfect sensor)::

    [sensor.camera]              # the FOV camera (detections' "neighbors")
    bearing_std_deg = 0.5        # bearing noise, standard deviation, degrees (>= 0)
    range_std = 0.02             # range noise, standard deviation, a fraction of the range (>= 0)
    p_detect = 0.98              # probability that a neighbour in view is detected in a frame, at 0 m
    p_detect_far = 0.9           # ... at the sensor's range (linear in between); default p_detect
    latency_ticks = 1            # a frame reaches the drone this many ticks after it was captured (>= 0)
    period_ticks = 1             # a new frame every k ticks (>= 1)

    [sensor.proximity]           # the all-round proximity sensor (detections' "proximity"), same fields

What the world does with them is :mod:`world_server.sensor`'s docstring.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from swarm_runtime.errors import ScenarioError

from . import fields

__all__ = ["SENSOR_CHANNELS", "SensorChannel", "SensorConfig", "parse_sensor"]

#: The sensors a ``[sensor]`` table may describe.
SENSOR_CHANNELS = ("camera", "proximity")
#: Largest latency or period, ticks.
MAX_TICKS = 100_000
_CHANNEL_FIELDS = (
    "bearing_std_deg",
    "range_std",
    "p_detect",
    "p_detect_far",
    "latency_ticks",
    "period_ticks",
)


@dataclass(frozen=True)
class SensorChannel:
    """The error model of one sensor (camera or proximity).

    Parameters
    ----------
    bearing_std_deg : float
        Standard deviation of the bearing noise, degrees.
    range_std : float
        Standard deviation of the range noise as a fraction of the true range (0.02: 2 %).
    p_detect : float
        Probability, per neighbour and frame, that a neighbour the sensor covers is detected, at range 0.
    p_detect_far : float
        The same at the sensor's range; linear in the range in between.
    latency_ticks : int
        Ticks between a frame's capture and its delivery.
    period_ticks : int
        A new frame every ``period_ticks`` ticks (captured at ticks 0, k, 2k, ...).
    """

    bearing_std_deg: float = 0.0
    range_std: float = 0.0
    p_detect: float = 1.0
    p_detect_far: float = 1.0
    latency_ticks: int = 0
    period_ticks: int = 1

    @property
    def noiseless(self) -> bool:
        """No bearing or range noise: measured positions are the true ones, bit for bit."""
        return self.bearing_std_deg == 0.0 and self.range_std == 0.0

    @property
    def timed(self) -> bool:
        """Frames are late or not taken every tick: detections say when theirs was captured."""
        return self.latency_ticks > 0 or self.period_ticks > 1

    @property
    def perfect(self) -> bool:
        """Every neighbour in reach, exactly, every tick, at once (the world passes the truth through)."""
        return self.noiseless and not self.timed and self.p_detect == 1.0 and self.p_detect_far == 1.0

    def to_map(self) -> dict[str, Any]:
        """The channel as its TOML table (every field)."""
        return {name: getattr(self, name) for name in _CHANNEL_FIELDS}


@dataclass(frozen=True)
class SensorConfig:
    """The ``[sensor]`` table: the camera's and the proximity sensor's error models."""

    camera: SensorChannel = SensorChannel()
    proximity: SensorChannel = SensorChannel()

    @property
    def perfect(self) -> bool:
        """Both sensors perfect: the run senses exactly as without a ``[sensor]`` table."""
        return self.camera.perfect and self.proximity.perfect

    def to_map(self) -> dict[str, Any]:
        """The table as the TOML structure (every field of both sensors)."""
        return {"camera": self.camera.to_map(), "proximity": self.proximity.to_map()}


def _probability(value: Any, name: str) -> float:
    p = fields.number(value, name)
    if not 0.0 <= p <= 1.0:
        raise ScenarioError(name, f"must be a probability in [0, 1], got {fields.show(value)}")
    return p


def _ticks(value: Any, name: str, minimum: int) -> int:
    ticks = fields.integer(value, name, minimum)
    if ticks > MAX_TICKS:  # the world holds the frames in flight: bound them
        raise ScenarioError(name, f"must be <= {MAX_TICKS} ticks, got {ticks}")
    return ticks


def _parse_channel(value: Any, prefix: str) -> SensorChannel:
    table = fields.table(value, prefix, _CHANNEL_FIELDS)
    p_detect = _probability(table.get("p_detect", 1.0), f"{prefix}.p_detect")
    return SensorChannel(
        bearing_std_deg=fields.non_negative(
            table.get("bearing_std_deg", 0.0), f"{prefix}.bearing_std_deg", " deg"
        ),
        range_std=fields.non_negative(table.get("range_std", 0.0), f"{prefix}.range_std"),
        p_detect=p_detect,
        p_detect_far=_probability(table.get("p_detect_far", p_detect), f"{prefix}.p_detect_far"),
        latency_ticks=_ticks(table.get("latency_ticks", 0), f"{prefix}.latency_ticks", 0),
        period_ticks=_ticks(table.get("period_ticks", 1), f"{prefix}.period_ticks", 1),
    )


def parse_sensor(value: Any) -> SensorConfig:
    """Validate a ``[sensor]`` table.

    Raises
    ------
    ScenarioError
        Naming the first bad field (``sensor.camera.p_detect``, ``sensor.lidar``...).
    """
    table: Mapping[str, Any] = fields.table(value, "sensor", SENSOR_CHANNELS)
    return SensorConfig(
        **{name: _parse_channel(table[name], f"sensor.{name}") for name in SENSOR_CHANNELS if name in table}
    )
