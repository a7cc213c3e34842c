"""Step 4 of :class:`~swarm_runtime.control.cbf.FovCbf`: the relaxation of an infeasible hard QP.

``"uniform"`` loosens every CBF row by one least amount; ``"safety-first"`` first the distance rows as little
as the speed limits allow, then the visibility rows (h1, h2, h4). Each stage is a 4-variable LP, solved as a
regularised QP by the exact dual active-set method and certified by LP duality; then the loosened QP is solved.
``"fewest-edges"``: the distance rows as in safety-first, then one slack per visibility row, least in weighted
sum (:func:`least_l1_slacks`, exact by enumeration of the vertices), then the QP with those slacks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from itertools import combinations

import numpy as np

from swarm_runtime.control import active_set, kernels
from swarm_runtime.control.cbf_qp import HardQp, row_names, rows_of
from swarm_runtime.control.kernels import warm
from swarm_runtime.control.kernels.robust_vertices import least_l1_vertex_pruned

#: Extra loosening of every CBF row in the relaxed QP, beyond the least feasible amount: a micrometre per
#: second, physically nothing, so the relaxed feasible set is a sliver, never a single point on which
#: round-off would decide feasibility.
RELAX_MARGIN = 1e-6

#: Safety-first's second LP, when delta_d = 0 (the distance rows feasible), holds the distance rows at 0
#: plus the first of these (relative to the row's scale ``1 + |g|``, capped at RELAX_MARGIN / 2) with
#: which it solves: exactly at the border, round-off could decide where several of them meet.
_HOLD_MARGINS = (1e-12, 1e-10, 1e-8)

#: A least loosening this small cannot tell an infeasible hard QP from a feasible one (row tolerance).
_INFEASIBLE_DELTA = 1e-9


@dataclass
class _Lp:
    """The relaxation LP of step 4 in the active-set solver's form (variables vx, vy, omega, delta)."""

    rows: list[tuple[float, float, float, float]]
    g: list[float]
    d_inv: tuple[float, float, float, float]
    index: list[int]  # the QP row of each LP row; -1 for the last row, delta >= 0

    def of_qp_rows(self, qp_rows) -> list[int]:
        """The LP rows of those QP rows the LP holds (in order)."""
        where = {r: i for i, r in enumerate(self.index) if r >= 0}
        return [where[r] for r in qp_rows if r in where]

    def qp_rows(self, lp_rows) -> list[int]:
        """The QP rows of LP rows (the delta row left out)."""
        return [self.index[i] for i in lp_rows if self.index[i] >= 0]


