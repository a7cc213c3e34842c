"""The plants a simulated world can fly its drones through: how a drone answers a velocity command.

Pure (no Zenoh, no files): the world (:class:`world_server.model.WorldModel`), the in-process engine
(through the same model) and the fake vehicles use these. The scenario's ``[plant]`` table
(:mod:`swarm_runtime.scenario.plant`) picks one:

- ``kinematic`` (the default): eq. (2) exactly, the world's own step (no plant object: :func:`build_plant`
  returns None and the world does what it always did);
- ``lag``: :class:`~.lag.LagPlant`, a first-order lag of the world-frame velocity and the yaw rate with an
  acceleration limit, wind and seeded gusts (:mod:`.lag`'s docstring has the model and its exact
  discretisation);
- ``crazyflow``: :class:`~.crazyflow_plant.CrazyflowPlant`, a Crazyflie simulated by the crazyflow library
  (optional extra ``physics``).

A plant keeps each drone's velocity state, updates the world's poses in place each tick
(:meth:`DronePlant.step`) and says what the drone's odometry measures (:meth:`DronePlant.twist`).
"""

from __future__ import annotations

from collections.abc import Mapping, MutableMapping
from typing import TYPE_CHECKING, Protocol

from .crazyflow_plant import PlantError
from .lag import GUST_STREAM, Command3, LagParams, LagPlant, Pose, gust_step, lag_step

if TYPE_CHECKING:
    from swarm_runtime.scenario.plant import PlantConfig

__all__ = [
    "GUST_STREAM",
    "DronePlant",
    "LagParams",
    "LagPlant",
    "PlantError",
    "build_plant",
    "gust_step",
    "lag_step",
]


class DronePlant(Protocol):
    """What the world integrates its drones through (when the plant is not kinematic)."""

    def step(self, poses: MutableMapping[int, Pose], commands: Mapping[int, Command3]) -> None:
        """Fly every drone one tick under its body command (missing: hover), updating ``poses``."""
        ...

    def twist(self, drone_id: int, theta: float) -> Command3:
        """The drone's measured body-frame velocity ``(vx, vy, omega)`` (its heading is ``theta``)."""
        ...


def build_plant(
    config: PlantConfig | None, poses: Mapping[int, Pose], dt: float, seed: int
) -> DronePlant | None:
    """The plant of a scenario's ``[plant]`` table, at the drones' initial ``poses``; None for kinematic.

    Raises
    ------
    swarm_runtime.dynamics.crazyflow_plant.PlantError
        For crazyflow, when the library is missing or cannot be loaded in this process.
    """
    if config is None or config.kind == "kinematic":
        return None
    if config.kind == "lag":
        params = LagParams(
            tau_v=config.tau_v,
            tau_omega=config.tau_omega,
            accel_max=config.accel_max,
            wind=tuple(config.wind),  # type: ignore[arg-type]
            gust_std=config.gust_std,
            gust_tau=config.gust_tau,
        )
        return LagPlant(params, poses, dt, seed)
    if config.kind == "crazyflow":
        from .crazyflow_plant import CrazyflowPlant  # noqa: PLC0415 - jax and crazyflow only for this plant

        return CrazyflowPlant(config.drone, config.altitude, poses, dt, seed)
    raise ValueError(f"unknown plant kind {config.kind!r}")
