"""The FOV CBF quadratic program of the paper (eqs. 3-11), solved with a persistent OSQP instance.

:class:`CbfParams`, :class:`CbfResult` and :class:`FovCbf` with steps 0-3 of its solve. The rows are built by
:mod:`swarm_runtime.control.barrier` (one function per equation), step 4 lives in
:mod:`swarm_runtime.control.relaxation`, the QP's data and its OSQP instance in
:mod:`swarm_runtime.control.cbf_qp`; the equation functions are re-exported here.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from swarm_runtime.control import active_set, robust_rows
from swarm_runtime.control.barrier import (
    barrier_gradient_norms,
    class_k,
    constraint_matrix,
    constraint_rhs,
    distance_barrier,
    distance_row,
    fov_barrier,
    fov_margin,
    neighbor_rows,
    range_barrier,
    range_constraint_row,
    range_gradient_norm,
    range_rhs,
    range_row,
    speed_polygon,
    worst_case_neighbor_term,
)
from swarm_runtime.control.cbf_qp import OSQP_SETTINGS, HardQp, _PersistentQp, row_names, rows_of
from swarm_runtime.control.params import NEIGHBOR_MODELS, RELAXATIONS, CbfParams
from swarm_runtime.control.relaxation import RELAX_MARGIN, RelaxationSteps
from swarm_runtime.control.robust_rows import NeighborInput, margin_over_disc
from swarm_runtime.errors import ParameterError

__all__ = [
    "NEIGHBOR_MODELS",
    "OSQP_SETTINGS",
    "RELAXATIONS",
    "RELAX_MARGIN",
    "CbfParams",
    "CbfResult",
    "FovCbf",
    "barrier_gradient_norms",
    "class_k",
    "constraint_matrix",
    "constraint_rhs",
    "distance_barrier",
    "distance_row",
    "fov_barrier",
    "fov_margin",
    "neighbor_rows",
    "range_barrier",
    "range_constraint_row",
    "range_gradient_norm",
    "range_rhs",
    "range_row",
    "speed_polygon",
    "worst_case_neighbor_term",
]


@dataclass(frozen=True)
class CbfResult:
    """The answer of :meth:`FovCbf.solve`.

    Attributes
    ----------
    u : (vx, vy, omega)
        The safe body-frame command; always finite.
    status : str
        ``optimal`` (hard QP solved), ``unconstrained`` (no row entered), ``relaxed`` (hard QP
        infeasible: the loosened QP of ``CbfParams.relaxation`` was solved), ``hold`` (the solver failed:
        u = 0).
    used : tuple of int
        Ids of the FOV neighbours that entered the QP with their three rows (four with the range row),
        lowest margin first.
    h : tuple of (id, h1, h2, h3) or (id, h1, h2, h3, h4)
        Eq. (3) values of the used neighbours, and the range barrier h4 with ``CbfParams.range_row``.
    solve_us : float
        Wall time of the whole call, microseconds.
    max_slack : float
        ``max(slack_fov, slack_distance)`` (0 unless ``relaxed``).
    solver : str
        Which step found ``u`` (see :class:`FovCbf`): ``hot-start`` (the last call's active set still
        certifies), ``speed-limits`` (u* held to the speed limits alone already satisfies every CBF row),
        ``osqp`` (OSQP's iterate, made exact by the certified polish), ``active-set`` (the
        exact dual active-set method: OSQP's iterate did not certify, or the hard QP is infeasible);
        ``none`` for ``hold``.
    proximity : tuple of int
        Ids of the sensed drones that entered with the distance row only (not among ``used``), lowest h3
        first.
    slack_fov : float
        How much the visibility rows (h1, h2, and h4 with the range row, of the used neighbours) were
        loosened (0 unless ``relaxed``); with ``relaxation = "fewest-edges"`` the largest of their slacks.
    slack_distance : float
        How much the distance rows (h3 of the used neighbours and every proximity row) were loosened.
        With ``relaxation = "uniform"`` both slacks are the one uniform loosening.
    inputs : tuple of [id, x, y, r, vx, vy, e]
        What each used neighbour's rows were built from (:meth:`FovCbf.solve_robust`; empty from
        :meth:`FovCbf.solve`, whose rows are the paper's).
    """

    u: tuple[float, float, float]
    status: str
    used: tuple[int, ...]
    h: tuple[tuple[float, ...], ...]
    solve_us: float
    max_slack: float = 0.0
    solver: str = "osqp"
    proximity: tuple[int, ...] = ()
    slack_fov: float = 0.0
    slack_distance: float = 0.0
    inputs: tuple[tuple, ...] = ()

    @property
    def found(self) -> bool:
        """True when a QP solution (hard or relaxed) was found."""
        return self.status != "hold"


class FovCbf(RelaxationSteps):
    """The FOV CBF safety filter of one drone: neighbours in, the closest safe command out (eq. 11).

    The hard QP: ``min (u - u*)' H (u - u*)`` over u = (vx, vy, omega) subject to eq. (11) for each used
    neighbour (3 rows each; with ``range_row`` a fourth, :func:`range_row`, that keeps the neighbour within
    the camera's range), the distance row alone (:func:`distance_row`) for each sensed drone that is
    not a used neighbour (at most ``max_proximity``, lowest h3 first), the own speed polygon and
    ``|omega| <= omega_max``. How it is solved:

    0. Hot start: the rows active at the last answer are held tight, exactly; if the KKT conditions hold
       (multipliers >= 0, every row satisfied), that is the exact optimum and no iteration is needed.
       Between two ticks at 50 Hz the active set rarely changes.
       Else, u* held to the speed limits alone (exactly, by the method of step 3 on those rows): if that
       satisfies every CBF row, it is the optimum, since the CBF rows only shrink the feasible set. The
       filter then passes the task's command through, as a safety filter should when it is safe.
    1. Otherwise OSQP, set up once for ``r max_neighbors + max_proximity`` CBF rows (r = 3, or 4 with the
       range row) and updated in place
       when it runs, runs
       ADMM from its last iterate, or from the last exact answer when steps 0 or 3 found it (warm start).
    2. The certified polish holds the rows OSQP's multipliers mark as active tight, exactly, and keeps
       the answer only if the KKT conditions hold: then it is the exact optimum.
    3. Otherwise the exact dual active-set method (:mod:`swarm_runtime.control.active_set`) solves the QP, or
       proves it infeasible.
    4. Infeasible (the neighbours' worst case asks more than the own speed limits allow): the relaxation
       is lexicographic, as ``relaxation`` says. ``"safety-first"``: first the least uniform amount
       ``delta_d`` by which the distance rows (every h3 row) must be loosened to be feasible with the
       speed limits, FOV rows left out (0 when they are feasible); then, those held there, the least
       ``delta_f`` for the FOV rows (h1, h2). ``"uniform"``: one least ``delta`` for every CBF row. Each
       is a 4-variable LP, solved as a regularised QP by the method of step 3 and certified by LP
       duality. Then the QP with each row loosened by its delta + ``RELAX_MARGIN``. The speed limits are
       never relaxed; the deltas are ``slack_fov`` and ``slack_distance``. ``"fewest-edges"``: delta_d as
       safety-first's, then one slack per visibility row (h1, h2, h4), least in weighted sum
       (:func:`~swarm_runtime.control.relaxation.least_l1_slacks`, exact by enumeration), then the QP with
       those slacks; ``slack_fov`` is the largest of them. When the last answer was
       relaxed too, its LPs' optima and loosened active set are certified again first (a relaxed hot
       start, like step 0).

    Parameters
    ----------
    params : CbfParams
        Parameters; the defaults are the paper's.
    """

    def __init__(self, params: CbfParams | None = None, *, robust: bool = False) -> None:
        self.params = params if params is not None else CbfParams()
        p = self.params
        self._tan_half = p.half_fov_tan
        self._row_constants = robust_rows.RowConstants.of(p)
        H = p.H
        # The cost (u - u*)' H (u - u*) is 1/2 u' (2H) u - (2 H u*)' u + const.
        self._d_inv = (0.5 / H[0], 0.5 / H[1], 0.5 / H[2], 1.0)
        normals, offset = speed_polygon(p.v_max, p.speed_polygon_sides)
        # robust: solve_robust's two more rows per neighbour (h1 and h2 at both ends of the omega interval).
        self._robust = robust
        self._rows_robust = p.rows_per_neighbor + 2
        m_cbf = (self._rows_robust if robust else p.rows_per_neighbor) * p.max_neighbors + p.max_proximity
        self._qp = _PersistentQp(2.0 * np.array(H), m_cbf, normals, offset, p.omega_max)
        # The speed limits as rows G u >= g (4-tuples: the active-set solver's form; the 4th entry is the
        # loosening delta of the relaxation LP, which they do not take).
        self._limit_rows = [(-float(nx), -float(ny), 0.0, 0.0) for nx, ny in normals]
        self._limit_rows += [(0.0, 0.0, 1.0, 0.0), (0.0, 0.0, -1.0, 0.0)]
        self._limit_g = [-offset] * len(normals) + [-p.omega_max, -p.omega_max]
        self._limit_norms = [active_set.row_norm(r, self._d_inv) for r in self._limit_rows]
        self._sides = len(normals)
        # The active set of the last answer, by row name (None: no answer to start from).
        self._last_active: tuple[tuple[int | None, int], ...] | None = None
        # The last exact answer, for OSQP's next warm start: (x, row names, multipliers).
        self._warm: tuple | None = None
        # When the last answer was relaxed: the names of the rows tight at the LP's optimum and at the
        # loosened QP's (the relaxed hot start).
        self._last_relaxed: tuple | None = None

    def select(self, neighbors: Sequence[tuple[int, float, float]]) -> list[tuple[float, int, float, float]]:
        """The at most ``max_neighbors`` neighbours with the lowest margin (:func:`fov_margin`).

        Returns
        -------
        list of (margin, id, x, y)
            Lowest margin first, ties broken by id.

        Raises
        ------
        ValueError
            If a neighbour is not ``(id, x, y)`` with finite coordinates.
        """
        return [s[:4] for s in self._select(neighbors)]

    def _select(self, neighbors):
        t, D = self._tan_half, self.params.safe_distance
        R = self.params.detection_range if self.params.range_row else None
        scored = []
        for item in neighbors:
            j, x, y = int(item[0]), float(item[1]), float(item[2])
            if not (math.isfinite(x) and math.isfinite(y)):
                raise ValueError(f"neighbour {j} has a non-finite position")
            h = fov_barrier(x, y, t, D)
            norms = barrier_gradient_norms(x, y, t)
            if R is not None:  # the range row's h4 and ||grad h4|| (= ||grad h3||) join the margin
                h, norms = (*h, range_barrier(x, y, R)), (*norms, norms[2])
            scored.append((fov_margin(h, norms), j, x, y, h, norms))
        scored.sort(key=lambda s: (s[0], s[1]))
        return scored[: self.params.max_neighbors]

    def select_proximity(
        self, proximity: Sequence[tuple[int, float, float]], used: Sequence[int] = ()
    ) -> list[tuple[float, int, float, float]]:
        """The at most ``max_proximity`` sensed drones that get a distance row: those not in ``used`` (the
        FOV neighbours already in the QP), lowest h3 (closest) first, ties broken by id.

        Returns
        -------
        list of (h3, id, x, y)

        Raises
        ------
        ValueError
            If a sensed drone is not ``(id, x, y)`` with finite coordinates.
        """
        D = self.params.safe_distance
        taken = set(used)
        scored = []
        for item in proximity:
            j, x, y = int(item[0]), float(item[1]), float(item[2])
            if not (math.isfinite(x) and math.isfinite(y)):
                raise ValueError(f"sensed drone {j} has a non-finite position")
            if j not in taken:
                scored.append((distance_barrier(x, y, D), j, x, y))
        scored.sort(key=lambda s: (s[0], s[1]))
        return scored[: self.params.max_proximity]

    def solve(
        self,
        neighbors: Sequence[tuple[int, float, float]],
        u_des: Sequence[float],
        proximity: Sequence[tuple[int, float, float]] = (),
    ) -> CbfResult:
        """Filter the desired command ``u_des`` through the FOV CBF QP (eq. 11).

        Parameters
        ----------
        neighbors : sequence of (id, x, y)
            Detected neighbours (the camera's FOV sector) in the body frame, m.
        u_des : (vx, vy, omega)
            The task controller's body-frame command u*.
        proximity : sequence of (id, x, y), optional
            Drones sensed by the all-round proximity sensor, body frame, m. Those that did not enter as FOV
            neighbours get the distance row alone (:meth:`select_proximity`).

        Returns
        -------
        CbfResult
            Always a finite command; ``status`` says how it was found.
        """
        start = time.perf_counter_ns()
        p = self.params
        try:
            u_star = [float(v) for v in u_des]
            chosen = self._select(neighbors)
        except (ValueError, TypeError, IndexError):
            return self._hold(start)
        if len(u_star) != 3 or not all(math.isfinite(v) for v in u_star):
            return self._hold(start)
        t = self._tan_half
        cbf_rows, cbf_g, used, h_report = [], [], [], []
        for _, j, x, y, h, norms in chosen:
            if len(h) == 4:  # the range row after the paper's three
                cbf_rows += (*constraint_matrix(x, y, t), range_constraint_row(x, y))
                cbf_g += (*constraint_rhs(h[:3], norms[:3], p), range_rhs(h[3], norms[3], p))
            else:
                cbf_rows += constraint_matrix(x, y, t)
                cbf_g += constraint_rhs(h, norms, p)
            used.append(j)
            h_report.append((j, *h))
        k_fov = len(cbf_rows)
        prox: list[int] = []
        if proximity:
            try:
                sensed = self.select_proximity(proximity, used)
            except (ValueError, TypeError, IndexError):
                return self._hold(start)
            for _, j, x, y in sensed:
                row, rhs = distance_row(x, y, p)
                cbf_rows.append(row)
                cbf_g.append(rhs)
                prox.append(j)
        return self._solve_rows(
            start, u_star, cbf_rows, cbf_g, used, h_report, k_fov, prox, p.rows_per_neighbor
        )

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

    def select_robust(self, inputs: Sequence[NeighborInput]) -> list[tuple[float, NeighborInput]]:
        """The at most ``max_neighbors`` inputs of lowest margin over their discs
        (:func:`~swarm_runtime.control.robust_rows.margin_over_disc`; with the range row, h4 counts too),
        ties broken by id: ``[(margin, input), ...]``.

        Raises
        ------
        ValueError
            If an input has a non-finite position, radius, velocity or bound, or a negative radius or bound.
        """
        t, D = self._tan_half, self.params.safe_distance
        R = self._range_of_rows()
        scored = []
        for n in inputs:
            values = (n.x, n.y, n.r, n.vx, n.vy, 0.0 if n.e is None else n.e)
            if not all(math.isfinite(v) for v in values) or n.r < 0 or (n.e is not None and n.e < 0):
                raise ValueError(f"neighbour {n.id} has a non-finite or negative input")
            h = fov_barrier(n.x, n.y, t, D)
            norms = barrier_gradient_norms(n.x, n.y, t)
            margin = fov_margin(h, norms)
            if R is not None:
                h4 = R * R - (n.x * n.x + n.y * n.y)
                margin = min(margin, h4 / max(norms[2], 1e-12))
            scored.append((margin_over_disc(margin, n.r), n))
        scored.sort(key=lambda s: (s[0], s[1].id))
        return scored[: self.params.max_neighbors]

    def solve_robust(
        self,
        inputs: Sequence[NeighborInput],
        u_des: Sequence[float],
        proximity: Sequence[tuple[int, float, float, float]] = (),
    ) -> CbfResult:
        """The QP with each FOV neighbour's rows robust over its disc, worst-case or estimated
        (:mod:`~swarm_runtime.control.robust_rows`): what tracks and the estimated model feed.

        Parameters
        ----------
        inputs : sequence of NeighborInput
            Per FOV neighbour: body-frame position, disc radius, body-frame velocity estimate and bound
            (``e = None``: the worst case).
        u_des : (vx, vy, omega)
            The task controller's body-frame command u*.
        proximity : sequence of (id, x, y, r), optional
            Sensed drones with their discs: those not among the used FOV neighbours get the robust distance
            row, lowest h3 over the disc first.

        Returns
        -------
        CbfResult
            As :meth:`solve`; ``inputs`` holds ``[id, x, y, r, vx, vy, e]`` of each used neighbour (``e =
            v_max`` for the worst case), in the order of ``used``.
        """
        if not self._robust:
            raise ParameterError(
                "solve_robust needs a FovCbf made with robust=True (its QP has two more rows a neighbour)"
            )
        start = time.perf_counter_ns()
        p = self.params
        try:
            u_star = [float(v) for v in u_des]
            chosen = self.select_robust(inputs)
        except (ValueError, TypeError, IndexError, AttributeError):
            return self._hold(start)
        if len(u_star) != 3 or not all(math.isfinite(v) for v in u_star):
            return self._hold(start)
        c = self._row_constants
        t, D, R = self._tan_half, p.safe_distance, self._range_of_rows()
        cbf_rows, cbf_g, used, h_report, report = [], [], [], [], []
        for _, n in chosen:
            # Rows h1, h2 (omega coefficient's lower end), h3, [h4], then h1, h2 at its upper end: the
            # paper's layout first, so that row 2 is the distance row and row names carry over.
            x, y, r, vx, vy, e = n.x, n.y, n.r, n.vx, n.vy, n.e
            row1, row1_hi, g1 = robust_rows.fov_side_rows(x, y, r, 1, c, vx, vy, e)
            row2, row2_hi, g2 = robust_rows.fov_side_rows(x, y, r, -1, c, vx, vy, e)
            row3, g3 = robust_rows.distance_row(x, y, r, c)
            cbf_rows += (row1, row2, row3)
            cbf_g += (g1, g2, g3)
            h = fov_barrier(x, y, t, D)
            if R is not None:
                row4, g4 = robust_rows.range_row(x, y, r, c, vx, vy, e)
                cbf_rows.append(row4)
                cbf_g.append(g4)
                h = (*h, R * R - (x * x + y * y))
            cbf_rows += (row1_hi, row2_hi)
            # With r = 0 both ends coincide: the copies are held 1 m/s looser (never active), not duplicated
            # (a duplicate row would make the active set rank-deficient).
            cbf_g += (g1, g2) if r else (g1 - 1.0, g2 - 1.0)
            used.append(n.id)
            h_report.append((n.id, *h))
            report.append(tuple(n.as_list(p.v_max)))
        k_fov = len(cbf_rows)
        prox: list[int] = []
        if proximity and p.max_proximity:
            taken = set(used)
            ranked = []
            try:
                for item in proximity:
                    j, x, y, r = int(item[0]), float(item[1]), float(item[2]), float(item[3])
                    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(r) and r >= 0):
                        raise ValueError(f"sensed drone {j} has a non-finite position or radius")
                    if j not in taken:
                        lo = max((x * x + y * y) ** 0.5 - r, 0.0) if r else None
                        h3 = distance_barrier(x, y, D) if lo is None else lo * lo - D * D
                        ranked.append((h3, j, x, y, r))
            except (ValueError, TypeError, IndexError):
                return self._hold(start)
            ranked.sort(key=lambda s: (s[0], s[1]))
            for _, j, x, y, r in ranked[: p.max_proximity]:
                row, rhs = robust_rows.distance_row(x, y, r, c)
                cbf_rows.append(row)
                cbf_g.append(rhs)
                prox.append(j)
        res = self._solve_rows(start, u_star, cbf_rows, cbf_g, used, h_report, k_fov, prox, self._rows_robust)
        res.__dict__["inputs"] = tuple(report)
        return res

    def _range_of_rows(self) -> float | None:
        """R when the range row is on (DESIGN.md), else None."""
        p = self.params
        return p.detection_range if getattr(p, "range_row", False) else None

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
        _fill_result(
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
        _fill_result(res, (0.0, 0.0, 0.0), "hold", used, tuple(h_report), elapsed, "none", prox, None)
        return res


def _fill_result(res: CbfResult, u, status, used, h, solve_us, solver, proximity, slack) -> None:
    """Fill a ``CbfResult`` made with ``object.__new__``: the same object as ``CbfResult(...)`` at a third
    of the cost (a frozen dataclass's ``__init__`` sets each of its ten fields through
    ``object.__setattr__``; that was a microsecond of every solve). ``slack``: (delta_f, delta_d) or None."""
    slack_fov, slack_distance = (0.0, 0.0) if slack is None else (float(slack[0]), float(slack[1]))
    res.__dict__.update(
        u=u,
        status=status,
        used=used,
        h=h,
        solve_us=solve_us,
        max_slack=slack_distance if slack_distance > slack_fov else slack_fov,
        solver=solver,
        proximity=proximity,
        slack_fov=slack_fov,
        slack_distance=slack_distance,
        inputs=(),
    )
