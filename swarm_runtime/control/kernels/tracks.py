"""The velocity estimator's least-squares fits (``estimator.VelocityEstimator._fit``) compiled, bit for bit.

A neighbour's frames are kept as rows ``(t, x, y, eps)`` of a float64 array (the estimator's window is
the rows ``start:end``). :func:`window_fits` computes the fit of the whole window and, when it holds more
than ``recent`` frames, the fit of the last ``recent`` (the model check's), each exactly as ``_fit`` does:
the same sums over the same frames in the same order, the same expressions with Python's left-to-right
evaluation (``S * vx * vx`` is ``(S * vx) * vx``), ``max(a, 0.0)`` as Python's (``a`` unless ``0.0 > a``),
``math.sqrt`` the C library's (as CPython's). The model check itself (a ``math.hypot``, whose CPython
implementation is not the C library's) stays in Python. ``tests/test_kernels_tracks.py`` checks the fits
bit for bit against ``_fit``.
"""

from __future__ import annotations

import math

import numpy as np

from swarm_runtime.control.kernels import njit


@njit
def _fit_rows(
    frames: np.ndarray, lo: int, hi: int, now: float, accel_max: float, out: np.ndarray, at: int
) -> None:
    """``_fit`` of the rows ``lo:hi`` into ``out[at:at + 3]`` (vx, vy, e)."""
    n = hi - lo
    t0, x0, y0 = frames[hi - 1, 0], frames[hi - 1, 1], frames[hi - 1, 2]
    st = stt = sx = sy = stx = sty = sxx = syy = 0.0
    for i in range(lo, hi):
        a, bx, by = frames[i, 0] - t0, frames[i, 1] - x0, frames[i, 2] - y0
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
    # Python's max(r, 0.0): r unless 0.0 > r (that is r < 0.0; NaN stays).
    rx = (sxx - sx * sx / n) - S * vx * vx
    if rx < 0.0:
        rx = 0.0
    ry = (syy - sy * sy / n) - S * vy * vy
    if ry < 0.0:
        ry = 0.0
    ssr = rx + ry
    t_mean = t0 + t_bar
    weighted_eps = weighted_age2 = 0.0
    for i in range(lo, hi):
        ts = frames[i, 0]
        w = abs(ts - t_mean)
        weighted_eps += w * frames[i, 3]
        age = now - ts
        weighted_age2 += w * age * age
    e_meas = weighted_eps / S
    e_model = 0.5 * accel_max * weighted_age2 / S
    e_fit = 3.0 * math.sqrt(ssr / (2.0 * (n - 2)) / S)
    out[at] = vx
    out[at + 1] = vy
    out[at + 2] = e_meas + e_model + e_fit


@njit
def window_fits(
    frames: np.ndarray, start: int, end: int, now: float, accel_max: float, recent: int, out: np.ndarray
) -> None:
    """The fit of the rows ``start:end`` into ``out[0:3]`` and, when there are more than ``recent`` of
    them, the fit of the last ``recent`` into ``out[3:6]`` (module text)."""
    _fit_rows(frames, start, end, now, accel_max, out, 0)
    if end - start > recent:
        _fit_rows(frames, end - recent, end, now, accel_max, out, 3)
