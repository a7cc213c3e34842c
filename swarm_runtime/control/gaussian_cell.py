"""The Gaussian density's integrals over a cell's fan (eq. 13 with a Gaussian phi): a composite tensor
Gauss-Legendre rule on each triangle (Duffy map) and sector (polar map), panels a few sigmas long.

The Python reference of :func:`swarm_runtime.control.kernels.gaussian.gaussian_cell_moments` (numpy's
arithmetic and summation order), used when the kernels are off (``SWARM_NO_JIT=1``).
"""

from __future__ import annotations

import functools
import math
from typing import Any

import numpy as np

#: Gauss-Legendre order per direction for triangles and sectors (Gaussian density).
QUADRATURE_ORDER = 10
_GL_NODES, _GL_WEIGHTS = np.polynomial.legendre.leggauss(QUADRATURE_ORDER)
# Nodes mapped to [0, 1].
_U = 0.5 * (_GL_NODES + 1.0)
_W = 0.5 * _GL_WEIGHTS
#: Composite rule (Gaussian density): each direction of the unit square is split into panels at most this
#: many sigmas long (radially and along the widest piece's edge or arc) ...
PANEL_SIGMAS = 3.0
#: ... and at most this wide in angle. One 10-point rule across a whole sector (up to 2 pi) is not enough
#: when the cell is large against sigma: masses off by several % and centroids by several cm at sigma = 1.
PANEL_ANGLE = math.pi / 4.0
#: Cap on panels per direction (bounds the work for a sigma tiny against the cell).
MAX_PANELS = 64


def _composite_rule(panels: int) -> tuple[np.ndarray, np.ndarray]:
    """Nodes and weights on [0, 1] of the Gauss-Legendre rule repeated over ``panels`` equal panels."""
    k = np.arange(panels, dtype=float)[:, None]
    nodes = ((k + _U[None]) / panels).ravel()
    weights = np.broadcast_to(_W / panels, (panels, _W.size)).ravel()
    return nodes, weights


@functools.lru_cache(maxsize=256)
def _triangle_rule(n_rad: int, n_ang: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The tensor rule on the unit square for the triangles: ``u``, ``v`` on the (n_rad, n_ang) grid
    and the weights times the Duffy Jacobian's ``u``. Cached: the panel counts repeat from tick to tick,
    and building the grids was a third of a Gaussian cell's cost (same arrays, same values)."""
    uq, uw = _composite_rule(n_rad)
    vq, vw = _composite_rule(n_ang)
    uu, vv = np.meshgrid(uq, vq, indexing="ij")
    return _frozen(uu), _frozen(vv), _frozen(np.outer(uw, vw) * uu)


@functools.lru_cache(maxsize=256)
def _sector_rule(n_rad: int, n_ang: int, r: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The tensor rule for the sectors of radius ``r``: ``rho``, the angle fraction, and the weights
    times the polar Jacobian's ``rho r`` (to be scaled by each sector's sweep). Cached as above."""
    uq, uw = _composite_rule(n_rad)
    vq, vw = _composite_rule(n_ang)
    rho, frac = np.meshgrid(uq * r, vq, indexing="ij")
    return _frozen(rho), _frozen(frac), _frozen(np.outer(uw, vw) * (rho * r))


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a)
    a.setflags(write=False)
    return a



def _gaussian_moments(pieces: Any, density: Any) -> tuple[float, float, float, float]:
    """Mass, first moment (about the drone) and polar second moment of the Gaussian ``density`` (a
    ``coverage.Density``) over the fan ``pieces`` (a ``coverage.CellPieces``)."""
    ox, oy = pieces.origin
    cx, cy = density.mean[0] - ox, density.mean[1] - oy
    sigma = density.sigma
    inv2s2 = 1.0 / (2.0 * sigma**2)
    r = pieces.radius
    tri, sec = pieces.triangles, pieces.sectors
    # Panel counts: radially the farthest point of any piece; across, the widest piece.
    reach = angle = span = 0.0
    if tri.size:
        a, b = tri[:, 0], tri[:, 1]
        cross = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
        reach = float(np.sqrt(max((a * a).sum(1).max(), (b * b).sum(1).max())))
        angle = float(np.abs(np.arctan2(cross, (a * b).sum(1))).max())
        span = float(np.hypot(b[:, 0] - a[:, 0], b[:, 1] - a[:, 1]).max())
    if sec.size:
        reach = r
        angle = max(angle, float(sec[:, 1].max()))
        span = max(span, float(sec[:, 1].max()) * r)
    n_rad = min(MAX_PANELS, max(1, math.ceil(reach / (PANEL_SIGMAS * sigma))))
    n_ang = min(MAX_PANELS, max(1, math.ceil(angle / PANEL_ANGLE), math.ceil(span / (PANEL_SIGMAS * sigma))))
    xs_all, ys_all, ws_all = [], [], []
    if tri.size:
        # Collapsed (Duffy) map of the unit square onto triangle (0, a, b): q = u (a + v (b - a)),
        # Jacobian u * cross(a, b) (signed).
        uu, vv, ww = _triangle_rule(n_rad, n_ang)
        edge = b - a
        px = uu[None] * (a[:, 0, None, None] + vv[None] * edge[:, 0, None, None])
        py = uu[None] * (a[:, 1, None, None] + vv[None] * edge[:, 1, None, None])
        xs_all.append(px.ravel())
        ys_all.append(py.ravel())
        ws_all.append((ww[None] * cross[:, None, None]).ravel())
    if sec.size:
        rho, frac, w_rho = _sector_rule(n_rad, n_ang, r)
        theta = sec[:, 0, None, None] + frac[None] * sec[:, 1, None, None]
        ww = w_rho[None] * sec[:, 1, None, None]
        xs_all.append((rho[None] * np.cos(theta)).ravel())
        ys_all.append((rho[None] * np.sin(theta)).ravel())
        ws_all.append(ww.ravel())
    if not xs_all:
        return 0.0, 0.0, 0.0, 0.0
    xs, ys, ws = np.concatenate(xs_all), np.concatenate(ys_all), np.concatenate(ws_all)
    wphi = ws * np.exp(-((xs - cx) ** 2 + (ys - cy) ** 2) * inv2s2)
    return (
        float(wphi.sum()),
        float((wphi * xs).sum()),
        float((wphi * ys).sum()),
        float((wphi * (xs * xs + ys * ys)).sum()),
    )
