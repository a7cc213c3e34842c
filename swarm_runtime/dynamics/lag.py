"""A velocity-tracking drone: a first-order lag of its velocity and yaw rate, with an acceleration limit,
wind and seeded gusts. Pure (numpy only): the world, the in-process engine and the fake vehicles use it.

The model, per drone, in the world frame (``v`` the velocity the drone flies relative to the air, ``omega``
its yaw rate, ``u`` / ``w`` the commanded velocity and yaw rate)::

    v'     = (u - v) / tau_v,       |v'| <= accel_max      (planar)
    omega' = (w - omega) / tau_omega
    p'     = v + wind + g,          theta' = omega
    g'     = -g / gust_tau + gust_std sqrt(2 / gust_tau) xi    (Ornstein-Uhlenbeck, xi white noise)

Discretisation over one tick ``dt``, the command held (zero-order hold), with ``a = exp(-dt / tau)``:

- **Lag** (:func:`lag_step`): the exact solution ``v(dt) = u + a (v0 - u)``, whose displacement is
  ``dt u + tau (1 - a) (v0 - u)``. When the velocity change ``v(dt) - v0`` exceeds ``accel_max dt`` in norm,
  the change is clipped to that length along its own direction and the tick is flown at that constant
  acceleration (the saturated drone): displacement ``dt (v0 + v1) / 2``, exact for a constant
  acceleration. So position and velocity always come from one continuous velocity path.
- **Yaw** (:func:`lag_step` in one dimension, no limit): ``omega1 = w + a (omega0 - w)``,
  ``theta1 = theta0 + dt w + tau_omega (1 - a) (omega0 - w)``.
- **Gust** (:func:`gust_step`): the OU process's exact transition, ``g1 = e g0 + gust_std sqrt(1 - e^2) z``
  with ``e = exp(-dt / gust_tau)`` and z standard normal, started from its stationary law; the tick's
  displacement takes the mean of ``g0`` and ``g1`` (trapezoid). Wind is constant: ``dt wind``.

A body-frame command ``(vx, vy, omega)`` (what an agent sends) is turned into the world-frame target ``u``
with the yaw at the start of the tick (what an autopilot's velocity loop does with a body setpoint, held
for the tick). The drone's measured twist (what odometry gives, the detections' ``twist``) is its
velocity over the ground, ``v + wind + g``, in its body frame, and its yaw rate.

Randomness: one generator per drone, ``numpy.random.default_rng([seed, drone, GUST_STREAM])`` (the sensor
model's streams are 0 and 1), two normals a tick, only when ``gust_std > 0``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, MutableMapping, Sequence
from dataclasses import dataclass

import numpy as np

from swarm_runtime.errors import SwarmError

__all__ = ["GUST_STREAM", "LagParams", "LagPlant", "gust_step", "lag_step"]

#: The seed stream of the gusts: ``np.random.default_rng([seed, drone, GUST_STREAM])``.
GUST_STREAM = 2

Pose = tuple[float, float, float]
Command3 = tuple[float, float, float]


@dataclass(frozen=True)
class LagParams:
    """A lag plant's parameters (the ``[plant]`` table's lag fields).

    Parameters
    ----------
    tau_v : float
        Time constant of the world-frame velocity's response to the command, s (> 0).
    tau_omega : float
        Time constant of the yaw rate's, s (> 0).
    accel_max : float
        Planar acceleration limit, m/s^2 (> 0; ``math.inf`` for none).
    wind : (float, float)
        Constant world-frame drift, m/s.
    gust_std : float
        Stationary standard deviation of each gust component, m/s (>= 0; 0 draws nothing).
    gust_tau : float
        Correlation time of the gusts, s (> 0).
    """

    tau_v: float = 0.3
    tau_omega: float = 0.1
    accel_max: float = 1.0
    wind: tuple[float, float] = (0.0, 0.0)
    gust_std: float = 0.0
    gust_tau: float = 1.0

    def __post_init__(self) -> None:
        for name in ("tau_v", "tau_omega", "accel_max", "gust_tau"):
            if not getattr(self, name) > 0.0:
                raise SwarmError(f"{name} must be > 0, got {getattr(self, name)}")
        if not self.gust_std >= 0.0:
            raise SwarmError(f"gust_std must be >= 0, got {self.gust_std}")


def lag_step(
    v: Sequence[float], u: Sequence[float], dt: float, tau: float, accel_max: float = math.inf
) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """One tick of the first-order lag ``v' = (u - v) / tau`` with ``u`` held, the change of ``v`` limited to
    ``accel_max dt`` in norm (the module docstring's scheme).

    Parameters
    ----------
    v : sequence of float
        Velocity at the start of the tick (any dimension: planar, 3-D, or a yaw rate alone).
    u : sequence of float
        The commanded velocity, same dimension.
    dt : float
        Tick, s.
    tau : float
        Time constant, s (> 0).
    accel_max : float
        Limit on the norm of the acceleration, ``math.inf`` for none.

    Returns
    -------
    velocity : tuple of float
        Velocity at the end of the tick.
    displacement : tuple of float
        The integral of the velocity over the tick.
    """
    a = math.exp(-dt / tau)
    lagged = [ui + a * (vi - ui) for vi, ui in zip(v, u, strict=True)]
    change = math.sqrt(sum((li - vi) ** 2 for li, vi in zip(lagged, v, strict=True)))
    limit = accel_max * dt
    if change <= limit:
        c = tau * (1.0 - a)
        return tuple(lagged), tuple(dt * ui + c * (vi - ui) for vi, ui in zip(v, u, strict=True))
    s = limit / change
    v1 = tuple(vi + s * (li - vi) for vi, li in zip(v, lagged, strict=True))
    return v1, tuple(0.5 * dt * (vi + wi) for vi, wi in zip(v, v1, strict=True))


def gust_step(g: Sequence[float], z: Sequence[float], dt: float, std: float, tau: float) -> tuple[float, ...]:
    """The exact transition of the Ornstein-Uhlenbeck gust over ``dt``: ``e g + std sqrt(1 - e^2) z`` with
    ``e = exp(-dt / tau)``, ``z`` standard normal draws (one per component)."""
    e = math.exp(-dt / tau)
    k = std * math.sqrt(1.0 - e * e)
    return tuple(e * gi + k * zi for gi, zi in zip(g, z, strict=True))


def wrap_angle(theta: float) -> float:
    """``theta`` in (-pi, pi] (:func:`swarm_runtime.control.frames.wrap_angle`'s arithmetic: the package
    imports nothing of the controller's)."""
    wrapped = math.remainder(theta, 2.0 * math.pi)
    return math.pi if wrapped == -math.pi else wrapped


class LagPlant:
    """Every drone of a run flown through the lag model (see the module docstring).

    Parameters
    ----------
    params : LagParams
        The plant.
    poses : mapping of int to (x, y, theta)
        Drone ids and their initial poses (the drones start at rest; the gusts from their stationary law).
    dt : float
        The world's tick, s.
    seed : int
        The run's seed (gusts only).
    """

    def __init__(self, params: LagParams, poses: Mapping[int, Pose], dt: float, seed: int) -> None:
        self.params = params
        self.dt = dt
        self.ids = tuple(poses)
        self._vel: dict[int, tuple[float, float]] = dict.fromkeys(self.ids, (0.0, 0.0))
        self._omega: dict[int, float] = dict.fromkeys(self.ids, 0.0)
        self._gusty = params.gust_std > 0.0
        self._rng: dict[int, np.random.Generator] = {}
        self._gust: dict[int, tuple[float, float]] = dict.fromkeys(self.ids, (0.0, 0.0))
        if self._gusty:
            for i in self.ids:
                self._rng[i] = np.random.default_rng([seed, i, GUST_STREAM])
                z = self._rng[i].standard_normal(2).tolist()
                self._gust[i] = (params.gust_std * z[0], params.gust_std * z[1])
        self._a_omega = math.exp(-dt / params.tau_omega)

    def twist(self, drone_id: int, theta: float) -> Command3:
        """The drone's measured twist ``(vx, vy, omega)``: its velocity over the ground in its body frame
        (heading ``theta``), and its yaw rate."""
        vx, vy = self._vel[drone_id]
        gx, gy = self._gust[drone_id]
        wx, wy = self.params.wind
        gvx, gvy = vx + wx + gx, vy + wy + gy
        c, s = math.cos(theta), math.sin(theta)
        return (c * gvx + s * gvy, -s * gvx + c * gvy, self._omega[drone_id])

    def step(self, poses: MutableMapping[int, Pose], commands: Mapping[int, Command3]) -> None:
        """Advance every drone of ``poses`` by one tick under its body command (missing: hover, i.e. a zero
        target); ``poses`` is updated in place (a non-finite result is refused, as eq. 2's step does)."""
        p, dt = self.params, self.dt
        wx, wy = p.wind
        for i in self.ids:
            x, y, theta = poses[i]
            bx, by, w = commands.get(i, (0.0, 0.0, 0.0))
            c, s = math.cos(theta), math.sin(theta)
            target = (c * bx - s * by, s * bx + c * by)
            v1, (dx, dy) = lag_step(self._vel[i], target, dt, p.tau_v, p.accel_max)
            omega0 = self._omega[i]
            omega1 = w + self._a_omega * (omega0 - w)
            dtheta = dt * w + p.tau_omega * (1.0 - self._a_omega) * (omega0 - w)
            dx, dy = dx + dt * wx, dy + dt * wy
            if self._gusty:
                g0 = self._gust[i]
                g1 = gust_step(g0, self._rng[i].standard_normal(2).tolist(), dt, p.gust_std, p.gust_tau)
                dx += 0.5 * dt * (g0[0] + g1[0])
                dy += 0.5 * dt * (g0[1] + g1[1])
                self._gust[i] = (g1[0], g1[1])
            pose = (x + dx, y + dy, wrap_angle(theta + dtheta))
            if all(math.isfinite(q) for q in (*pose, *v1, omega1)):
                poses[i] = pose
                self._vel[i] = (v1[0], v1[1])
                self._omega[i] = omega1

    def velocities(self) -> Iterable[tuple[int, tuple[float, float], float]]:
        """``(id, world-frame air velocity, yaw rate)`` of every drone (for tests and plots)."""
        return ((i, self._vel[i], self._omega[i]) for i in self.ids)
