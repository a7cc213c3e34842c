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
from dataclasses import dataclass

import numpy as np

from swarm_runtime.control import kernels
from swarm_runtime.control.kernels import warm
from swarm_runtime.control.kernels.tracks import window_fits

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


class _Frames:
    """One neighbour's frames ``(t, x, y, eps)``, oldest first, as the rows ``start:end`` of a float64
    array (what :func:`~swarm_runtime.control.kernels.tracks.window_fits` reads); dropping the oldest frames
    moves ``start``, and the rows are moved to the front when the array is full."""

    __slots__ = ("end", "rows", "start")

    def __init__(self) -> None:
        self.rows = np.empty((32, 4))
        self.start = self.end = 0

    def __len__(self) -> int:
        return self.end - self.start

    def append(self, t: float, x: float, y: float, eps: float) -> None:
        if self.end == self.rows.shape[0]:
            live = self.rows[self.start : self.end]
            if self.start == 0:  # full of live frames: twice the room
                self.rows = np.empty((2 * self.rows.shape[0], 4))
            self.rows[: len(live)] = live.copy()
            self.start, self.end = 0, len(live)
        self.rows[self.end] = (t, x, y, eps)
        self.end += 1

    def first_t(self) -> float:
        return float(self.rows[self.start, 0])

    def last_t(self) -> float:
        return float(self.rows[self.end - 1, 0])

    def drop_before(self, start: float) -> None:
        """Drop the frames captured before ``start`` (s)."""
        rows, i, end = self.rows, self.start, self.end
        while i < end and rows[i, 0] < start:
            i += 1
        self.start = i

    def as_tuples(self) -> list[tuple[float, float, float, float]]:
        return [tuple(r) for r in self.rows[self.start : self.end].tolist()]


class VelocityEstimator:
    """The windowed least-squares velocity of each neighbour (module text), fed frame by frame.

    The fits are :func:`~swarm_runtime.control.kernels.tracks.window_fits` when the kernels are compiled
    (:meth:`_fit`'s arithmetic bit for bit), else :meth:`_fit` itself.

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
        self._samples: dict[int, _Frames] = {}
        self._out = np.empty(6)
        if kernels.COMPILED and "tracks" not in warm.WARM:  # loaded now, not on the first estimated tick
            warm.warm_up(("tracks",))

    def add(self, neighbor: int, t: float, world: tuple[float, float], eps: float) -> None:
        """One frame of ``neighbor``: captured at time ``t`` (s), world position, its error bound (m).

        A frame no later than the last one kept is ignored (a repeated frame carries nothing new).
        """
        samples = self._samples.get(neighbor)
        if samples is None:
            samples = self._samples[neighbor] = _Frames()
        if len(samples) and t <= samples.last_t():
            return
        samples.append(float(t), float(world[0]), float(world[1]), float(eps))
        # Out of the window for good (frames only get newer).
        samples.drop_before(t - self.window - 1e-9)

    def forget(self, neighbor: int) -> None:
        """Drop a neighbour's frames (its track was dropped)."""
        self._samples.pop(neighbor, None)

    def estimate(self, neighbor: int, now: float) -> VelocityEstimate:
        """The estimate of ``neighbor``'s world velocity at time ``now`` (s) and its bound."""
        worst = VelocityEstimate(0.0, 0.0, self.v_max, 0)
        samples = self._samples.get(neighbor)
        if not samples:
            return worst
        samples.drop_before(now - self.window - 1e-9)
        n = len(samples)
        if n < MIN_SAMPLES or samples.last_t() - samples.first_t() < MIN_SPAN:
            return worst
        if kernels.COMPILED:
            out = self._out
            window_fits(samples.rows, samples.start, samples.end, float(now), self.accel_max, RECENT, out)
            fit = (float(out[0]), float(out[1]), float(out[2]))
            recent = (float(out[3]), float(out[4]), float(out[5])) if n > RECENT else None
        else:
            frames = samples.as_tuples()
            fit = self._fit(frames, now)
            recent = self._fit(frames[-RECENT:], now) if n > RECENT else None
        # The model check: the fit of the last RECENT frames bounds v(now) too; if the two discs are
        # apart, the neighbour's velocity changed faster than accel_max allows: keep only those frames.
        if (
            recent is not None
            and recent[2] < self.v_max
            and math.hypot(fit[0] - recent[0], fit[1] - recent[1]) > fit[2] + recent[2]
        ):
            samples.start = samples.end - RECENT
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
