"""Steps 0-3 of :class:`~swarm_runtime.control.cbf.FovCbf`'s solve: the hot start, u* held to the speed
limits, OSQP with the certified polish, and the exact dual active-set method (step 4, the relaxation of an
infeasible QP, is :mod:`swarm_runtime.control.relaxation`).

:class:`ExactSteps` is a mixin: its methods share the FovCbf's state (``params``, ``_d_inv``, ``_qp``,
``_limit_rows``, ``_limit_g``, ``_limit_norms``, ``_sides``, ``_last_active``, ``_warm``, ``_last_relaxed``)
and call the relaxation's ``_relaxed_hot_start`` and ``_relaxed``.
"""

from __future__ import annotations

import time

from swarm_runtime.control import active_set
from swarm_runtime.control.cbf_qp import HardQp, row_names, rows_of
from swarm_runtime.control.cbf_result import CbfResult, fill_result

__all__ = ["ExactSteps"]


class ExactSteps:
    """Steps 0-3 on the CBF rows of one call (module text)."""

    def _solve_rows(self, start, u_star, cbf_rows, cbf_g, used, h_report, k_fov, prox, per) -> CbfResult:
        """Steps 0-4 on the CBF rows built by :meth:`solve` or :meth:`solve_robust`."""
        p = self.params
        H = p.H
        q = [-2.0 * H[0] * u_star[0], -2.0 * H[1] * u_star[1], -2.0 * H[2] * u_star[2]]
        k = len(cbf_rows)
        # used, k, q4, then the one-sided rows G u >= g (4-tuples, the active-set solver's form: CBF rows,
        # speed limits) and g, prox, k_fov (positional: keywords cost a microsecond a call here).
        qp = HardQp(
            used,
            k,
            (q[0], q[1], q[2], 0.0),
            [(a, b, c, 0.0) for a, b, c in cbf_rows] + self._limit_rows,
            cbf_g + self._limit_g,
            prox,
            k_fov,
            per,
        )
        status = "optimal" if k else "unconstrained"

        if self._last_relaxed is not None:
            relaxed = self._relaxed_hot_start(qp)
            if relaxed is not None:
                return self._result(relaxed[0], "relaxed", qp, h_report, start, "hot-start", relaxed[1:])
        answer = self._exact_shortcut(qp)  # steps 0 and 0b
        if answer is None:  # steps 1-2
            answer = self._osqp_polished(qp, q, cbf_rows, cbf_g)
        if answer is not None:
            x, active, nu, solver = answer
            self._remember(qp, active, x, nu, solver)
            return self._result(x, status, qp, h_report, start, solver)

        # 3: the exact dual active-set method.
        exact = active_set.solve_prepared(self._d_inv, qp.q4, qp.rows, qp.g, self._norms(qp), n=3)
        if exact.x is not None:
            self._remember(qp, exact.active, exact.x, exact.multipliers, "active-set")
            return self._result(exact.x, status, qp, h_report, start, "active-set")
        self._last_active, self._warm = None, None
        if not k:  # the speed limits alone are never infeasible: only a solver failure gets here
            return self._hold(start, qp, h_report)
        # Infeasible, or (never seen) the method stopped on round-off: the LPs of step 4 decide.
        proof = [*exact.active, exact.blocking] if exact.blocking is not None else []
        relaxed = self._relaxed(qp, proof)
        if relaxed is None:
            return self._hold(start, qp, h_report)
        return self._result(relaxed[0], "relaxed", qp, h_report, start, "active-set", relaxed[1:])

    def _norms(self, qp: HardQp) -> list[float]:
        return [active_set.row_norm(r, self._d_inv) for r in qp.rows[: qp.k]] + self._limit_norms

    def _exact_shortcut(self, qp: HardQp):
        """Steps 0 and 0b: the last active set, then u* held to the speed limits; (x, active, nu, solver)
        when one of them certifies, else None."""
        if self._last_active is not None:
            guess = rows_of(self._last_active, qp)
            certified = active_set.certify_prepared(self._d_inv, qp.q4, qp.rows, qp.g, guess)
            if certified is not None:
                return certified[0], guess, certified[1], "hot-start"
        # u* held to the speed limits alone (an exact QP on those rows): if it already satisfies every CBF
        # row it is the optimum, since the CBF rows only shrink the set. (With no neighbour this is the
        # whole problem.)
        limited = active_set.solve_prepared(
            self._d_inv, qp.q4, self._limit_rows, self._limit_g, self._limit_norms, n=3
        )
        if limited.x is not None and active_set.satisfies(qp.rows[: qp.k], qp.g[: qp.k], limited.x):
            return limited.x, [qp.k + i for i in limited.active], list(limited.multipliers), "speed-limits"
        return None

    def _osqp_polished(self, qp: HardQp, q: list[float], cbf_rows: list, cbf_g: list[float]):
        """Steps 1-2: OSQP's iterate, made exact by the certified polish; (x, active, nu, "osqp") or None."""
        if self._warm is not None:
            self._warm_start_osqp(qp)
        y = self._qp.solve(q, cbf_rows, cbf_g)
        k, m_cbf, sides = qp.k, self._qp.m_cbf, self._sides
        mult = [-v for v in y[:k]] + y[m_cbf : m_cbf + sides] + [-y[-1], y[-1]]
        guess = active_set.guess_active_set(mult, 3)
        certified = active_set.certify_prepared(self._d_inv, qp.q4, qp.rows, qp.g, guess)
        return None if certified is None else (certified[0], guess, certified[1], "osqp")

    def _remember(self, qp: HardQp, active, x, nu, solver: str) -> None:
        """Keep the active set for the next hot start and, unless OSQP found the answer, the answer as
        OSQP's next warm start (its own iterate is then of an older problem)."""
        names = row_names(qp, active)
        self._last_active, self._last_relaxed = names, None
        self._warm = None if solver == "osqp" else (x, names, tuple(nu))

    def _warm_start_osqp(self, qp: HardQp) -> None:
        """Start ADMM from the last exact answer: its x, and its multipliers in OSQP's convention (y < 0 on
        an active lower bound: CBF rows, omega >= -omega_max; y > 0 on an active upper bound: polygon
        sides, omega <= omega_max), on this call's rows."""
        x, names, nu = self._warm
        osqp_qp = self._qp
        y = [0.0] * osqp_qp.m
        for name, v in zip(names, nu, strict=True):
            j, r = name
            if j is not None:
                rows = rows_of((name,), qp)
                if rows:
                    y[rows[0]] = -v
            elif r < self._sides:
                y[osqp_qp.m_cbf + r] = v
            else:
                y[-1] = -v if r == self._sides else v
        osqp_qp.warm_start(list(x[:3]), y)
        self._warm = None

    def _result(self, x, status, qp: HardQp, h_report, start, solver: str, slack=None) -> CbfResult:
        res = object.__new__(CbfResult)  # see _fill_result
        fill_result(
            res,
            (float(x[0]), float(x[1]), float(x[2])),
            status,
            tuple(qp.used),
            tuple(h_report),
            (time.perf_counter_ns() - start) / 1000.0,
            solver,
            tuple(qp.prox) if qp.prox else (),
            slack,
        )
        return res

    def _hold(self, start, qp: HardQp | None = None, h_report=()) -> CbfResult:
        elapsed = (time.perf_counter_ns() - start) / 1000.0
        used, prox = (tuple(qp.used), tuple(qp.prox)) if qp is not None else ((), ())
        res = object.__new__(CbfResult)
        fill_result(res, (0.0, 0.0, 0.0), "hold", used, tuple(h_report), elapsed, "none", prox, None)
        return res
