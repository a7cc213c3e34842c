"""The FOV CBF's selection and rows (``selection.rank_fov`` / ``rank_proximity``, ``qp_build.paper_rows`` /
``proximity_rows``, the equations of :mod:`swarm_runtime.control.barrier`) compiled, into arrays.

The same IEEE operations in the same order as the Python: eq. (3) ``h1 = t x + y``, ``h2 = t x - y``,
``h3 = (x x + y y) - D D``; ``||grad h3|| = 2 (x x + y y) ** 0.5`` with libm's ``pow``
(:func:`~swarm_runtime.control.kernels.libm.libm_pow`: LLVM would make ``** 0.5`` a ``sqrt``, which differs
from glibc's ``pow`` in the last bit about once in a thousand); eq. (5) ``gamma_F h h h`` left to right;
the margin ``min_k h_k / ||grad h_k||`` with Python's ``min`` (the first of equals); the ranking Python's
stable sort on ``(margin, id)``. ``tests/test_kernels_cbf.py`` checks it against the Python functions bit for
bit. The constants that the Python computes once per call from the parameters (``t``, ``sqrt(t t + 1)``) are
computed once in Python and passed in (:class:`swarm_runtime.control.qp_steps.CompiledState`).
"""

from __future__ import annotations

import math

import numpy as np

from swarm_runtime.control.kernels import njit
from swarm_runtime.control.kernels.libm import libm_pow

#: The constants array ``c`` (float64): indices of each constant.
C_T, C_D, C_R, C_VMAX, C_GF, C_GS, C_GR, C_H0, C_SIDE = 0, 1, 2, 3, 4, 5, 6, 7, 10
C_DINV = 11  # diag(H / 2)^-1 padded with 1: four entries
C_SIZE = 15

#: Ids above this are not exact as float64: the compiled path leaves them to the Python.
ID_LIMIT = 2.0**53


@njit
def _before(key_a: float, id_a: int, key_b: float, id_b: int) -> bool:
    """``(key_a, id_a) < (key_b, id_b)``, Python's tuple order (``==`` first, then ``<``)."""
    if key_a == key_b:
        return id_a < id_b
    return key_a < key_b


@njit
def _stable_order(keys: np.ndarray, ids: np.ndarray, n: int, order: np.ndarray) -> None:
    """``order[:n]``: the indices sorted by ``(keys, ids)``, stably (``list.sort`` with that key)."""
    for i in range(n):
        order[i] = i
    for i in range(1, n):
        cur = order[i]
        j = i - 1
        while j >= 0 and _before(keys[cur], ids[cur], keys[order[j]], ids[order[j]]):
            order[j + 1] = order[j]
            j -= 1
        order[j + 1] = cur


@njit
def rank_fov(nbr: np.ndarray, c: np.ndarray, has_range: bool, max_neighbors: int, scored: np.ndarray) -> int:
    """``selection.rank_fov``: the at most ``max_neighbors`` neighbours of ``nbr`` ((n, 3): id, x, y) of lowest
    margin, into ``scored[:n_used]`` (id, x, y, h1, h2, h3, h4, ||grad h3||), lowest margin first.

    Returns the number taken, or -1 where the Python raises (a non-finite position), or an id the float64
    array cannot hold exactly, or a margin that is NaN (Python's sort of a NaN key is not a total order).
    """
    n = nbr.shape[0]
    t, D, R = c[C_T], c[C_D], c[C_R]
    side = c[C_SIDE]
    margins = np.empty(n)
    ids = np.empty(n, dtype=np.int64)
    rows = np.empty((n, 8))
    for i in range(n):
        fid, x, y = nbr[i, 0], nbr[i, 1], nbr[i, 2]
        if not (math.isfinite(fid) and abs(fid) < ID_LIMIT and math.isfinite(x) and math.isfinite(y)):
            return -1
        j = int(fid)
        h1 = t * x + y
        h2 = t * x - y
        h3 = x * x + y * y - D * D
        g3 = 2.0 * libm_pow(x * x + y * y, 0.5)
        # fov_margin: min(h1 / g1, h2 / g2, h3 / max(g3, 1e-12)[, h4 / max(g4, 1e-12)]), the first of equals
        g3c = g3
        if g3c < 1e-12:
            g3c = 1e-12
        margin = h1 / side
        v = h2 / side
        if v < margin:
            margin = v
        v = h3 / g3c
        if v < margin:
            margin = v
        h4 = 0.0
        if has_range:
            h4 = R * R - (x * x + y * y)
            v = h4 / g3c
            if v < margin:
                margin = v
        if math.isnan(margin):
            return -1
        margins[i] = margin
        ids[i] = j
        rows[i, 0], rows[i, 1], rows[i, 2] = j, x, y
        rows[i, 3], rows[i, 4], rows[i, 5], rows[i, 6], rows[i, 7] = h1, h2, h3, h4, g3
    order = np.empty(n, dtype=np.int64)
    _stable_order(margins, ids, n, order)
    taken = min(n, max_neighbors)
    for a in range(taken):
        scored[a, :] = rows[order[a], :]
    return taken


