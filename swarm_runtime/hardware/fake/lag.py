"""The fake vehicle's velocity response: a first-order lag with an acceleration limit.

Kept alone and pure on purpose: the world's plant has the same idea (``swarm_runtime/dynamics/lag.py``),
and one of the two is meant to replace the other at merge.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["VelocityLag"]


@dataclass(frozen=True)
class VelocityLag:
    """``dv/dt = (v_cmd - v) / tau``, each component's change limited to ``accel_limit * dt``.

    Parameters
    ----------
    tau : float
        Time constant, s (> 0).
    accel_limit : float
        Largest acceleration, m/s^2 per component (``inf``: none).
    """

    tau: float = 0.15
    accel_limit: float = math.inf

    def step(self, velocity: tuple[float, ...], command: tuple[float, ...], dt: float) -> tuple[float, ...]:
        """The velocity ``dt`` s later under ``command`` (exact for the lag, then clipped)."""
        k = 1.0 - math.exp(-dt / self.tau) if dt > 0.0 else 0.0
        most = self.accel_limit * dt
        out = []
        for v, c in zip(velocity, command, strict=True):
            dv = (c - v) * k
            out.append(v + max(-most, min(most, dv)))
        return tuple(out)
