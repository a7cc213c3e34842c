"""Steps 0-3 of :class:`~swarm_runtime.control.cbf.FovCbf`'s solve: the hot start, u* held to the speed
limits, OSQP with the certified polish, and the exact dual active-set method (step 4, the relaxation of an
infeasible QP, is :mod:`swarm_runtime.control.relaxation`).

:class:`ExactSteps` is a mixin: its methods share the FovCbf's state (``params``, ``_d_inv``, ``_qp``,
``_limit_rows``, ``_limit_g``, ``_limit_norms``, ``_sides``, ``_last_active``, ``_warm``, ``_last_relaxed``)
and call the relaxation's ``_relaxed_hot_start`` and ``_relaxed``.
"""

from __future__ import annotations

import time

import numpy as np

from swarm_runtime.control import active_set
from swarm_runtime.control.cbf_qp import HardQp, row_names, rows_of
from swarm_runtime.control.cbf_result import CbfResult, fill_result
from swarm_runtime.control.kernels import cbf_step
from swarm_runtime.control.kernels.cbf_rows import (
    C_D,
    C_DINV,
    C_GF,
    C_GR,
    C_GS,
    C_H0,
    C_R,
    C_SIDE,
    C_T,
    C_VMAX,
)

__all__ = ["CompiledState", "ExactSteps"]

#: No drones: the (0, 3) array the compiled solve takes for an empty list.
_NO_DRONES = np.empty((0, 3))
#: The compiled solve's answers by step (cbf_step.HOT_START, SPEED_LIMITS).
_STEP_NAMES = ("hot-start", "speed-limits")


class CompiledState:
    """The arrays of one FovCbf's compiled solve (:func:`~swarm_runtime.control.kernels.cbf_step.paper_step`):
    ``floats`` (float64: the constants, the hot start's last answer, the output, the speed limits, room for the
    rows) and ``ints`` (int64: the sizes, the hot start's active set by row names, the output ids); the layout
    is in that module.

    The hot start's state lives either in these arrays (``in_arrays``, after a compiled call) or in the
    FovCbf's Python attributes ``_last_active`` / ``_warm`` (after a call of the Python steps); each path
    converts it when it finds it in the other's form (:meth:`ExactSteps._state_to_arrays`,
    :meth:`ExactSteps._state_to_python`).
    """

    __slots__ = ("floats", "ints", "h_columns", "in_arrays", "max_neighbors", "out_size")

    def __init__(self, params, side: float, d_inv, limit_rows, limit_g, limit_norms) -> None:
        per, n_limits, m = params.rows_per_neighbor, len(limit_rows), params.max_neighbors
        size_i, size_f, at_limits, at_rows = cbf_step.layout(m, params.max_proximity, per, n_limits)
        floats = np.zeros(size_f)
        floats[C_T], floats[C_D], floats[C_VMAX] = params.half_fov_tan, params.safe_distance, params.v_max
        floats[C_R] = params.detection_range if params.range_row else 0.0
        floats[C_GF], floats[C_GS], floats[C_GR] = params.gamma_f, params.gamma_s, params.gamma_r
        floats[C_H0 : C_H0 + 3] = params.H
        floats[C_SIDE] = side
        floats[C_DINV : C_DINV + 4] = d_inv
        floats[at_limits : at_limits + 4 * n_limits] = np.array(limit_rows, dtype=np.float64).ravel()
        floats[at_limits + 4 * n_limits : at_limits + 5 * n_limits] = limit_g
        floats[at_limits + 5 * n_limits : at_limits + 6 * n_limits] = limit_norms
        ints = np.zeros(size_i, dtype=np.int64)
        ints[cbf_step.I_MAX_NEIGHBORS], ints[cbf_step.I_MAX_PROXIMITY], ints[cbf_step.I_PER] = (
            m,
            params.max_proximity,
            per,
        )
        ints[cbf_step.I_RANGE], ints[cbf_step.I_LIMITS] = params.range_row, n_limits
        ints[cbf_step.I_K_MAX] = per * m + params.max_proximity + n_limits
        ints[cbf_step.I_AT_LIMITS], ints[cbf_step.I_AT_ROWS] = at_limits, at_rows
        ints[cbf_step.I_N_NAMES] = -1
        self.floats, self.ints, self.max_neighbors = floats, ints, m
        self.out_size = 3 + per * m
        # Where each column of h starts in the output (h1, h2, h3[, h4] of the used neighbours).
        self.h_columns = tuple(3 + col * m for col in range(per))
        self.in_arrays = False


