"""The FOV CBF quadratic program of the paper (eqs. 3-11), solved with a persistent OSQP instance.

:class:`FovCbf`, the library API (DESIGN.md), put together from modules of one concept each:

- :mod:`~swarm_runtime.control.params`: :class:`CbfParams`;
- :mod:`~swarm_runtime.control.selection`: which neighbours enter the QP;
- :mod:`~swarm_runtime.control.barrier` and :mod:`~swarm_runtime.control.robust_rows`: the rows, one function
  per equation (re-exported here); :mod:`~swarm_runtime.control.qp_build` assembles them;
- :mod:`~swarm_runtime.control.qp_steps` (steps 0-3), :mod:`~swarm_runtime.control.relaxation` (step 4) and
  :mod:`~swarm_runtime.control.cbf_qp` (the QP's data and its OSQP instance): the solve;
- :mod:`~swarm_runtime.control.cbf_result`: :class:`CbfResult`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence

import numpy as np

from swarm_runtime.control import active_set, kernels, qp_build, robust_rows, selection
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
from swarm_runtime.control.cbf_qp import OSQP_SETTINGS, _PersistentQp
from swarm_runtime.control.cbf_result import CbfResult
from swarm_runtime.control.dynamics_rows import OwnTwist
from swarm_runtime.control.kernels import warm
from swarm_runtime.control.params import NEIGHBOR_MODELS, RELAXATIONS, CbfParams
from swarm_runtime.control.qp_steps import CompiledState, ExactSteps
from swarm_runtime.control.relaxation import RELAX_MARGIN, RelaxationSteps
from swarm_runtime.control.robust_rows import NeighborInput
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


class FovCbf(ExactSteps, RelaxationSteps):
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
        # The compiled steps 0 and 0b of solve (kernels.cbf_step), with their arrays; None without numba.
        self._compiled: CompiledState | None = None
        if kernels.COMPILED:
            if "cbf" not in warm.WARM:
                warm.warm_up(("cbf",))
            side = barrier_gradient_norms(0.0, 0.0, self._tan_half)[0]
            self._compiled = CompiledState(
                p, side, self._d_inv, self._limit_rows, self._limit_g, self._limit_norms
            )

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
        p = self.params
        R = p.detection_range if p.range_row else None
        return selection.rank_fov(neighbors, self._tan_half, p.safe_distance, R, p.max_neighbors)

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
        p = self.params
        return selection.rank_proximity(proximity, used, p.safe_distance, p.max_proximity)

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
        except (ValueError, TypeError, IndexError):
            return self._hold(start)
        if self._compiled is not None and self._last_relaxed is None and len(u_star) == 3:
            # Steps 0 and 0b compiled, the same operations (kernels.cbf_step); None: the steps below decide.
            res = self._solve_compiled(start, neighbors, u_star, proximity)
            if res is not None:
                return res
        try:
            chosen = self._select(neighbors)
        except (ValueError, TypeError, IndexError):
            return self._hold(start)
        if len(u_star) != 3 or not all(math.isfinite(v) for v in u_star):
            return self._hold(start)
        rows = qp_build.paper_rows(chosen, self._tan_half, p)
        if proximity:
            try:
                sensed = self.select_proximity(proximity, rows.used)
            except (ValueError, TypeError, IndexError):
                return self._hold(start)
            qp_build.proximity_rows(rows, sensed, p)
        return self._solve_rows(
            start,
            u_star,
            rows.rows,
            rows.g,
            rows.used,
            rows.h_report,
            rows.k_fov,
            rows.prox,
            p.rows_per_neighbor,
        )

    def select_robust(self, inputs: Sequence[NeighborInput]) -> list[tuple[float, NeighborInput]]:
        """The at most ``max_neighbors`` inputs of lowest margin over their discs
        (:func:`~swarm_runtime.control.robust_rows.margin_over_disc`; with the range row, h4 counts too),
        ties broken by id: ``[(margin, input), ...]``.

        Raises
        ------
        ValueError
            If an input has a non-finite position, radius, velocity or bound, or a negative radius or bound.
        """
        p = self.params
        return selection.rank_robust(
            inputs, self._tan_half, p.safe_distance, self._range_of_rows(), p.max_neighbors
        )

    def solve_robust(
        self,
        inputs: Sequence[NeighborInput],
        u_des: Sequence[float],
        proximity: Sequence[tuple[int, float, float, float]] = (),
        twist: Sequence[float] | None = None,
    ) -> CbfResult:
        """The QP with each FOV neighbour's rows robust over its disc, worst-case or estimated
        (:mod:`~swarm_runtime.control.robust_rows`): what tracks, the estimated model and the lag model feed.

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
        twist : (vx, vy, omega), optional
            The drone's measured body-frame velocity and yaw rate: required with ``dynamics = "lag"``, whose
            rows are the second-order rows of :mod:`~swarm_runtime.control.dynamics_rows`; ignored otherwise.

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
        own = None
        if p.lag:
            if twist is None:
                raise ParameterError("dynamics = 'lag' needs the drone's measured twist (vx, vy, omega)")
            try:
                own = OwnTwist(float(twist[0]), float(twist[1]), float(twist[2]))
            except (ValueError, TypeError, IndexError):
                return self._hold(start)
            if len(twist) != 3 or not all(math.isfinite(v) for v in (own.vx, own.vy, own.omega)):
                return self._hold(start)
        c = self._row_constants
        rows = qp_build.robust_fov_rows(chosen, c, p, self._range_of_rows(), own)
        if proximity and p.max_proximity:
            try:
                ranked = selection.rank_robust_proximity(
                    proximity, rows.used, p.safe_distance, p.max_proximity
                )
            except (ValueError, TypeError, IndexError):
                return self._hold(start)
            qp_build.robust_proximity_rows(rows, ranked, c, own)
        res = self._solve_rows(
            start,
            u_star,
            rows.rows,
            rows.g,
            rows.used,
            rows.h_report,
            rows.k_fov,
            rows.prox,
            self._rows_robust,
        )
        res.__dict__["inputs"] = tuple(rows.inputs)
        return res

    def _range_of_rows(self) -> float | None:
        """R when the range row is on (DESIGN.md), else None."""
        p = self.params
        return p.detection_range if getattr(p, "range_row", False) else None