class RelaxationSteps:
    """Step 4, the methods FovCbf takes from here (a mixin: they share its state).

    They read ``params``, ``_d_inv``, ``_limit_rows``, ``_limit_g``, ``_sides`` and ``_norms()`` of the
    FovCbf, and keep ``_last_relaxed``: the names of the rows tight at the LPs' optima and at the
    loosened QP's when the last answer was relaxed (the relaxed hot start).
    """

    # Step 4. Each stage is an LP in (vx, vy, omega, delta) with rows of three sorts: loosened by delta
    # ("soft"), loosened by a fixed amount found by an earlier stage ("held"), and left out.
    #   uniform:      one LP, every CBF row soft                     -> delta_f = delta_d = delta
    #   safety-first: LP 1, distance rows soft, FOV rows left out    -> delta_d
    #                 LP 2, FOV rows soft, distance rows held at delta_d  -> delta_f
    # The speed limits are in every LP, never loosened. When delta_d > 0, the distance rows and the speed
    # polygon (rows on (vx, vy) alone) held at delta_d leave only LP 1's optimal (vx, vy): LP 2 is then
    # posed on (omega, delta_f) with (vx, vy) fixed there. Posed with those rows instead, it would be
    # degenerate (several rows through one point of the plane, nearly dependent), and its optimum thousands
    # of times as sensitive to round-off as the rows.

    def _stages(self) -> int:
        return 1 if self.params.relaxation == "uniform" else 2

    def _stage_lp(self, qp: HardQp, stage: int, delta_d: float = 0.0, hold: float = 0.0, v_fixed=None) -> _Lp:
        """The LP of ``stage`` (0 or 1, see above): ``min delta`` over (u, delta), rows ``G u + s delta >= g``,
        in the active-set solver's form. ``v_fixed``: LP 2 on (omega, delta_f) with (vx, vy) fixed."""
        uniform = self.params.relaxation == "uniform"
        rows, g, index = [], [], []
        for i in range(qp.k):
            a, b, c, _ = qp.rows[i]
            if uniform:
                rows.append((a, b, c, 1.0))
                g.append(qp.g[i])
            elif qp.is_distance(i):
                if stage == 0:
                    rows.append((a, b, c, 1.0))
                    g.append(qp.g[i])
                elif v_fixed is None:
                    rows.append((a, b, c, 0.0))
                    g.append(qp.g[i] - delta_d - min(hold * (1.0 + abs(qp.g[i])), 0.5 * RELAX_MARGIN))
                else:
                    continue
            elif stage == 1:
                if v_fixed is None:
                    rows.append((a, b, c, 1.0))
                    g.append(qp.g[i])
                else:
                    rows.append((0.0, 0.0, c, 1.0))
                    g.append(qp.g[i] - a * v_fixed[0] - b * v_fixed[1])
            else:
                continue
            index.append(i)
        first_limit = self._sides if v_fixed is not None else 0  # the polygon holds at v_fixed
        rows += self._limit_rows[first_limit:]
        g += self._limit_g[first_limit:]
        index += range(qp.k + first_limit, len(qp.rows))
        rows.append((0.0, 0.0, 0.0, 1.0))
        g.append(0.0)
        index.append(-1)
        # The regulariser's metric: H on u, 1 on delta (any positive one would do: the answer is certified).
        H = self.params.H
        return _Lp(rows, g, (1.0 / H[0], 1.0 / H[1], 1.0 / H[2], 1.0), index)

    def _lp_optimum(self, lp: _Lp, guess: list[int]):
        """``(delta, active LP rows, x)`` of a stage LP: ``guess`` certified if it can be, else solved."""
        found = self._certified_lp(lp, guess) if guess else None
        if found is None:
            norms = [active_set.row_norm(r, lp.d_inv) for r in lp.rows]
            res = active_set.solve_lp_prepared((0.0, 0.0, 0.0, 1.0), lp.d_inv, lp.rows, lp.g, norms)
            if res.x is None or res.active is None:
                return None
            found = (res.x[3], list(res.active), res.x)
        return max(found[0], 0.0), found[1], found[2]

    def _second_stage(self, qp: HardQp, first, guess_names):
        """Safety-first's LP 2 after LP 1's optimum ``first`` (delta_d, active, x): ``(lp, found, hold,
        v_fixed)`` or None. ``guess_names``: LP 2's optimal rows of the last call, or LP 1's rows now."""
        delta_d = first[0]
        if delta_d > _INFEASIBLE_DELTA:
            v_fixed = (first[2][0], first[2][1])
            lp = self._stage_lp(qp, 1, delta_d, 0.0, v_fixed)
            found = self._lp_optimum(lp, self._lp_rows_of(qp, lp, guess_names))
            return None if found is None else (lp, found, 0.0, v_fixed)
        for hold in _HOLD_MARGINS:
            lp = self._stage_lp(qp, 1, delta_d, hold)
            found = self._lp_optimum(lp, self._lp_rows_of(qp, lp, guess_names))
            if found is not None:
                return lp, found, hold, None
        return None

    def _relaxed(self, qp: HardQp, proof: list[int]) -> tuple[tuple[float, ...], float, float] | None:
        """Step 4, the relaxation of an infeasible hard QP: (x, delta_f, delta_d), or None. ``proof``: the
        rows step 3 found no point satisfies together; the least loosening is usually decided by exactly
        those, so they are tried as the first LP's active set first (when that LP holds them all)."""
        lp = self._stage_lp(qp, 0)
        guess = lp.of_qp_rows(proof)
        found = self._lp_optimum(lp, guess if len(guess) == len(proof) else [])
        if found is None:
            return None
        if self.params.relaxation == "fewest-edges":
            return self._fewest_edges(qp, found)
        lp_names = [self._lp_names(qp, lp, found[1])]
        delta_d = delta_f = found[0]
        tight = lp.qp_rows(found[1])
        hold = 0.0
        if self._stages() == 2:
            # LP 1's optimum, with delta_f = 0 on top, is feasible in LP 2 and usually its optimum too when
            # the FOV rows need nothing more: LP 1's rows (with delta_f >= 0) are tried first.
            second = self._second_stage(qp, found, (*lp_names[0], (None, -1)))
            if second is None:
                return None
            lp, found, hold = second[0], second[1], second[2]
            delta_f = found[0]
            lp_names.append(self._lp_names(qp, lp, found[1]))
            tight = list(dict.fromkeys(tight + lp.qp_rows(found[1])))
        loosened = self._loosened(qp, delta_f, delta_d)
        # The loosened feasible set is a sliver around the LPs' optimal vertex, so the QP's active set is
        # almost always among the rows tight there (less the delta row): try those before the method.
        guesses = [tight] if len(tight) <= 3 else [list(c) for c in combinations(tight, 3)]
        x = None
        for guess in guesses:
            certified = active_set.certify_prepared(self._d_inv, qp.q4, qp.rows, loosened, guess)
            if certified is not None:
                x, active = certified[0], guess
                break
        else:
            solved = active_set.solve_prepared(self._d_inv, qp.q4, qp.rows, loosened, self._norms(qp), n=3)
            x, active = solved.x, list(solved.active)
        if x is None:
            return None
        self._last_relaxed = (tuple(lp_names), row_names(qp, active), hold)
        return x, delta_f, delta_d

    def _fewest_edges(self, qp: HardQp, first) -> tuple[tuple[float, ...], float, float] | None:
        """``"fewest-edges"`` after LP 1's optimum ``first`` (delta_d, active, x): one slack ``s_i >= 0``
        per visibility row, least in weighted sum with the distance rows held at delta_d and the speed
        limits hard (:func:`least_l1_slacks`), then the exact QP with each visibility row loosened by
        its ``s_i`` and each distance row by delta_d (both + ``RELAX_MARGIN``): ``(x, max s_i, delta_d)``.

        A row's weight is ``1 / ||grad h_i||``: its slack in m/s of the neighbour's speed towards that
        border (the norm of the row's (vx, vy) part, since the relative velocity carries ``-[vx, vy]``).
        When delta_d > 0 the distance rows and the polygon held there leave only LP 1's (vx, vy) (see
        above), and the slacks are found on omega alone.
        """
        delta_d = first[0]
        k, rows, g = qp.k, qp.rows, qp.g
        vis = [i for i in range(k) if not qp.is_distance(i)]
        hard_rows, hard_g = [], []
        fixed = delta_d > _INFEASIBLE_DELTA
        if not fixed:  # the distance rows feasible: held with half the margin, so that the final QP has room
            for i in range(k):
                if qp.is_distance(i):
                    hard_rows.append(rows[i][:3])
                    hard_g.append(g[i] - delta_d - 0.5 * RELAX_MARGIN)
            hard_rows += [r[:3] for r in self._limit_rows]
            hard_g += self._limit_g
        else:  # (vx, vy) fixed at LP 1's optimum: omega's bounds are the only hard rows left
            hard_rows = [(0.0, 0.0, 1.0), (0.0, 0.0, -1.0)]
            hard_g = [-self.params.omega_max, -self.params.omega_max]
        weights = [1.0 / max(math.hypot(rows[i][0], rows[i][1]), 1e-12) for i in vis]
        H = self.params.H
        u_star = (-qp.q4[0] / (2.0 * H[0]), -qp.q4[1] / (2.0 * H[1]), -qp.q4[2] / (2.0 * H[2]))
        found = least_l1_slacks(
            hard_rows,
            hard_g,
            [rows[i][:3] for i in vis],
            [g[i] for i in vis],
            weights,
            u_star,
            H,
            (first[2][0], first[2][1]) if fixed else None,
            reach=None if fixed else self._limits_reach(),
        )
        if found is None:
            return None
        slacks = found[0]
        loosened = [v - delta_d - RELAX_MARGIN for v in g[:k]] + self._limit_g
        for i, s_i in zip(vis, slacks, strict=True):
            loosened[i] = g[i] - s_i - RELAX_MARGIN
        solved = active_set.solve_prepared(self._d_inv, qp.q4, rows, loosened, self._norms(qp), n=3)
        if solved.x is None:
            return None
        self._last_relaxed = None  # no relaxed hot start: the slacks are found afresh each call
        return solved.x, max(slacks, default=0.0), delta_d

    def _limits_reach(self) -> tuple[float, float]:
        """``(reach_v, reach_omega)``: the speed limits' region as the enumeration's feasibility test sees it
        (tolerance ``1e-9 (1 + |g|)`` on each limit row), a disc in (vx, vy) times an interval in omega.

        The polygon's rows are ``n_k . v <= offset`` with unit normals ``n_k`` at the angles ``(2k + 1) pi /
        sides`` (:func:`~swarm_runtime.control.barrier.speed_polygon`); loosened by the tolerance its
        vertices lie on the circle of radius ``(offset + tol) / cos(pi / sides)``.
        """
        sides = self._sides
        if sides < 3 or len(self._limit_g) != sides + 2:  # not the regular polygon and omega's two rows
            return 0.0, 0.0
        offset = max(-g for g in self._limit_g[:sides])
        omega = max(-g for g in self._limit_g[sides:])
        reach_v = (offset + 1e-9 * (1.0 + offset)) / math.cos(math.pi / sides)
        return reach_v, omega + 1e-9 * (1.0 + omega)  # (0, 0): nothing left out

    @staticmethod
    def _certified_lp(lp: _Lp, guess: list[int]):
        """``(delta, guess, x)`` when ``guess`` is an optimal active set of the LP: the regularised LP's KKT
        conditions hold on it (so the point is the regularised optimum) and LP duality certifies the point
        optimal for the LP itself. Else None."""
        eps = active_set.LP_REGULARISATIONS[0]
        certified = active_set.certify_prepared(lp.d_inv, (0.0, 0.0, 0.0, 1.0 / eps), lp.rows, lp.g, guess)
        if certified is None or not active_set.certifies_lp_optimum(
            (0.0, 0.0, 0.0, 1.0), [lp.rows[i] for i in guess]
        ):
            return None
        return certified[0][3], guess, certified[0]

    def _relaxed_hot_start(self, qp: HardQp) -> tuple[tuple[float, ...], float, float] | None:
        """Step 4 from the last call's answer, when that was relaxed too: each LP's tight rows of then,
        certified again (the regularised LP's KKT conditions and LP duality), prove that the hard QP is
        still infeasible and give the loosenings; then the loosened QP's active set of then is certified
        again. None when any of them fails (the full steps then run)."""
        lp_names, qp_names, hold = self._last_relaxed
        self._last_relaxed = None
        if len(lp_names) != self._stages():
            return None
        lp = self._stage_lp(qp, 0)
        first = self._certified_lp(lp, self._lp_rows_of(qp, lp, lp_names[0]))
        if first is None:
            return None
        delta_d = delta_f = max(first[0], 0.0)
        if len(lp_names) == 2:
            first = (delta_d, first[1], first[2])
            if delta_d > _INFEASIBLE_DELTA:
                lp = self._stage_lp(qp, 1, delta_d, 0.0, (first[2][0], first[2][1]))
                second = self._certified_lp(lp, self._lp_rows_of(qp, lp, lp_names[1]))
            else:  # the distance rows need nothing: LP 2 on every row, held as the last call held them
                lp = self._stage_lp(qp, 1, delta_d, hold or _HOLD_MARGINS[0])
                second = self._certified_lp(lp, self._lp_rows_of(qp, lp, lp_names[1]))
            if second is None:
                return None
            delta_f = max(second[0], 0.0)
        if (
            max(delta_d, delta_f) <= _INFEASIBLE_DELTA
        ):  # feasible, or too close to tell: the full steps decide
            return None
        loosened = self._loosened(qp, delta_f, delta_d)
        again = active_set.certify_prepared(self._d_inv, qp.q4, qp.rows, loosened, rows_of(qp_names, qp))
        if again is None:
            return None
        self._last_relaxed = (lp_names, qp_names, hold)
        return again[0], delta_f, delta_d

    def _loosened(self, qp: HardQp, delta_f: float, delta_d: float) -> list[float]:
        """The CBF rows' right-hand sides loosened by ``delta + RELAX_MARGIN`` of their sort."""
        if delta_f == delta_d:
            return [v - delta_d - RELAX_MARGIN for v in qp.g[: qp.k]] + self._limit_g
        fov, dist = delta_f + RELAX_MARGIN, delta_d + RELAX_MARGIN
        return [v - (dist if qp.is_distance(i) else fov) for i, v in enumerate(qp.g[: qp.k])] + self._limit_g

    def _lp_names(self, qp: HardQp, lp: _Lp, active) -> tuple[tuple[int | None, int], ...]:
        return tuple((None, -1) if lp.index[i] < 0 else row_names(qp, (lp.index[i],))[0] for i in active)

    def _lp_qp_rows(self, qp: HardQp, names) -> list[int]:
        """The QP rows of LP row names (the delta row left out)."""
        return rows_of([n for n in names if n != (None, -1)], qp)

    def _lp_rows_of(self, qp: HardQp, lp: _Lp, names) -> list[int]:
        """This call's LP row indices of the named LP rows that still exist."""
        rows = lp.of_qp_rows(self._lp_qp_rows(qp, names))
        if (None, -1) in names:
            rows.append(len(lp.rows) - 1)
        return rows