class ExactSteps:
    """Steps 0-3 on the CBF rows of one call (module text)."""

    def _solve_compiled(self, start: int, neighbors, u_star: list[float], proximity) -> CbfResult | None:
        """Steps 0 and 0b of :meth:`solve`, compiled (:func:`~swarm_runtime.control.kernels.cbf_step.paper_step`):
        the answer, or None when the Python steps must run the call (neither step certifies, or an input the
        Python rejects; nothing is changed then)."""
        ks = self._compiled
        try:
            n_nbr = len(neighbors)
            drones = (
                np.array((*neighbors, *proximity), dtype=np.float64)
                if n_nbr or len(proximity)
                else _NO_DRONES
            )
            u0, u1, u2 = u_star
        except (ValueError, TypeError, IndexError, OverflowError):
            return None
        if drones.ndim != 2 or drones.shape[1] != 3:
            return None
        if not ks.in_arrays and not self._state_to_arrays():
            return None
        step, n_used, n_prox = cbf_step.paper_step(drones, n_nbr, u0, u1, u2, ks.floats, ks.ints)
        if step < 0:
            return None
        ids = ks.ints[cbf_step.I_OUT : cbf_step.I_OUT + n_used + n_prox].tolist()
        f = ks.floats[cbf_step.F_OUT : cbf_step.F_OUT + ks.out_size].tolist()
        used = ids[:n_used]
        res = object.__new__(CbfResult)  # as fill_result, with no slack
        res.__dict__.update(
            u=(f[0], f[1], f[2]),
            status="optimal" if n_used or n_prox else "unconstrained",
            used=tuple(used),
            h=tuple(zip(used, *[f[at : at + n_used] for at in ks.h_columns], strict=True)),
            solve_us=(time.perf_counter_ns() - start) / 1000.0,
            max_slack=0.0,
            solver=_STEP_NAMES[step],
            proximity=tuple(ids[n_used:]),
            slack_fov=0.0,
            slack_distance=0.0,
            inputs=(),
        )
        return res

    def _state_to_arrays(self) -> bool:
        """The hot start's state from the Python attributes into the compiled solve's arrays; False (nothing
        changed) when they cannot hold it (more than four names, an id beyond int64)."""
        ks, names, warm = self._compiled, self._last_active, self._warm
        ist, fst = ks.ints, ks.floats
        if names is not None and len(names) > cbf_step.MAX_NAMES:
            return False
        if warm is not None and (warm[1] is not names or len(warm[0]) != 4):
            return False  # _remember keeps one names tuple for both: anything else is not ours to convert
        flat = []
        for j, r in names or ():
            flat += (1, 0, r) if j is None else (0, j, r)
        try:
            ist[cbf_step.I_NAMES : cbf_step.I_NAMES + len(flat)] = flat
        except OverflowError:
            return False
        ist[cbf_step.I_N_NAMES] = -1 if names is None else len(names)
        ist[cbf_step.I_WARM] = warm is not None
        if warm is not None:
            fst[cbf_step.F_WARM_X : cbf_step.F_WARM_X + 4] = warm[0]
            fst[cbf_step.F_WARM_NU : cbf_step.F_WARM_NU + len(names)] = warm[2]
        ks.in_arrays = True
        return True

    def _state_to_python(self) -> None:
        """The hot start's state from the compiled solve's arrays into ``_last_active`` / ``_warm``."""
        ks = self._compiled
        ist, fst = ks.ints, ks.floats
        n = int(ist[cbf_step.I_N_NAMES])
        names = None
        if n >= 0:
            flat = ist[cbf_step.I_NAMES : cbf_step.I_NAMES + 3 * n].tolist()
            names = tuple((None if flat[3 * a] else flat[3 * a + 1], flat[3 * a + 2]) for a in range(n))
        self._last_active = names
        self._warm = None
        if ist[cbf_step.I_WARM]:
            x = tuple(fst[cbf_step.F_WARM_X : cbf_step.F_WARM_X + 4].tolist())
            self._warm = (x, names, tuple(fst[cbf_step.F_WARM_NU : cbf_step.F_WARM_NU + n].tolist()))
        ks.in_arrays = False

    def _solve_rows(self, start, u_star, cbf_rows, cbf_g, used, h_report, k_fov, prox, per) -> CbfResult:
        """Steps 0-4 on the CBF rows built by :meth:`solve` or :meth:`solve_robust`."""
        if self._compiled is not None and self._compiled.in_arrays:
            self._state_to_python()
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
