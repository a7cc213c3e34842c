"""The fake vehicle's own position estimate: true position plus a bias that drifts unless aided.

A real EKF aided by GNSS or by fused vision stays near the truth; without an aiding source in the air it
dead-reckons and drifts, and after ``noaid_timeout`` (PX4's EKF2_NOAID_TOUT, 5 s) it declares its
position invalid. Here:

- ``aiding = "gnss"``: always aided (the fake has GPS); the bias is zero.
- ``aiding = "vision"``: aided while a vision pose was fused within :data:`FRESH` s. Each fused pose pulls
  the estimate towards the measurement (``gain`` per pose: the estimate follows what the mocap says).
  Unaided in the air, the bias velocity is a seeded random walk started at ``drift_rate`` m/s in a random
  horizontal direction, and the bias position integrates it; on the ground the estimate holds still
  (PX4 fuses zero velocity when landed) but stays invalid until vision arrives.

The vehicle flies on its estimate: a velocity held in its estimate moves it, truly, by minus the bias
velocity (see :class:`~swarm_runtime.hardware.fake.model.VehicleModel`).
"""

from __future__ import annotations

import math
import random

__all__ = ["FRESH", "Estimator"]

#: s after a fused vision pose during which the estimate counts as aided (no drift).
FRESH = 0.5


class Estimator:
    """The bias of a vehicle's estimate (NED, m and m/s).

    Parameters
    ----------
    aiding : str
        ``"gnss"`` or ``"vision"``.
    seed : int
        Seed of its random walk.
    drift_rate : float
        m/s of the initial unaided bias velocity.
    walk : float
        m/s per sqrt(s) of the bias velocity's random walk.
    gain : float
        Fraction of the innovation each fused pose removes.
    noaid_timeout : float
        s unaided before the position is invalid.
    """

    def __init__(
        self,
        aiding: str = "gnss",
        *,
        seed: int = 0,
        drift_rate: float = 0.03,
        walk: float = 0.01,
        gain: float = 0.5,
        noaid_timeout: float = 5.0,
    ) -> None:
        if aiding not in ("gnss", "vision"):
            raise ValueError(f"aiding must be 'gnss' or 'vision', got {aiding!r}")
        self.aiding = aiding
        self.walk = walk
        self.gain = gain
        self.noaid_timeout = noaid_timeout
        self._rng = random.Random(seed)
        heading = self._rng.uniform(-math.pi, math.pi)
        self._initial_drift = (drift_rate * math.cos(heading), drift_rate * math.sin(heading), 0.0)
        self.bias = [0.0, 0.0, 0.0]
        self.bias_velocity = [0.0, 0.0, 0.0]
        self.last_fused = -math.inf
        self.fused = 0
        self._drifting = False

    def aided(self, now: float) -> bool:
        """Whether an aiding source holds the estimate now."""
        return self.aiding == "gnss" or now - self.last_fused < FRESH

    def valid(self, now: float) -> bool:
        """Whether the local position (and velocity) estimate is valid now."""
        return self.aiding == "gnss" or now - self.last_fused < self.noaid_timeout

    def fuse(
        self,
        measured: tuple[float, float, float],
        true: tuple[float, float, float],
        now: float,
        axes: tuple[bool, bool, bool] = (True, True, True),
    ) -> None:
        """Fuse one vision position (NED) on ``axes``: the estimate moves ``gain`` of the way to it."""
        for i in (i for i in range(3) if axes[i]):
            estimate = true[i] + self.bias[i]
            self.bias[i] += self.gain * (measured[i] - estimate)
            self.bias_velocity[i] *= 1.0 - self.gain
        self.last_fused = now
        self.fused += 1
        self._drifting = False

    def step(self, dt: float, now: float, airborne: bool) -> None:
        """Let the bias drift for ``dt`` s if unaided in the air."""
        if self.aided(now) or not airborne:
            if self.aiding == "gnss":
                self.bias = [0.0, 0.0, 0.0]
                self.bias_velocity = [0.0, 0.0, 0.0]
            return
        if not self._drifting:  # the dead reckoning starts: a fresh heading error
            self._drifting = True
            self.bias_velocity = [b + d for b, d in zip(self.bias_velocity, self._initial_drift, strict=True)]
        step = self.walk * math.sqrt(dt)
        for i in range(2):
            self.bias_velocity[i] += self._rng.gauss(0.0, step)
        for i in range(3):
            self.bias[i] += self.bias_velocity[i] * dt