_TRIPLES: dict[int, np.ndarray] = {}


def _triples(m: int) -> np.ndarray:
    """Every set of three of m row indices, as an (C(m, 3), 3) array (cached per m)."""
    if m not in _TRIPLES:
        _TRIPLES[m] = np.array(list(combinations(range(m), 3)), dtype=np.intp).reshape(-1, 3)
    return _TRIPLES[m]


def least_l1_slacks(
    hard_rows,
    hard_g,
    soft_rows,
    soft_g,
    weights,
    u_star,
    H,
    v_fixed: tuple[float, float] | None = None,
    *,
    reach: tuple[float, float] | None = None,
) -> tuple[list[float], tuple[float, float, float]] | None:
    """The least weighted sum of per-row slacks (:func:`least_l1_slacks_numpy`'s problem and answer),
    by the compiled enumeration (:func:`~swarm_runtime.control.kernels.vertices.least_l1_vertex`'s, as
    :func:`~swarm_runtime.control.kernels.robust_vertices.least_l1_vertex_pruned` runs it) when the
    kernels are compiled: the same vertices in the same order, each solved by scalar elimination instead
    of LAPACK, so within 1e-12 of numpy's, not bit for bit (that module's docstring; tests/test_kernels.py).

    ``reach = (reach_v, reach_omega)``: the hard rows hold the speed limits, and every point satisfying
    them (within the enumeration's tolerance) has ``|(vx, vy)| <= reach_v`` and ``|omega| <= reach_omega``;
    the planes that miss that region are then left out of the enumeration, with the same answer bit for
    bit (:mod:`~swarm_runtime.control.kernels.robust_vertices`). Ignored with ``v_fixed``.
    """
    if not kernels.COMPILED:
        return least_l1_slacks_numpy(hard_rows, hard_g, soft_rows, soft_g, weights, u_star, H, v_fixed)
    if "fewest-edges" not in warm.WARM:
        warm.warm_up(("fewest-edges",))
    S = np.array(soft_rows, dtype=float).reshape(-1, 3)
    slacks, u = np.empty(S.shape[0]), np.empty(3)
    fixed = v_fixed is not None
    vx, vy = (float(v_fixed[0]), float(v_fixed[1])) if fixed else (0.0, 0.0)
    reach_v, reach_omega = (0.0, 0.0) if reach is None or fixed else (float(reach[0]), float(reach[1]))
    found = least_l1_vertex_pruned(
        np.array(hard_rows, dtype=float).reshape(-1, 3),
        np.array(hard_g, dtype=float).reshape(-1),
        S,
        np.array(soft_g, dtype=float).reshape(-1),
        np.array(weights, dtype=float).reshape(-1),
        np.array(u_star, dtype=float).reshape(3),
        np.array(H, dtype=float).reshape(3),
        fixed,
        vx,
        vy,
        slacks,
        u,
        reach_v,
        reach_omega,
    )
    if not found:
        return None
    return slacks.tolist(), (float(u[0]), float(u[1]), float(u[2]))


