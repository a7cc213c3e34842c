"""The Gaussian density's range-limited Voronoi cell (eqs. 12-13) as one compiled kernel.

:func:`gaussian_cell_moments` is ``coverage.cell_pieces`` followed by ``coverage._gaussian_moments``: the
cell and its fan from :mod:`.cell`, the panel counts, the composite tensor Gauss-Legendre rules
(``_composite_rule``, ``_triangle_rule``, ``_sector_rule``), every node's point and weight elementwise as
numpy computes them, and the four sums in numpy's pairwise order over the nodes in numpy's order (the
triangles' then the sectors', each piece's grid in C order), so the moments are numpy's bit for bit
(``tests/test_kernels.py``). numpy's float64 ``sin`` / ``cos`` / ``exp`` / ``arctan2`` / ``hypot`` are the C
library's on this CPU (AVX2): checked on 800,000 values each (``docs/explanation/compiled-kernels.md``).
"""

from __future__ import annotations

import math

import numpy as np

from swarm_runtime.control.kernels import njit
from swarm_runtime.control.kernels.cell import _fan, _pairwise, _voronoi


@njit
def _rule(panels: int, nodes: np.ndarray, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``coverage._composite_rule``: ``((k + u) / panels)`` and ``w / panels``, panel-major."""
    order = nodes.shape[0]
    q = np.empty(panels * order)
    w = np.empty(panels * order)
    for k in range(panels):
        for i in range(order):
            q[k * order + i] = (float(k) + nodes[i]) / panels
            w[k * order + i] = weights[i] / panels
    return q, w


@njit
def gaussian_cell_moments(
    px: float,
    py: float,
    neighbors: np.ndarray,
    bounds: np.ndarray,
    r: float,
    mean_x: float,
    mean_y: float,
    sigma: float,
    inv2s2: float,
    nodes: np.ndarray,
    weights: np.ndarray,
    panel_sigmas: float,
    panel_angle: float,
    max_panels: int,
) -> tuple[bool, float, float, float, float]:
    """Mass, first moment about the drone and polar second moment of the Gaussian density over the
    drone's range-limited Voronoi cell; ``(False, 0, 0, 0, 0)`` when the polygon is empty.

    ``inv2s2`` is ``1.0 / (2.0 * sigma ** 2)`` (computed in Python by the caller); ``nodes`` and
    ``weights`` the Gauss-Legendre rule on [0, 1] (``coverage._U``, ``coverage._W``); the panel constants
    are ``coverage``'s.
    """
    polygon, count = _voronoi(px, py, neighbors, bounds)
    if count == 0:
        return False, 0.0, 0.0, 0.0, 0.0
    segs = np.empty((3 * count, 4))
    sectors = np.empty((3 * count + 1, 2))
    n_tri, n_sec = _fan(px, py, polygon, count, r, segs, sectors)
    cx, cy = mean_x - px, mean_y - py
    reach = angle = span = 0.0
    cross = np.empty(n_tri)
    if n_tri > 0:
        reach_a = reach_b = -math.inf
        angle = span = -math.inf
        for k in range(n_tri):
            ax, ay, bx, by = segs[k, 0], segs[k, 1], segs[k, 2], segs[k, 3]
            cross[k] = ax * by - ay * bx
            reach_a = max(reach_a, 0.0 + ax * ax + ay * ay)
            reach_b = max(reach_b, 0.0 + bx * bx + by * by)
            angle = max(angle, abs(math.atan2(cross[k], 0.0 + ax * bx + ay * by)))
            span = max(span, math.hypot(bx - ax, by - ay))
        reach = math.sqrt(reach_a if reach_a >= reach_b else reach_b)
    if n_sec > 0:
        reach = r
        widest = -math.inf
        for k in range(n_sec):
            widest = max(widest, sectors[k, 1])
        angle = angle if angle >= widest else widest
        span = span if span >= widest * r else widest * r
    n_rad = min(max_panels, max(1, math.ceil(reach / (panel_sigmas * sigma))))
    n_ang = min(max_panels, max(1, math.ceil(angle / panel_angle), math.ceil(span / (panel_sigmas * sigma))))
    uq, uw = _rule(n_rad, nodes, weights)
    vq, vw = _rule(n_ang, nodes, weights)
    nu, nv = uq.shape[0], vq.shape[0]
    grid = nu * nv
    total = (n_tri + n_sec) * grid
    if total == 0:
        return True, 0.0, 0.0, 0.0, 0.0
    xs, ys, ws = np.empty(total), np.empty(total), np.empty(total)
    at = 0
    for k in range(n_tri):  # Duffy: q = u (a + v (b - a)), weight (uw vw) u cross(a, b)
        ax, ay = segs[k, 0], segs[k, 1]
        ex, ey = segs[k, 2] - ax, segs[k, 3] - ay
        for i in range(nu):
            u = uq[i]
            for j in range(nv):
                v = vq[j]
                xs[at] = u * (ax + v * ex)
                ys[at] = u * (ay + v * ey)
                ws[at] = (uw[i] * vw[j]) * u * cross[k]
                at += 1
    for k in range(n_sec):  # polar: rho = u r, theta = theta0 + v sweep, weight (uw vw) rho r sweep
        theta0, sweep = sectors[k, 0], sectors[k, 1]
        for i in range(nu):
            rho = uq[i] * r
            for j in range(nv):
                theta = theta0 + vq[j] * sweep
                xs[at] = rho * math.cos(theta)
                ys[at] = rho * math.sin(theta)
                ws[at] = (uw[i] * vw[j]) * (rho * r) * sweep
                at += 1
    m0, m1, m2, m3 = np.empty(total), np.empty(total), np.empty(total), np.empty(total)
    for n in range(total):
        x, y = xs[n], ys[n]
        dx, dy = x - cx, y - cy
        wphi = ws[n] * math.exp(-(dx * dx + dy * dy) * inv2s2)
        m0[n] = wphi
        m1[n] = wphi * x
        m2[n] = wphi * y
        m3[n] = wphi * (x * x + y * y)
    return (
        True,
        0.0 + _pairwise(m0, 0, total),
        0.0 + _pairwise(m1, 0, total),
        0.0 + _pairwise(m2, 0, total),
        0.0 + _pairwise(m3, 0, total),
    )
