"""The ``[plant]`` table of a scenario: how each simulated drone answers its velocity command.

Absent (or ``kind = "kinematic"``), the world integrates eq. (2) exactly: a drone flies its commanded body
velocity from the instant it is commanded, bit for bit as before plants existed. Otherwise::

    [plant]
    kind = "lag"          # "kinematic" | "lag" | "crazyflow"
    tau_v = 0.3           # s: first-order response of the world-frame velocity to the command (> 0)
    tau_omega = 0.1       # s: of the yaw rate (> 0)
    accel_max = 1.0       # m/s^2: planar acceleration limit (> 0)
    wind = [0.0, 0.0]     # m/s, world frame: a constant drift
    gust_std = 0.0        # m/s: standard deviation of a seeded Ornstein-Uhlenbeck gust per drone (>= 0)
    gust_tau = 1.0        # s: its correlation time (> 0)

    [plant]
    kind = "crazyflow"    # a Crazyflie through the crazyflow library (optional extra `physics`)
    drone = "cf21B_500"   # crazyflow's drone model: cf21B_500, cf2x_L250, cf2x_P250, cf2x_T350
    altitude = 1.0        # m: the height the flight is held at (> 0)

A field of another kind is an error naming it. What the world does with them is
:mod:`swarm_runtime.dynamics`'s docstring.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from swarm_runtime.errors import ScenarioError

from . import fields

__all__ = ["CRAZYFLOW_DRONES", "PLANT_KINDS", "PlantConfig", "parse_plant"]

#: The plants a world can integrate.
PLANT_KINDS = ("kinematic", "lag", "crazyflow")
#: crazyflow 0.4.0's Crazyflie models (``crazyflow.drones.Drone``); hb_x500 is no Crazyflie.
CRAZYFLOW_DRONES = ("cf21B_500", "cf2x_L250", "cf2x_P250", "cf2x_T350")
#: crazyflow's physics rate, Hz (``swarm_runtime.dynamics.crazyflow_plant.PHYSICS_FREQ``): the state
#: controller runs at the world's ``1 / dt``, which must divide it.
CRAZYFLOW_PHYSICS_HZ = 500
#: The fields each kind takes (besides ``kind``).
KIND_FIELDS: dict[str, tuple[str, ...]] = {
    "kinematic": (),
    "lag": ("tau_v", "tau_omega", "accel_max", "wind", "gust_std", "gust_tau"),
    "crazyflow": ("drone", "altitude"),
}
_ALL_FIELDS = ("kind", *dict.fromkeys(f for names in KIND_FIELDS.values() for f in names))


@dataclass(frozen=True)
class PlantConfig:
    """The ``[plant]`` table (see the module docstring for the fields and their defaults)."""

    kind: str = "kinematic"
    tau_v: float = 0.3
    tau_omega: float = 0.1
    accel_max: float = 1.0
    wind: tuple[float, float] = (0.0, 0.0)
    gust_std: float = 0.0
    gust_tau: float = 1.0
    drone: str = "cf21B_500"
    altitude: float = 1.0

    @property
    def kinematic(self) -> bool:
        """Eq. (2) exactly: the world's step is the one it always was, and detections carry no twist."""
        return self.kind == "kinematic"

    def to_map(self) -> dict[str, Any]:
        """The table as the TOML structure: ``kind`` and every field of that kind."""
        out: dict[str, Any] = {"kind": self.kind}
        for name in KIND_FIELDS[self.kind]:
            value = getattr(self, name)
            out[name] = [float(v) for v in value] if isinstance(value, tuple) else value
        return out


def parse_plant(value: Any, dt: float) -> PlantConfig:
    """Validate a ``[plant]`` table (``dt``: the scenario's tick, which crazyflow's rate must be a divisor
    of).

    Raises
    ------
    ScenarioError
        Naming the first bad field (``plant.tau_v``, ``plant.kind``, ``plant.drone``...), including a field
        that belongs to another kind.
    """
    table: Mapping[str, Any] = fields.table(value, "plant", _ALL_FIELDS)
    kind = fields.choice(table.get("kind", "kinematic"), "plant.kind", PLANT_KINDS)
    for key in table:
        if key != "kind" and key not in KIND_FIELDS[kind]:
            owners = [k for k, names in KIND_FIELDS.items() if key in names]
            raise ScenarioError(f"plant.{key}", f"applies to kind = {' / '.join(owners)} only, not {kind!r}")
    kwargs: dict[str, Any] = {"kind": kind}
    for key in ("tau_v", "tau_omega", "accel_max", "gust_tau", "altitude"):
        if key in table:
            kwargs[key] = fields.positive(
                table[key], f"plant.{key}", " s" if key.startswith(("tau", "gust")) else ""
            )
    if "gust_std" in table:
        kwargs["gust_std"] = fields.non_negative(table["gust_std"], "plant.gust_std", " m/s")
    if "wind" in table:
        kwargs["wind"] = fields.vector(table["wind"], "plant.wind", 2, "a world-frame velocity [vx, vy]")
    if "drone" in table:
        kwargs["drone"] = fields.choice(table["drone"], "plant.drone", CRAZYFLOW_DRONES)
    if kind == "crazyflow":
        hz = round(1.0 / dt)
        if hz < 1 or abs(hz * dt - 1.0) > 1e-9 or CRAZYFLOW_PHYSICS_HZ % hz:
            raise ScenarioError(
                "plant.kind",
                f"crazyflow runs its controller at 1 / dt, which must divide {CRAZYFLOW_PHYSICS_HZ} Hz; "
                f"dt = {dt} s does not (0.02 does)",
            )
    return PlantConfig(**kwargs)
