"""The fake vehicle's velocity response: the world's own lag model (:func:`swarm_runtime.dynamics.lag.lag_step`).

One lag model serves the world's ``[plant] kind = "lag"`` and the fake vehicles, so that a rehearsal flies the
same response the simulation does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from swarm_runtime.dynamics.lag import lag_step

__all__ = ["VelocityLag"]


@dataclass(frozen=True)
class VelocityLag:
    """``dv/dt = (v_cmd - v) / tau``, the change of ``v`` limited to ``accel_limit * dt`` in norm.

    Parameters
    ----------
    tau : float
        Time constant, s (> 0).
    accel_limit : float
        Largest acceleration, m/s^2 (``inf``: none).
    """

    tau: float = 0.15
    accel_limit: float = math.inf

    def step(self, velocity: tuple[float, ...], command: tuple[float, ...], dt: float) -> tuple[float, ...]:
        """The velocity ``dt`` s later under ``command`` held (exact for the lag, then limited)."""
        return lag_step(velocity, command, dt, self.tau, self.accel_limit)[0]