@njit
def paper_rows(
    scored: np.ndarray, n_used: int, c: np.ndarray, has_range: bool, G: np.ndarray, g: np.ndarray
) -> int:
    """``qp_build.paper_rows``: eq. (10)'s rows (and the range row after them) of the ranked neighbours into
    ``G`` (4 columns, the 4th 0) and eq. (11)'s right-hand sides into ``g``; returns the number of rows."""
    t, vmax, gf, gs, gr = c[C_T], c[C_VMAX], c[C_GF], c[C_GS], c[C_GR]
    side = c[C_SIDE]
    k = 0
    for a in range(n_used):
        x, y = scored[a, 1], scored[a, 2]
        h1, h2, h3, h4, g3 = scored[a, 3], scored[a, 4], scored[a, 5], scored[a, 6], scored[a, 7]
        G[k, 0], G[k, 1], G[k, 2], G[k, 3] = -t, -1.0, t * y - x, 0.0
        G[k + 1, 0], G[k + 1, 1], G[k + 1, 2], G[k + 1, 3] = -t, 1.0, t * y + x, 0.0
        G[k + 2, 0], G[k + 2, 1], G[k + 2, 2], G[k + 2, 3] = -2.0 * x, -2.0 * y, 0.0, 0.0
        # constraint_rhs: (v_max g1 - gamma_F h1 h1 h1, v_max g2 - gamma_F h2 h2 h2, v_max g3 - gamma_S h3)
        g[k] = vmax * side - gf * h1 * h1 * h1
        g[k + 1] = vmax * side - gf * h2 * h2 * h2
        g[k + 2] = vmax * g3 - gs * h3
        k += 3
        if has_range:  # range_constraint_row, range_rhs
            G[k, 0], G[k, 1], G[k, 2], G[k, 3] = 2.0 * x, 2.0 * y, 0.0, 0.0
            g[k] = vmax * g3 - gr * h4
            k += 1
    return k


@njit
def proximity_rows(
    prox: np.ndarray,
    used: np.ndarray,
    n_used: int,
    c: np.ndarray,
    max_proximity: int,
    G: np.ndarray,
    g: np.ndarray,
    k: int,
    prox_ids: np.ndarray,
) -> int:
    """``selection.rank_proximity`` then ``qp_build.proximity_rows``: the distance row of each of the at most
    ``max_proximity`` sensed drones of ``prox`` ((m, 3): id, x, y) not in ``used[:n_used]``, lowest h3 first
    (ties by id), appended to ``G`` / ``g`` from row k, their ids into ``prox_ids``. Returns how many, or -1
    where the Python raises (a non-finite position) or an id the float64 array cannot hold exactly."""
    m = prox.shape[0]
    D, vmax, gs = c[C_D], c[C_VMAX], c[C_GS]
    keys = np.empty(m)
    ids = np.empty(m, dtype=np.int64)
    where = np.empty(m, dtype=np.int64)
    n = 0
    for i in range(m):
        fid, x, y = prox[i, 0], prox[i, 1], prox[i, 2]
        if not (math.isfinite(fid) and abs(fid) < ID_LIMIT and math.isfinite(x) and math.isfinite(y)):
            return -1
        j = int(fid)
        taken = False
        for a in range(n_used):
            if used[a] == j:
                taken = True
                break
        if not taken:
            keys[n] = x * x + y * y - D * D  # distance_barrier
            ids[n] = j
            where[n] = i
            n += 1
    order = np.empty(n, dtype=np.int64)
    _stable_order(keys, ids, n, order)
    count = min(n, max_proximity)
    for a in range(count):
        i = where[order[a]]
        x, y = prox[i, 1], prox[i, 2]
        # distance_row: the third row of eq. (10) and constraint_rhs's third entry (h3 recomputed as there)
        h3 = x * x + y * y - D * D
        g3 = 2.0 * libm_pow(x * x + y * y, 0.5)
        G[k, 0], G[k, 1], G[k, 2], G[k, 3] = -2.0 * x, -2.0 * y, 0.0, 0.0
        g[k] = vmax * g3 - gs * h3
        prox_ids[a] = ids[order[a]]
        k += 1
    return count
