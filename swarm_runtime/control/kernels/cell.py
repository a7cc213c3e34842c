"""The uniform density's range-limited Voronoi cell (eqs. 12-13) as one compiled kernel.

:func:`uniform_cell_moments` is :func:`swarm_runtime.control.coverage.voronoi_polygon`, ``_fan`` and
``_uniform_sums`` of that module, written over preallocated arrays: the same IEEE operations in the same
order (each expression parenthesised as Python evaluates it, left to right), numpy's pairwise summation
order for the four sums, the C library's ``sin`` / ``cos`` / ``atan2`` / ``sqrt``. The powers of the
radius (``r ** 3``, ``r ** 4``, ``0.5 r r``) are computed by the caller in Python and passed in, so that no
``**`` is left to LLVM (which may turn ``pow(x, 2.0)`` into ``x * x``). The one expression not kept is
``(end - next) ** 2`` in the sector walk, here ``d * d``: it only decides whether two points are closer
than 1e-12 m (``> 1e-24``), a test ``pow`` and ``*`` could only answer differently within one ulp of it.
``tests/test_kernels.py`` checks the kernel against the Python functions bit for bit on random cells.
"""

from __future__ import annotations

import math

import numpy as np

from swarm_runtime.control.kernels import njit

_TWO_PI = 2.0 * math.pi


@njit
def _block(values: np.ndarray, start: int, n: int) -> float:
    """numpy's pairwise sum of at most 128 items: in order below 8, else 8 running partial sums."""
    if n < 8:
        total = 0.0
        for i in range(start, start + n):
            total += values[i]
        return total
    r0 = values[start]
    r1 = values[start + 1]
    r2 = values[start + 2]
    r3 = values[start + 3]
    r4 = values[start + 4]
    r5 = values[start + 5]
    r6 = values[start + 6]
    r7 = values[start + 7]
    end = n - n % 8
    for i in range(8, end, 8):
        j = start + i
        r0 += values[j]
        r1 += values[j + 1]
        r2 += values[j + 2]
        r3 += values[j + 3]
        r4 += values[j + 4]
        r5 += values[j + 5]
        r6 += values[j + 6]
        r7 += values[j + 7]
    total = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    for i in range(start + end, start + n):
        total += values[i]
    return total


@njit
def _pairwise(values: np.ndarray, start: int, n: int) -> float:
    """``values[start:start + n].sum()`` in numpy's pairwise order (``coverage._pairwise_sum``): above 128
    items, the sum of two halves (the first a multiple of 8 long). The recursion is unrolled onto a
    stack (numba's on-disk cache does not reload a recursive function's callers: it crashed)."""
    if n <= 128:
        return _block(values, start, n)
    task_start = np.empty(128, np.int64)
    task_n = np.empty(128, np.int64)
    task_combine = np.empty(128, np.bool_)
    partial = np.empty(128)
    top, done = 1, 0
    task_start[0], task_n[0], task_combine[0] = start, n, False
    while top > 0:
        top -= 1
        s, m = task_start[top], task_n[top]
        if task_combine[top]:  # both halves summed: left + right
            done -= 1
            partial[done - 1] = partial[done - 1] + partial[done]
        elif m <= 128:
            partial[done] = _block(values, s, m)
            done += 1
        else:
            half = m // 2
            half -= half % 8
            task_start[top], task_n[top], task_combine[top] = s, m, True
            task_start[top + 1], task_n[top + 1], task_combine[top + 1] = s + half, m - half, False
            task_start[top + 2], task_n[top + 2], task_combine[top + 2] = s, half, False
            top += 3
    return partial[0]


@njit
def _clip(src: np.ndarray, count: int, nx: float, ny: float, offset: float, dst: np.ndarray) -> int:
    """``coverage.clip_half_plane`` from ``src[:count]`` into ``dst``; returns the new vertex count."""
    if count == 0:
        return 0
    dist = np.empty(count)
    inside = True
    for k in range(count):
        dist[k] = nx * src[k, 0] + ny * src[k, 1] - offset
        if not dist[k] <= 0.0:
            inside = False
    if inside:
        for k in range(count):
            dst[k, 0] = src[k, 0]
            dst[k, 1] = src[k, 1]
        return count
    out = 0
    ax, ay, da = src[0, 0], src[0, 1], dist[0]
    for e in range(count):
        b = (e + 1) % count
        bx, by, db = src[b, 0], src[b, 1], dist[b]
        if da <= 0.0:
            dst[out, 0] = ax
            dst[out, 1] = ay
            out += 1
        if (da < 0.0 and db > 0.0) or (db < 0.0 and da > 0.0):
            s = da / (da - db)
            dst[out, 0] = ax + s * (bx - ax)
            dst[out, 1] = ay + s * (by - ay)
            out += 1
        ax, ay, da = bx, by, db
    return out


