"""Each tracked neighbour's world velocity, estimated from its detections, with an error bound.

The filter is a windowed least-squares fit of a constant velocity to the neighbour's world positions
(:mod:`swarm_runtime.control.tracking` places each detection in the world with the own odometry at the
frame's capture) over the last ``window`` seconds of frames, by capture time. For samples ``(t_i, p_i)``,
``i = 1..n``, the slope is ``v^ = sum_i w_i p_i`` with ``w_i = (t_i - t_bar) / S``,
``S = sum_i (t_i - t_bar)^2``, so ``sum w_i = 0`` and ``sum w_i (t_i - t) = 1`` for any t.

The error bound ``e`` at time ``t`` (now) has three parts:

1. Measurement error, deterministic: each ``p_i`` is off by at most ``eps_i`` (the tracker's bound
   ``epsilon0 + epsilon1 range``), so the slope is off by at most ``e_meas = sum_i |w_i| eps_i``.
2. Model error, deterministic given an acceleration bound ``a`` (``accel_max``): writing
   ``p(t_i) = p(t) + v(t) (t_i - t) + q_i`` with ``|q_i| <= a (t - t_i)^2 / 2``, the weights' two sums give
   ``v^ - v(t) = sum_i w_i q_i``, so ``|v^ - v(t)| <= e_model = a sum_i |w_i| (t - t_i)^2 / 2``. This is
   the velocity *now*, so a late frame costs its age here too. ``a = omega_max v_max`` covers a
   neighbour turning at full rate at full speed; a command that jumps faster is not covered, which the
   next part is for.
3. What the fit cannot explain: 3 standard errors of the slope from the residuals,
   ``3 s / sqrt(S)`` with ``s^2`` the residuals' variance per axis (``n - 2`` degrees of freedom).

``e = max(floor, e_meas + e_model + e_fit)``.

The model check: the fit of the last ``RECENT`` frames bounds ``v(now)`` by the same three parts; when its
disc and the window's are apart, the acceleration assumption is broken (a command that jumped), and the
window restarts from those frames. A jump is seen a few frames after it: until then the bound can miss. While the track is young (fewer than ``MIN_SAMPLES``
frames, or frames spanning less than ``MIN_SPAN`` s), or when that sum reaches ``v_max``, the estimate is
the worst case: ``v^ = 0, e = v_max``. Otherwise ``v^`` is projected onto the disc ``|v| <= v_max``, which
every neighbour obeys (a projection onto a convex set holding ``v_j`` only brings ``v^`` closer to it).

Parts 1 and 2 are a guarantee under their assumptions (errors within epsilon, acceleration within a);
part 3 is statistical. The distance rows never use the estimate.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

__all__ = ["MIN_SAMPLES", "MIN_SPAN", "VelocityEstimate", "VelocityEstimator"]

#: Fewer frames than this in the window: the worst case.
MIN_SAMPLES = 4
#: Frames spanning less than this (s): the worst case.
MIN_SPAN = 0.06
#: The model check's short fit: the last this many frames.
RECENT = 5


@dataclass(frozen=True)
class VelocityEstimate:
    """A neighbour's world-frame velocity estimate ``(vx, vy)`` and its error bound ``e`` (m/s).

    ``samples`` is the number of frames fitted (0: the worst case, ``v = 0, e = v_max``).
    """

    vx: float
    vy: float
    e: float
    samples: int = 0


class VelocityEstimator:
    """The windowed least-squares velocity of each neighbour (module text), fed frame by frame.

    Parameters
    ----------
    v_max : float
        The neighbours' speed bound, m/s.
    window : float
        Fit window, s.
    accel_max : float
        The acceleration bound of part 2, m/s^2.
    floor : float
        The smallest bound reported, m/s.
    """

    def __init__(self, v_max: float, window: float, accel_max: float, floor: float) -> None:
        self.v_max, self.window, self.accel_max = float(v_max), float(window), float(accel_max)
        self.floor = float(floor)
        self._samples: dict[int, deque] = {}

    def add(self, neighbor: int, t: float, world: tuple[float, float], eps: float) -> None:
        """One frame of ``neighbor``: captured at time ``t`` (s), world position, its error bound (m).

        A frame no later than the last one kept is ignored (a repeated frame carries nothing new).
        """
        samples = self._samples.setdefault(neighbor, deque())
        if samples and t <= samples[-1][0]:
            return
        samples.append((float(t), float(world[0]), float(world[1]), float(eps)))
        start = t - self.window - 1e-9
        while samples[0][0] < start:  # out of the window for good (frames only get newer)
            samples.popleft()

    def forget(self, neighbor: int) -> None:
        """Drop a neighbour's frames (its track was dropped)."""
        self._samples.pop(neighbor, None)

    def estimate(self, neighbor: int, now: float) -> VelocityEstimate:
        """The estimate of ``neighbor``'s world velocity at time ``now`` (s) and its bound."""
        worst = VelocityEstimate(0.0, 0.0, self.v_max, 0)
        samples = self._samples.get(neighbor)
        if not samples:
            return worst
        start = now - self.window - 1e-9
        while samples and samples[0][0] < start:
            samples.popleft()
        n = len(samples)
        if n < MIN_SAMPLES or samples[-1][0] - samples[0][0] < MIN_SPAN:
            return worst
        frames = list(samples)
        fit = self._fit(frames, now)
        if n > RECENT:
            # The model check: the fit of the last RECENT frames bounds v(now) too; if the two discs are
            # apart, the neighbour's velocity changed faster than accel_max allows: keep only those frames.
            recent = self._fit(frames[-RECENT:], now)
            if (
                recent[2] < self.v_max
                and math.hypot(fit[0] - recent[0], fit[1] - recent[1]) > fit[2] + recent[2]
            ):
                for _ in range(n - RECENT):
                    samples.popleft()
                fit = recent
        vx, vy, e = fit
        if not e < self.v_max:
            return worst
        speed = math.hypot(vx, vy)
        if speed > self.v_max:
            vx, vy = vx * self.v_max / speed, vy * self.v_max / speed
        return VelocityEstimate(vx, vy, max(self.floor, e), len(samples))

    def _fit(self, samples: list, now: float) -> tuple[float, float, float]:
        """The least-squares slope of ``samples`` and its bound ``e_meas + e_model + e_fit`` (module text).

        Sums over times and positions shifted to the last sample (round-off), one pass for the fit and
        one for the two bound sums that need the mean time.
        """
        n = len(samples)
        t0, x0, y0 = samples[-1][0], samples[-1][1], samples[-1][2]
        st = stt = sx = sy = stx = sty = sxx = syy = 0.0
        for ts, xs, ys, _ in samples:
            a, bx, by = ts - t0, xs - x0, ys - y0
            st += a
            stt += a * a
            sx += bx
            sy += by
            stx += a * bx
            sty += a * by
            sxx += bx * bx
            syy += by * by
        t_bar = st / n
        S = stt - st * t_bar
        vx = (stx - t_bar * sx) / S
        vy = (sty - t_bar * sy) / S
        # Residual sum of squares of each axis: S_pp - S v^2.
        ssr = max((sxx - sx * sx / n) - S * vx * vx, 0.0) + max((syy - sy * sy / n) - S * vy * vy, 0.0)
        t_mean = t0 + t_bar
        weighted_eps = weighted_age2 = 0.0
        for ts, _, _, eps in samples:
            w = abs(ts - t_mean)
            weighted_eps += w * eps
            age = now - ts
            weighted_age2 += w * age * age
        e_meas = weighted_eps / S
        e_model = 0.5 * self.accel_max * weighted_age2 / S
        e_fit = 3.0 * math.sqrt(ssr / (2.0 * (n - 2)) / S)
        return vx, vy, e_meas + e_model + e_fit