def least_l1_slacks_numpy(
    hard_rows,
    hard_g,
    soft_rows,
    soft_g,
    weights,
    u_star,
    H,
    v_fixed: tuple[float, float] | None = None,
    *,
    reach: tuple[float, float] | None = None,
) -> tuple[list[float], tuple[float, float, float]] | None:
    """The least weighted sum of per-row slacks: ``min sum_i w_i s_i`` over u = (vx, vy, omega) and
    ``s >= 0`` subject to ``soft_i . u + s_i >= soft_g_i`` and ``hard_j . u >= hard_g_j``.

    With ``s_i = max(0, soft_g_i - soft_i . u)`` this is the minimum of a convex piecewise-linear
    function over the polytope of the hard rows (bounded: the speed limits are among them). Such a
    minimum is reached at a vertex of the polytope cut by the soft rows' planes, that is at a point where
    three independent planes of the hard and soft rows meet. All of them are enumerated (vectorised),
    so the minimum is exact, not iterated towards; among the optimal vertices (within 1e-9 relative) the
    one nearest ``u_star`` in the metric ``diag(H)`` is taken, so the answer is defined whatever the
    degeneracy. With ``v_fixed`` the hard rows are on omega alone ((vx, vy) held there): the vertices
    are then the soft rows' breakpoints in omega and omega's bounds.

    Parameters
    ----------
    hard_rows, hard_g : rows of 3 floats and their right-hand sides
        The rows that must hold (with ``v_fixed``: rows on omega alone, ``(0, 0, c)``).
    soft_rows, soft_g : rows of 3 floats and their right-hand sides
        The rows that may be loosened, each by its own slack.
    weights : floats > 0, one per soft row
    u_star : (vx, vy, omega)
        Where ties between optimal vertices are broken (the nearest).
    H : 3 floats > 0
    v_fixed : (vx, vy), optional
    reach : (reach_v, reach_omega), optional
        Accepted for :func:`least_l1_slacks`'s signature and ignored: this enumeration is the reference,
        every triple solved.

    Returns
    -------
    (slacks, u) or None
        The slacks at the chosen vertex u; None when the hard rows hold nowhere.
    """
    del reach  # the reference enumerates every triple
    S = np.array(soft_rows, dtype=float).reshape(-1, 3)
    sg = np.array(soft_g, dtype=float)
    w = np.array(weights, dtype=float)
    A = np.array(hard_rows, dtype=float).reshape(-1, 3)
    ag = np.array(hard_g, dtype=float)
    if v_fixed is not None:
        vx, vy = v_fixed
        # Row i in omega: c_i omega >= rhs_i; its plane meets the omega axis at rhs_i / c_i.
        rhs_s = sg - S[:, 0] * vx - S[:, 1] * vy
        rhs_h = ag - A[:, 0] * vx - A[:, 1] * vy
        cs, ch = S[:, 2], A[:, 2]
        breaks = [rhs_s[cs != 0.0] / cs[cs != 0.0], rhs_h[ch != 0.0] / ch[ch != 0.0]]
        om = np.concatenate(breaks)
        U = np.column_stack((np.full(om.shape, vx), np.full(om.shape, vy), om))
    else:
        planes = np.vstack((A, S))
        offsets = np.concatenate((ag, sg))
        idx = _triples(planes.shape[0])
        M = planes[idx]  # (N, 3, 3)
        with np.errstate(all="ignore"):  # the dependent triples are filtered out just below
            det = np.linalg.det(M)
        scale = np.prod(np.linalg.norm(M, axis=2), axis=1)
        ok = np.abs(det) > 1e-12 * scale
        if not ok.any():
            return None
        U = np.linalg.solve(M[ok], offsets[idx[ok]][..., None])[..., 0]
    feasible = np.all(U @ A.T - ag >= -1e-9 * (1.0 + np.abs(ag)), axis=1)
    if not feasible.any():
        return None
    U = U[feasible]
    short = np.maximum(sg - U @ S.T, 0.0)  # (N, m_soft): each vertex's slacks
    f = short @ w
    best = f.min()
    near = f <= best + 1e-9 * (1.0 + best)
    U, short = U[near], short[near]
    d = U - np.asarray(u_star, dtype=float)
    pick = int(np.argmin(d * d @ np.asarray(H, dtype=float)))
    u = U[pick]
    return [float(v) for v in short[pick]], (float(u[0]), float(u[1]), float(u[2]))