@njit
def _voronoi(px: float, py: float, neighbors: np.ndarray, bounds: np.ndarray):
    """``coverage.voronoi_polygon``: the cell's vertices and their count (0 when fewer than 3 are left).

    A clip of ``count`` vertices yields at most ``2 count`` (one kept and one crossing per edge; a convex
    polygon gives at most ``count + 1``), so the buffers are grown to that before each clip."""
    count = bounds.shape[0]
    out = np.empty((2 * count + 2, 2))
    for k in range(count):
        out[k, 0] = bounds[k, 0]
        out[k, 1] = bounds[k, 1]
    work = np.empty_like(out)
    for j in range(neighbors.shape[0]):
        jx, jy = neighbors[j, 0], neighbors[j, 1]
        nx, ny = jx - px, jy - py
        if nx == 0.0 and ny == 0.0:
            continue
        offset = nx * (px + jx) / 2.0 + ny * (py + jy) / 2.0
        if 2 * count > work.shape[0]:
            grown = np.empty((2 * count + 2, 2))
            grown[:count] = out[:count]
            out = grown
            work = np.empty_like(out)
        count = _clip(out, count, nx, ny, offset, work)
        out, work = work, out
        if count < 3:
            return out, 0
    return out, count


@njit
def _segment_circle(ax: float, ay: float, bx: float, by: float, r: float, params: np.ndarray) -> int:
    """``coverage._segment_circle_params``: -1 for None, else the number of crossings in ``params``."""
    dx, dy = bx - ax, by - ay
    qa = dx * dx + dy * dy
    qb = 2.0 * (ax * dx + ay * dy)
    qc = ax * ax + ay * ay - r * r
    disc = qb * qb - 4.0 * qa * qc
    if qa == 0.0:
        return 0
    if disc <= 0.0:
        return -1
    root = math.sqrt(disc)
    s0, s1 = (-qb - root) / (2.0 * qa), (-qb + root) / (2.0 * qa)
    if s0 >= 1.0 or s1 <= 0.0:
        return 0
    found = 0
    if s0 > 0.0 and s0 < 1.0:
        params[found] = s0
        found += 1
    if s1 > 0.0 and s1 < 1.0:
        params[found] = s1
        found += 1
    return found


@njit
def _fan(
    px: float, py: float, polygon: np.ndarray, count: int, r: float, segs: np.ndarray, sectors: np.ndarray
):
    """``coverage._fan``: the inside pieces ``(ax, ay, bx, by)`` into ``segs`` and the sectors
    ``(theta0, sweep)`` into ``sectors``; returns their counts."""
    rel = np.empty((count, 2))
    for k in range(count):
        rel[k, 0] = polygon[k, 0] - px
        rel[k, 1] = polygon[k, 1] - py
    n_seg = 0
    any_outside = False
    rr = r * r
    params = np.empty(2)
    cuts = np.empty(4)
    for k in range(count):
        ax, ay = rel[k, 0], rel[k, 1]
        b = (k + 1) % count
        bx, by = rel[b, 0], rel[b, 1]
        found = _segment_circle(ax, ay, bx, by, r, params)
        if found < 0:
            any_outside = True
            continue
        if found == 0:
            mx, my = ax + 0.5 * (bx - ax), ay + 0.5 * (by - ay)
            if mx * mx + my * my <= rr:
                segs[n_seg, 0] = ax + 0.0 * (bx - ax)
                segs[n_seg, 1] = ay + 0.0 * (by - ay)
                segs[n_seg, 2] = ax + (bx - ax)
                segs[n_seg, 3] = ay + (by - ay)
                n_seg += 1
            else:
                any_outside = True
            continue
        cuts[0] = 0.0
        for c in range(found):
            cuts[1 + c] = params[c]
        cuts[1 + found] = 1.0
        for c in range(found + 1):
            s0, s1 = cuts[c], cuts[c + 1]
            sm = 0.5 * (s0 + s1)
            mx, my = ax + sm * (bx - ax), ay + sm * (by - ay)
            if mx * mx + my * my <= rr:
                segs[n_seg, 0] = ax + s0 * (bx - ax)
                segs[n_seg, 1] = ay + s0 * (by - ay)
                segs[n_seg, 2] = ax + s1 * (bx - ax)
                segs[n_seg, 3] = ay + s1 * (by - ay)
                n_seg += 1
            else:
                any_outside = True
    n_sec = 0
    if n_seg == 0:
        if count > 0:
            contains = True
            for k in range(count):
                b = (k + 1) % count
                if rel[k, 0] * rel[b, 1] - rel[k, 1] * rel[b, 0] < 0.0:
                    contains = False
                    break
            if contains:
                sectors[0, 0] = 0.0
                sectors[0, 1] = _TWO_PI
                n_sec = 1
    elif any_outside:
        for k in range(n_seg):
            ex, ey = segs[k, 2], segs[k, 3]
            nxt = (k + 1) % n_seg
            sx, sy = segs[nxt, 0], segs[nxt, 1]
            gx, gy = ex - sx, ey - sy
            if gx * gx + gy * gy > 1e-24:
                a0 = math.atan2(ey, ex)
                a1 = math.atan2(sy, sx)
                sweep = (a1 - a0) % _TWO_PI
                if sweep > 0.0:
                    sectors[n_sec, 0] = a0
                    sectors[n_sec, 1] = sweep
                    n_sec += 1
    return n_seg, n_sec


