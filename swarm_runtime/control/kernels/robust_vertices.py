"""The ``fewest-edges`` vertex enumeration with the planes that miss the speed limits left out, bit for bit.

:func:`~swarm_runtime.control.kernels.vertices.least_l1_vertex` solves every triple of the m hard and soft
planes (C(40, 3) = 9,880 at N = 12 with tracks) and keeps the vertices that satisfy the hard rows; in the
sensing sweep under 1 % of them do. Every vertex that is kept satisfies the speed limits, which are among
the hard rows, so it lies in their region ``Q`` = the disc ``|(vx, vy)| <= reach_v`` times
``|omega| <= reach_omega`` (the caller gives both, the feasibility tolerance included). A plane
``r . u = b`` that does not meet ``Q``, ``|b| > |(r_vx, r_vy)| reach_v + |r_omega| reach_omega``, holds no
kept vertex: a vertex computed on it satisfies it up to the elimination's round-off (backward stable, a
few ulps of ``|r| |u|``), so it is outside ``Q`` and fails the hard rows. Such planes are left out before
the enumeration (a relative margin of 1e-6 on the test, a million times the round-off), which leaves 6-8 %
of the triples in the sensing sweep's problems.

Everything else is :func:`~swarm_runtime.control.kernels.vertices.least_l1_vertex`'s, in its order: the
remaining triples in ``itertools.combinations`` order, each solved by the same
:func:`~swarm_runtime.control.kernels.vertices._solve3`, the same independence and feasibility tests (the
feasibility test done at once instead of in a second pass: the same comparisons), the same objective sums,
the same tie rule (the nearest to u* in diag(H), the first of equals among the feasible vertices in
enumeration order; the ones left out were never feasible). So the answer is that function's bit for bit
(``tests/test_kernels_tracks.py`` checks it on random and recorded problems). Without ``reach`` (``<= 0``)
nothing is left out.
"""

from __future__ import annotations

import math

import numpy as np

from swarm_runtime.control.kernels import njit
from swarm_runtime.control.kernels.vertices import _solve3

#: Relative margin on the test that a plane misses the speed limits' region (module text).
PRUNE_MARGIN = 1e-6


