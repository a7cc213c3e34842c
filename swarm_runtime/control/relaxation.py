"""Step 4 of :class:`~swarm_runtime.control.cbf.FovCbf`: the relaxation of an infeasible hard QP.

``"uniform"`` loosens every CBF row by one least amount; ``"safety-first"`` first the distance rows as little
as the speed limits allow, then the FOV rows. Each stage is a 4-variable LP, solved as a regularised QP by the
exact dual active-set method and certified by LP duality; then the loosened QP is solved.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import combinations

from swarm_runtime.control import active_set
from swarm_runtime.control.cbf_qp import HardQp, row_names, rows_of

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
