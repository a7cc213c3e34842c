"""One call of :meth:`FovCbf.solve <swarm_runtime.control.cbf.FovCbf.solve>` compiled, as far as steps 0 and 0b.

:func:`paper_step` is the Python chain of a solve whose answer is found by the hot start or by u* held to
the speed limits (99 % of the calls of a standard sweep run): ``selection.rank_fov``, ``qp_build.paper_rows``,
``rank_proximity`` and ``proximity_rows`` (:mod:`~swarm_runtime.control.kernels.cbf_rows`), the rows in the
active-set solver's form, ``cbf_qp.rows_of`` of the last active set, ``active_set.certify_prepared``, else
``solve_prepared`` on the speed limits and ``satisfies`` (:mod:`~swarm_runtime.control.kernels.active_set`),
and ``cbf_qp.row_names`` of the answer's active set. The same operations in the same order, so the same
bits (``tests/test_kernels_cbf.py``). When neither step certifies, or an input is one the Python would
reject, it changes nothing and says so: the Python steps then run the call from the start (OSQP, the dual
active-set method, the relaxation), on the same state.

The state of the hot start (the last active set by row names, the last exact answer for OSQP's warm start)
lives in the int64 array ``ints`` and the float64 array ``floats`` between calls, with the constants and the room for
the rows (two arguments: each argument costs a call about 0.2 us); the layout is below, and
:class:`swarm_runtime.control.qp_steps.CompiledState` converts it to and from the Python's names.
"""

from __future__ import annotations

import math

import numpy as np

from swarm_runtime.control.kernels import njit
from swarm_runtime.control.kernels.active_set import OPTIMAL, certify, satisfies, solve_prepared
from swarm_runtime.control.kernels.cbf_rows import C_DINV, C_H0, C_SIZE, paper_rows, proximity_rows, rank_fov

# The int64 array ints: the problem's sizes, where each part of floats is, the hot start's state, the output ids.
I_MAX_NEIGHBORS, I_MAX_PROXIMITY, I_PER, I_RANGE, I_LIMITS, I_K_MAX = 0, 1, 2, 3, 4, 5
I_AT_LIMITS, I_AT_ROWS = 6, 7  # where in floats the speed limits and the room for the QP's rows start
I_N_NAMES = 8  # how many names the last active set has; -1: none (no hot start)
I_NAMES = 9  # (kind, id, r) of each, at most 4: kind 0 a CBF row (id, r), kind 1 (None, r)
MAX_NAMES = 4
I_WARM = I_NAMES + 3 * MAX_NAMES  # 1 when the last exact answer is kept for OSQP's warm start
I_OUT = I_WARM + 1  # the output: the used neighbours' ids, then the proximity drones'
# The float64 array floats: the constants (cbf_rows.C_*), the last exact answer (x, 4 entries; the multipliers
# of its active set), the output (u, 3 entries; then h1 of each used neighbour, max_neighbors entries, h2,
# h3 and, with the range row, h4 likewise); then the speed limits (L x 4 rows, L right-hand sides, L norms)
# and the room for the QP's rows (K x 4, K right-hand sides: the CBF rows, then the speed limits).
F_WARM_X = C_SIZE
F_WARM_NU = F_WARM_X + 4
F_OUT = F_WARM_NU + MAX_NAMES

#: paper_step's answers: which step found u, or that the Python steps must run the call.
HOT_START, SPEED_LIMITS, NEED_PYTHON = 0, 1, -1


def layout(max_neighbors: int, max_proximity: int, per: int, n_limits: int) -> tuple[int, int, int, int]:
    """The sizes of ints and floats for these parameters, and where in floats the speed limits and the rows start:
    ``(size_i, size_f, at_limits, at_rows)``."""
    at_limits = F_OUT + 3 + per * max_neighbors
    at_rows = at_limits + 6 * n_limits
    k_max = per * max_neighbors + max_proximity + n_limits
    return I_OUT + max_neighbors + max_proximity, at_rows + 5 * k_max, at_limits, at_rows


@njit
def _rows_of(
    ints: np.ndarray,
    n_names: int,
    used: np.ndarray,
    n_used: int,
    prox_ids: np.ndarray,
    n_prox: int,
    per: int,
    k_fov: int,
    k: int,
    guess: np.ndarray,
) -> int:
    """``cbf_qp.rows_of``: this call's row indices of the named rows that still exist, into ``guess``."""
    n = 0
    for a in range(n_names):
        kind, j, r = ints[I_NAMES + 3 * a], ints[I_NAMES + 3 * a + 1], ints[I_NAMES + 3 * a + 2]
        if kind == 1:
            guess[n] = k + r
            n += 1
            continue
        where = -1
        for b in range(n_used):
            if used[b] == j:
                where = b
                break
        if where >= 0:
            if r < per:
                guess[n] = per * where + r
                n += 1
        elif r == 2:
            for b in range(n_prox):
                if prox_ids[b] == j:
                    guess[n] = k_fov + b
                    n += 1
                    break
    return n