@njit
def uniform_cell_moments(
    px: float,
    py: float,
    neighbors: np.ndarray,
    bounds: np.ndarray,
    r: float,
    scale: float,
    half_rr: float,
    r4: float,
) -> tuple[bool, float, float, float, float]:
    """Mass, first moment about the drone and polar second moment of the uniform density over the
    drone's range-limited Voronoi cell (eq. 12); ``(False, 0, 0, 0, 0)`` when the polygon is empty.

    Parameters
    ----------
    px, py : float
        The drone's world position.
    neighbors : (n, 2) float64 array
        World positions of the detected neighbours.
    bounds : (m, 2) float64 array
        Q's vertices, counter-clockwise (``coverage.ccw``).
    r : float
        The sensing radius.
    scale, half_rr, r4 : float
        ``(2.0 / 3.0) * r ** 3``, ``0.5 * r * r`` and ``r ** 4``, computed by the caller in Python.
    """
    polygon, count = _voronoi(px, py, neighbors, bounds)
    if count == 0:
        return False, 0.0, 0.0, 0.0, 0.0
    segs = np.empty((3 * count, 4))
    sectors = np.empty((3 * count + 1, 2))
    n_seg, n_sec = _fan(px, py, polygon, count, r, segs, sectors)
    mass = mx = my = second = 0.0
    if n_seg > 0:
        areas, fx, fy, polar = np.empty(n_seg), np.empty(n_seg), np.empty(n_seg), np.empty(n_seg)
        for k in range(n_seg):
            ax, ay, bx, by = segs[k, 0], segs[k, 1], segs[k, 2], segs[k, 3]
            area = 0.5 * (ax * by - ay * bx)
            areas[k] = area
            fx[k] = area * (ax + bx) / 3.0
            fy[k] = area * (ay + by) / 3.0
            polar[k] = area / 6.0 * ((ax * ax + ay * ay) + (bx * bx + by * by) + (ax * bx + ay * by))
        mass += _pairwise(areas, 0, n_seg)
        mx += _pairwise(fx, 0, n_seg)
        my += _pairwise(fy, 0, n_seg)
        second += _pairwise(polar, 0, n_seg)
    if n_sec > 0:
        areas, fx, fy, polar = np.empty(n_sec), np.empty(n_sec), np.empty(n_sec), np.empty(n_sec)
        for k in range(n_sec):
            theta0, sweep = sectors[k, 0], sectors[k, 1]
            first = scale * math.sin(sweep / 2.0)
            mid = theta0 + sweep / 2.0
            areas[k] = half_rr * sweep
            fx[k] = first * math.cos(mid)
            fy[k] = first * math.sin(mid)
            polar[k] = r4 * sweep / 4.0
        mass += _pairwise(areas, 0, n_sec)
        mx += _pairwise(fx, 0, n_sec)
        my += _pairwise(fy, 0, n_sec)
        second += _pairwise(polar, 0, n_sec)
    return True, mass, mx, my, second


@njit
def uniform_coverage_command(
    x: float,
    y: float,
    theta: float,
    detections: np.ndarray,
    bounds: np.ndarray,
    r: float,
    scale: float,
    half_rr: float,
    r4: float,
    k_prop: float,
) -> tuple[float, float]:
    """Eq. (14) in the body frame for the uniform density, from the pose and the body-frame detections
    ``(id, x, y)``: ``tasks.neighbors_to_world``, ``coverage.voronoi_centroid`` and
    ``coverage.coverage_law_body`` in one kernel, each operation as there (``frames.body_to_world``'s
    ``x + c bx - s by``, the centroid ``first / mass`` unless the mass is <= 1e-12, ``-k (p - C)``)."""
    c, s = math.cos(theta), math.sin(theta)
    n = detections.shape[0]
    world = np.empty((n, 2))
    for j in range(n):
        bx, by = detections[j, 1], detections[j, 2]
        world[j, 0] = x + c * bx - s * by
        world[j, 1] = y + s * bx + c * by
    found, mass, mx, my, _ = uniform_cell_moments(x, y, world, bounds, r, scale, half_rr, r4)
    cx, cy = x, y
    if found and not mass <= 1e-12:
        cx, cy = (mx + x * mass) / mass, (my + y * mass) / mass
    vx, vy = -k_prop * (x - cx), -k_prop * (y - cy)
    return c * vx + s * vy, -s * vx + c * vy