@njit
def least_l1_vertex_pruned(
    hard: np.ndarray,
    hard_g: np.ndarray,
    soft: np.ndarray,
    soft_g: np.ndarray,
    weights: np.ndarray,
    u_star: np.ndarray,
    H: np.ndarray,
    fixed: bool,
    vx: float,
    vy: float,
    slacks: np.ndarray,
    u: np.ndarray,
    reach_v: float,
    reach_omega: float,
) -> bool:
    """:func:`~swarm_runtime.control.kernels.vertices.least_l1_vertex` with the planes that miss the
    region ``|(vx, vy)| <= reach_v``, ``|omega| <= reach_omega`` left out (module text; the same answer
    bit for bit when every vertex satisfying the hard rows lies in that region). ``reach_v <= 0``: none."""
    nh, ns = hard.shape[0], soft.shape[0]
    if fixed:
        cand = np.empty((ns + nh, 3))
        count = 0
        for i in range(ns):
            if soft[i, 2] != 0.0:
                cand[count, 0], cand[count, 1] = vx, vy
                cand[count, 2] = (soft_g[i] - soft[i, 0] * vx - soft[i, 1] * vy) / soft[i, 2]
                count += 1
        for i in range(nh):
            if hard[i, 2] != 0.0:
                cand[count, 0], cand[count, 1] = vx, vy
                cand[count, 2] = (hard_g[i] - hard[i, 0] * vx - hard[i, 1] * vy) / hard[i, 2]
                count += 1
        feasible = np.zeros(count, np.bool_)
        f = np.empty(count)
        for c in range(count):
            u0, u1, u2 = cand[c, 0], cand[c, 1], cand[c, 2]
            ok = True
            for i in range(nh):
                if not (u0 * hard[i, 0] + u1 * hard[i, 1] + u2 * hard[i, 2]) - hard_g[i] >= -1e-9 * (
                    1.0 + abs(hard_g[i])
                ):
                    ok = False
                    break
            feasible[c] = ok
    else:
        m = nh + ns
        planes = np.empty((m, 3))
        offsets = np.empty(m)
        norms = np.empty(m)
        kept = np.empty(m, np.intp)
        nk = 0
        for i in range(m):
            for k in range(3):
                planes[i, k] = hard[i, k] if i < nh else soft[i - nh, k]
            offsets[i] = hard_g[i] if i < nh else soft_g[i - nh]
            x, y, z = planes[i, 0], planes[i, 1], planes[i, 2]
            norms[i] = math.sqrt(x * x + y * y + z * z)
            if reach_v > 0.0:
                reach = math.sqrt(x * x + y * y) * reach_v + abs(z) * reach_omega
                off_abs = abs(offsets[i])
                if off_abs > reach * (1.0 + PRUNE_MARGIN) + PRUNE_MARGIN * (1.0 + off_abs):
                    continue  # the plane misses the region: no kept vertex on it
            kept[nk] = i
            nk += 1
        cand = np.empty((max(1, nk * (nk - 1) * (nk - 2) // 6), 3))
        feasible = np.zeros(cand.shape[0], np.bool_)
        f = np.empty(cand.shape[0])
        count = 0
        mat = np.empty((3, 3))
        rhs = np.empty(3)
        x3 = np.empty(3)
        for ia in range(nk):
            i = kept[ia]
            for ib in range(ia + 1, nk):
                j = kept[ib]
                for ic in range(ib + 1, nk):
                    k = kept[ic]
                    for col in range(3):
                        mat[0, col], mat[1, col], mat[2, col] = planes[i, col], planes[j, col], planes[k, col]
                    rhs[0], rhs[1], rhs[2] = offsets[i], offsets[j], offsets[k]
                    det = _solve3(mat, rhs, x3)
                    if not abs(det) > 1e-12 * (norms[i] * norms[j] * norms[k]):
                        continue
                    u0, u1, u2 = x3[0], x3[1], x3[2]
                    ok = True
                    for h in range(nh):
                        if not (u0 * hard[h, 0] + u1 * hard[h, 1] + u2 * hard[h, 2]) - hard_g[h] >= -1e-9 * (
                            1.0 + abs(hard_g[h])
                        ):
                            ok = False
                            break
                    if not ok:
                        continue  # infeasible vertices play no further part: not kept
                    cand[count, 0], cand[count, 1], cand[count, 2] = u0, u1, u2
                    feasible[count] = True
                    count += 1
    # The objective of the feasible candidates, and the best.
    best = math.inf
    any_feasible = False
    for c in range(count):
        if not feasible[c]:
            continue
        any_feasible = True
        u0, u1, u2 = cand[c, 0], cand[c, 1], cand[c, 2]
        total = 0.0
        for i in range(ns):
            short = soft_g[i] - (u0 * soft[i, 0] + u1 * soft[i, 1] + u2 * soft[i, 2])
            total += max(short, 0.0) * weights[i]
        f[c] = total
        if total < best:
            best = total
    if not any_feasible:
        return False
    # Among the optimal ones (within 1e-9), the nearest u_star in diag(H); the first of equals.
    limit = best + 1e-9 * (1.0 + best)
    pick, nearest = -1, math.inf
    for c in range(count):
        if feasible[c] and f[c] <= limit:
            d0, d1, d2 = cand[c, 0] - u_star[0], cand[c, 1] - u_star[1], cand[c, 2] - u_star[2]
            dist = d0 * d0 * H[0] + d1 * d1 * H[1] + d2 * d2 * H[2]
            if dist < nearest:
                pick, nearest = c, dist
    u0, u1, u2 = cand[pick, 0], cand[pick, 1], cand[pick, 2]
    u[0], u[1], u[2] = u0, u1, u2
    for i in range(ns):
        slacks[i] = max(soft_g[i] - (u0 * soft[i, 0] + u1 * soft[i, 1] + u2 * soft[i, 2]), 0.0)
    return True