@njit
def paper_step(
    drones: np.ndarray, n_nbr: int, u0: float, u1: float, u2: float, floats: np.ndarray, ints: np.ndarray
):
    """Steps 0 and 0b of a solve on the neighbours ``drones[:n_nbr]`` and the sensed drones ``drones[n_nbr:]``
    ((n, 3): id, x, y, body frame) and u* = (u0, u1, u2); ``floats`` and ``ints`` as the module text says (few
    arguments: each costs the call about 0.2 us).

    Returns
    -------
    (step, n_used, n_prox)
        :data:`HOT_START` or :data:`SPEED_LIMITS` with u and h at ``floats[F_OUT:]``, the used ids then the
        proximity ids at ``ints[I_OUT:]``, and the state updated; or :data:`NEED_PYTHON`, nothing changed.
    """
    if not (math.isfinite(u0) and math.isfinite(u1) and math.isfinite(u2)):
        return NEED_PYTHON, 0, 0
    max_neighbors, max_proximity, per = ints[I_MAX_NEIGHBORS], ints[I_MAX_PROXIMITY], ints[I_PER]
    has_range = ints[I_RANGE] != 0
    n_limits, k_max = ints[I_LIMITS], ints[I_K_MAX]
    c = floats[:C_SIZE]
    at = ints[I_AT_LIMITS]
    limits = floats[at : at + 4 * n_limits].reshape((n_limits, 4))
    limit_g = floats[at + 4 * n_limits : at + 5 * n_limits]
    limit_norms = floats[at + 5 * n_limits : at + 6 * n_limits]
    at = ints[I_AT_ROWS]
    G = floats[at : at + 4 * k_max].reshape((k_max, 4))
    g = floats[at + 4 * k_max : at + 5 * k_max]
    nbr, prox = drones[:n_nbr], drones[n_nbr:]
    scored = np.empty((min(n_nbr, max_neighbors), 8))
    n_used = rank_fov(nbr, c, has_range, max_neighbors, scored)
    if n_used < 0:
        return NEED_PYTHON, 0, 0
    ids = ints[I_OUT:]
    for a in range(n_used):
        ids[a] = int(scored[a, 0])
    k = paper_rows(scored, n_used, c, has_range, G, g)
    k_fov = k
    n_prox = 0
    if prox.shape[0]:
        n_prox = proximity_rows(prox, ids, n_used, c, max_proximity, G, g, k, ids[n_used:])
        if n_prox < 0:
            return NEED_PYTHON, 0, 0
        k += n_prox
    for i in range(n_limits):
        G[k + i, 0], G[k + i, 1], G[k + i, 2], G[k + i, 3] = (
            limits[i, 0],
            limits[i, 1],
            limits[i, 2],
            limits[i, 3],
        )
        g[k + i] = limit_g[i]
    m = k + n_limits
    H0, H1, H2 = c[C_H0], c[C_H0 + 1], c[C_H0 + 2]
    q = np.empty(4)
    q[0], q[1], q[2], q[3] = -2.0 * H0 * u0, -2.0 * H1 * u1, -2.0 * H2 * u2, 0.0
    d = c[C_DINV : C_DINV + 4]
    x = np.empty(4)
    nu = np.empty(5)
    active = np.empty(5, dtype=np.int64)
    step = NEED_PYTHON
    n_active = 0
    n_names = ints[I_N_NAMES]
    if n_names >= 0:  # step 0: the last active set, held tight
        n_active = _rows_of(ints, n_names, ids, n_used, ids[n_used:], n_prox, per, k_fov, k, active)
        if certify(G, g, m, d, q, active, n_active, x, nu):
            step = HOT_START
    if step == NEED_PYTHON:  # step 0b: u* held to the speed limits alone
        status, n_active, _ = solve_prepared(limits, limit_g, limit_norms, n_limits, 3, d, q, x, active, nu)
        if status != OPTIMAL or not satisfies(G, g, k, x[0], x[1], x[2], x[3]):
            return NEED_PYTHON, 0, 0
        for a in range(n_active):
            active[a] += k
        step = SPEED_LIMITS
    # row_names of the answer's active set: the next call's hot start, and OSQP's warm start.
    ints[I_N_NAMES] = n_active
    for a in range(n_active):
        i = active[a]
        at = I_NAMES + 3 * a
        if i < k_fov:
            ints[at], ints[at + 1], ints[at + 2] = 0, ids[i // per], i % per
        elif i < k:
            ints[at], ints[at + 1], ints[at + 2] = 0, ids[n_used + i - k_fov], 2
        else:
            ints[at], ints[at + 1], ints[at + 2] = 1, 0, i - k
        floats[F_WARM_NU + a] = nu[a]
    ints[I_WARM] = 1
    floats[F_WARM_X], floats[F_WARM_X + 1], floats[F_WARM_X + 2], floats[F_WARM_X + 3] = (
        x[0],
        x[1],
        x[2],
        x[3],
    )
    floats[F_OUT], floats[F_OUT + 1], floats[F_OUT + 2] = x[0], x[1], x[2]
    for a in range(n_used):  # h by columns: h1 of each used neighbour, then h2, h3 (and h4)
        for col in range(per):
            floats[F_OUT + 3 + col * max_neighbors + a] = scored[a, 3 + col]
    return step, n_used, n_prox
