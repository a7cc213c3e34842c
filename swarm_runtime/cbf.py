"""The FOV CBF quadratic program of the paper (eqs. 3-11), solved with a persistent OSQP instance."""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import osqp
import scipy.sparse as sp

from .errors import ParameterError


@dataclass(frozen=True)
class CbfParams:
    """Parameters of the FOV CBF; the defaults are the paper's experimental values (Sec. VI-A).

    Parameters
    ----------
    beta_deg : float
        Field-of-view angle beta, degrees, in (0, 180).
    safe_distance : float
        Minimum distance D between drones, m (> 0).
    v_max : float
        Speed bound of every drone, m/s: the worst-case speed of a neighbour and the own planar speed limit.
    omega_max : float
        Bound on the own yaw rate |omega|, rad/s.
    gamma_f : float
        Gain of the FOV rows, alpha = gamma_f h^3 (eq. 5).
    gamma_s : float
        Gain of the distance row, alpha = gamma_s h (eq. 5).
    max_neighbors : int
        At most this many neighbours (lowest margin first) enter the QP.
    H : tuple of 3 floats
        Diagonal of the cost matrix of eq. (4), on (vx, vy, omega).
    speed_polygon_sides : int
        Sides of the regular polygon inscribed in the disc of radius v_max that bounds the planar speed.
    slack_weight : float
        Penalty per unit squared slack in the relaxed QP (used only when the hard QP is infeasible).
    """

    beta_deg: float = 100.0
    safe_distance: float = 0.5
    v_max: float = 0.1
    omega_max: float = 1.0
    gamma_f: float = 1.0
    gamma_s: float = 2.0
    max_neighbors: int = 5
    H: tuple[float, float, float] = (1.0, 1.0, 0.05)
    speed_polygon_sides: int = 8
    slack_weight: float = 100.0

    def __post_init__(self) -> None:
        def positive(name: str) -> None:
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ParameterError(f"{name} must be a finite number > 0, got {value!r}")

        if not (isinstance(self.beta_deg, int | float) and 0.0 < self.beta_deg < 180.0):
            raise ParameterError(f"beta_deg must be in (0, 180) degrees, got {self.beta_deg!r}")
        for name in ("safe_distance", "v_max", "omega_max", "gamma_f", "gamma_s", "slack_weight"):
            positive(name)
        if (
            isinstance(self.max_neighbors, bool)
            or not isinstance(self.max_neighbors, int)
            or self.max_neighbors < 0
        ):
            raise ParameterError(f"max_neighbors must be an int >= 0, got {self.max_neighbors!r}")
        if (
            isinstance(self.speed_polygon_sides, bool)
            or not isinstance(self.speed_polygon_sides, int)
            or self.speed_polygon_sides < 3
        ):
            raise ParameterError(f"speed_polygon_sides must be an int >= 3, got {self.speed_polygon_sides!r}")
        H = tuple(self.H)
        if len(H) != 3 or not all(isinstance(v, int | float) and math.isfinite(v) and v > 0 for v in H):
            raise ParameterError(f"H must be 3 finite numbers > 0, got {self.H!r}")
        object.__setattr__(self, "H", tuple(float(v) for v in H))

    @property
    def half_fov_tan(self) -> float:
        """t = tan(beta / 2)."""
        return math.tan(math.radians(self.beta_deg) / 2.0)


# ------------------------------------------------------------------------------------------ the equations


def fov_barrier(xs: np.ndarray, ys: np.ndarray, tan_half: float, safe_distance: float) -> np.ndarray:
    """Eq. (3): the barrier values ``h = [t x + y, t x - y, x^2 + y^2 - D^2]`` per neighbour.

    Parameters
    ----------
    xs, ys : (n,) arrays
        Neighbour positions in the body frame (x forward, y left), m.
    tan_half : float
        ``t = tan(beta / 2)``.
    safe_distance : float
        D, m.

    Returns
    -------
    (n, 3) array
        ``h1 >= 0`` keeps the neighbour left of the right FOV border, ``h2 >= 0`` right of the left
        border, ``h3 >= 0`` at least D away.
    """
    return np.column_stack((tan_half * xs + ys, tan_half * xs - ys, xs * xs + ys * ys - safe_distance**2))


def barrier_gradient_norms(xs: np.ndarray, ys: np.ndarray, tan_half: float) -> np.ndarray:
    """``||grad h_k||`` with respect to the neighbour position: ``[sqrt(t^2+1), sqrt(t^2+1), 2 ||p||]``."""
    side = math.sqrt(tan_half * tan_half + 1.0)
    return np.column_stack((np.full_like(xs, side), np.full_like(xs, side), 2.0 * np.hypot(xs, ys)))


def constraint_matrix(xs: np.ndarray, ys: np.ndarray, tan_half: float) -> np.ndarray:
    """Eq. (10): ``A_c`` with ``h_dot = A_c u + grad h . v_j`` per neighbour, u = [vx, vy, omega].

    The relative position in the body frame evolves as ``p_dot = -[vx, vy] - omega J p + v_j`` with
    ``J p = (-y, x)`` (eqs. 7-8), which gives the rows ``[-t, -1, t y - x]``, ``[-t, 1, t y + x]``,
    ``[-2x, -2y, 0]``.

    Returns
    -------
    (n, 3, 3) array
        Row k of block j is the gradient of ``h_k`` of neighbour j with respect to u.
    """
    n = xs.shape[0]
    A = np.empty((n, 3, 3))
    A[:, 0, 0] = -tan_half
    A[:, 0, 1] = -1.0
    A[:, 0, 2] = tan_half * ys - xs
    A[:, 1, 0] = -tan_half
    A[:, 1, 1] = 1.0
    A[:, 1, 2] = tan_half * ys + xs
    A[:, 2, 0] = -2.0 * xs
    A[:, 2, 1] = -2.0 * ys
    A[:, 2, 2] = 0.0
    return A


def class_k(h: np.ndarray, gamma_f: float, gamma_s: float) -> np.ndarray:
    """Eq. (5): the extended class-K functions ``alpha = [gamma_F h1^3, gamma_F h2^3, gamma_S h3]``."""
    return np.column_stack((gamma_f * h[:, 0] ** 3, gamma_f * h[:, 1] ** 3, gamma_s * h[:, 2]))


def worst_case_neighbor_term(grad_norms: np.ndarray, v_max: float) -> np.ndarray:
    """Eqs. (8)-(9): the worst a neighbour moving at speed ``v_max`` can do to each ``h_k``.

    ``min over ||v_j|| <= v_max of grad h_k . v_j = -v_max ||grad h_k||`` (moving towards the nearest
    border), so the row's right-hand side grows by ``v_max ||grad h_k||``.
    """
    return v_max * grad_norms


def constraint_rhs(h: np.ndarray, grad_norms: np.ndarray, params: CbfParams) -> np.ndarray:
    """Eq. (11)'s right-hand side: ``A_c u >= -alpha(h) + v_max ||grad h||`` per row, shape (n, 3)."""
    return -class_k(h, params.gamma_f, params.gamma_s) + worst_case_neighbor_term(grad_norms, params.v_max)


def fov_margin(h: np.ndarray, grad_norms: np.ndarray) -> np.ndarray:
    """A neighbour's margin: ``min_k h_k / ||grad h_k||``, its distance to the nearest border of the safe set."""
    safe_norms = np.maximum(grad_norms, 1e-12)
    return np.min(h / safe_norms, axis=1)


def speed_polygon(v_max: float, sides: int) -> tuple[np.ndarray, float]:
    """The planar speed limit as half-planes ``normals @ [vx, vy] <= offset``.

    A regular polygon with ``sides`` vertices on the circle of radius ``v_max``, one vertex on the body
    x axis; the edge between vertices k and k+1 has outward normal at angle ``(2k+1) pi / sides`` and lies
    ``v_max cos(pi / sides)`` from the origin.
    """
    angles = (2.0 * np.arange(sides) + 1.0) * math.pi / sides
    return np.column_stack((np.cos(angles), np.sin(angles))), v_max * math.cos(math.pi / sides)


# ------------------------------------------------------------------------------------------ the solver


@dataclass(frozen=True)
class CbfResult:
    """The answer of :meth:`FovCbf.solve`.

    Attributes
    ----------
    u : (vx, vy, omega)
        The safe body-frame command; always finite.
    status : str
        ``optimal`` (hard QP solved), ``unconstrained`` (no neighbour entered), ``relaxed`` (hard QP
        infeasible: the slack relaxation was solved), ``hold`` (the solver failed: u = 0).
    used : tuple of int
        Ids of the neighbours that entered the QP, lowest margin first.
    h : tuple of (id, h1, h2, h3)
        Eq. (3) values of the used neighbours.
    solve_us : float
        Wall time of the whole call, microseconds.
    max_slack : float
        Largest slack of the relaxed QP (0 unless ``relaxed``).
    """

    u: tuple[float, float, float]
    status: str
    used: tuple[int, ...]
    h: tuple[tuple[int, float, float, float], ...]
    solve_us: float
    max_slack: float = 0.0

    @property
    def found(self) -> bool:
        """True when a QP solution (hard or relaxed) was found."""
        return self.status != "hold"


#: OSQP settings of every FovCbf instance (passed to its own solver: nothing process-global). OSQP's own
#: polishing prints to stdout, so it is off; :func:`polish_active_set` does the same job in numpy.
OSQP_SETTINGS: dict[str, object] = {
    "verbose": False,
    "polishing": False,
    "eps_abs": 1e-6,
    "eps_rel": 1e-6,
    "eps_prim_inf": 1e-6,
    "eps_dual_inf": 1e-6,
    "max_iter": 4000,
    "warm_starting": True,
    "check_termination": 5,
}

#: The relaxed QP is badly scaled (slack weight against H) and rare: let ADMM run longer on it.
RELAXED_MAX_ITER = 40000

#: Constraint and multiplier tolerances of the exact polish.
_FEAS_TOL = 1e-9
_DUAL_TOL = 1e-9


def polish_active_set(
    P_diag: np.ndarray,
    q: np.ndarray,
    A: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
) -> np.ndarray | None:
    """Exact solution of ``min 1/2 x'Px + q'x, lower <= A x <= upper`` on the active set OSQP found.

    The active set is read from the sign of OSQP's multipliers (``y < 0``: lower bound, ``y > 0``: upper
    bound); the equality-constrained KKT system is solved exactly and the answer is accepted only when it
    is primal feasible and its multipliers have the right signs, i.e. it is the exact optimum.

    Returns
    -------
    array or None
        The polished solution, or None when the guessed active set does not certify optimality.
    """
    scale = max(1.0, float(np.max(np.abs(y)))) if y.size else 1.0
    lower_active = y < -1e-7 * scale
    upper_active = y > 1e-7 * scale
    active = lower_active | upper_active
    d_inv = 1.0 / P_diag
    if not active.any():
        x_star = -d_inv * q
        nu = np.zeros(0)
    else:
        Ak = A[active]
        bk = np.where(lower_active, lower, upper)[active]
        M = (Ak * d_inv) @ Ak.T
        rhs = -(bk + Ak @ (d_inv * q))
        try:
            nu = np.linalg.solve(M, rhs)
        except np.linalg.LinAlgError:
            nu = np.linalg.lstsq(M, rhs, rcond=None)[0]
        x_star = -d_inv * (q + Ak.T @ nu)
        signs = np.where(lower_active[active], -nu, nu)
        if np.any(signs < -_DUAL_TOL * scale):
            return None
    Ax = A @ x_star
    tol = _FEAS_TOL * (1.0 + np.abs(Ax))
    if np.any(Ax < lower - tol) or np.any(Ax > upper + tol) or not np.all(np.isfinite(x_star)):
        return None
    return x_star


class _PersistentQp:
    """One OSQP instance with a fixed sparsity pattern, updated in place every call (warm start)."""

    def __init__(self, P_diag: np.ndarray, pattern: np.ndarray, **overrides: object) -> None:
        self.P_diag = P_diag
        self.n = P_diag.size
        self.m = pattern.shape[0]
        # CSC order of the structural nonzeros: column-major over `pattern`.
        cols, rows = np.nonzero(pattern.T)
        self.rows, self.cols = rows, cols
        indptr = np.concatenate(([0], np.cumsum(pattern.sum(axis=0)))).astype(np.int64)
        A = sp.csc_matrix((np.ones(rows.size), rows, indptr), shape=pattern.shape)
        self.solver = osqp.OSQP()
        self.solver.setup(
            sp.csc_matrix(np.diag(P_diag)),
            np.zeros(self.n),
            A,
            np.full(self.m, -np.inf),
            np.full(self.m, np.inf),
            **{**OSQP_SETTINGS, **overrides},
        )
        # The extension object behind the public wrapper: its update/solve skip the wrapper's per-call
        # bookkeeping (derivative cache, info namespace), a third of the cost of a 3-variable solve.
        self._ext = getattr(self.solver, "_solver", None)
        if not all(hasattr(self._ext, a) for a in ("update_data_vec", "update_data_mat", "solve", "info")):
            self._ext = None
        self.iterations = 0

    def solve(self, q: np.ndarray, A: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray | None:
        """Update and solve; return the exact (polished) or OSQP solution, or None if not solved."""
        lower_c = np.maximum(lower, -_OSQP_INF)
        upper_c = np.minimum(upper, _OSQP_INF)
        Ax = A[self.rows, self.cols]
        if self._ext is not None:
            self._ext.update_data_vec(q=q, l=lower_c, u=upper_c)
            self._ext.update_data_mat(P_x=None, P_i=None, A_x=Ax, A_i=None)
            self._ext.solve()
            status = self._ext.info.status_val
            self.iterations = self._ext.info.iter
            x, y = self._ext.solution.x, self._ext.solution.y
        else:  # pragma: no cover - public API fallback for other osqp builds
            self.solver.update(q=q, Ax=Ax, l=lower, u=upper)
            res = self.solver.solve(raise_error=False)
            status, x, y = res.info.status_val, res.x, res.y
            self.iterations = res.info.iter
        if status not in _SOLVED:
            return None
        x = np.array(x)
        polished = polish_active_set(self.P_diag, q, A, lower, upper, x, np.array(y))
        if polished is not None:
            return polished
        # An unpolished answer is trusted only when OSQP itself says it converged to tolerance.
        if status != _SOLVED[0] or not np.all(np.isfinite(x)):
            return None
        return x


class FovCbf:
    """The FOV CBF safety filter of one drone: neighbours in, the closest safe command out (eq. 11).

    OSQP is set up once, for ``max_neighbors`` neighbours, and each :meth:`solve` updates the problem in
    place (warm start). Rows: 3 CBF rows per neighbour slot (unused slots are switched off), the speed
    polygon and the yaw-rate bound. The relaxation, used only when the hard QP is infeasible, adds one
    slack per CBF row with cost ``slack_weight * s^2``; the speed limits are never relaxed.

    Parameters
    ----------
    params : CbfParams
        Parameters; the defaults are the paper's.
    """

    def __init__(self, params: CbfParams | None = None) -> None:
        self.params = params if params is not None else CbfParams()
        p = self.params
        self._tan_half = p.half_fov_tan
        self._H = np.array(p.H)
        self._normals, self._offset = speed_polygon(p.v_max, p.speed_polygon_sides)
        m_cbf = 3 * p.max_neighbors
        m_speed = p.speed_polygon_sides + 1
        self._m_cbf = m_cbf
        # Hard QP over u.
        hard_pattern = np.zeros((m_cbf + m_speed, 3), dtype=bool)
        hard_pattern[:m_cbf, :] = True
        hard_pattern[m_cbf : m_cbf + p.speed_polygon_sides, :2] = True
        hard_pattern[-1, 2] = True
        self._hard = _PersistentQp(2.0 * self._H, hard_pattern)
        self._A_hard = np.zeros((m_cbf + m_speed, 3))
        self._A_hard[m_cbf : m_cbf + p.speed_polygon_sides, :2] = self._normals
        self._A_hard[-1, 2] = 1.0
        self._upper_hard = np.full(m_cbf + m_speed, np.inf)
        self._upper_hard[m_cbf : m_cbf + p.speed_polygon_sides] = self._offset
        self._upper_hard[-1] = p.omega_max
        self._lower_hard = np.full(m_cbf + m_speed, -np.inf)
        self._lower_hard[-1] = -p.omega_max
        # Relaxed QP over [u, s]: rows CBF (A u + s >= b), s >= 0, speed, yaw rate.
        self._relaxed: _PersistentQp | None = None
        if m_cbf:
            n = 3 + m_cbf
            relaxed_pattern = np.zeros((2 * m_cbf + m_speed, n), dtype=bool)
            relaxed_pattern[:m_cbf, :3] = True
            relaxed_pattern[:m_cbf, 3:] = np.eye(m_cbf, dtype=bool)
            relaxed_pattern[m_cbf : 2 * m_cbf, 3:] = np.eye(m_cbf, dtype=bool)
            relaxed_pattern[2 * m_cbf :, :3] = hard_pattern[m_cbf:]
            P_diag = np.concatenate((2.0 * self._H, np.full(m_cbf, 2.0 * p.slack_weight)))
            self._relaxed = _PersistentQp(P_diag, relaxed_pattern, max_iter=RELAXED_MAX_ITER)
            self._A_relaxed = np.zeros((2 * m_cbf + m_speed, n))
            self._A_relaxed[:m_cbf, 3:] = np.eye(m_cbf)
            self._A_relaxed[m_cbf : 2 * m_cbf, 3:] = np.eye(m_cbf)
            self._A_relaxed[2 * m_cbf :, :3] = self._A_hard[m_cbf:]
            self._lower_relaxed = np.concatenate(
                (np.full(m_cbf, -np.inf), np.zeros(m_cbf), self._lower_hard[m_cbf:])
            )
            self._upper_relaxed = np.concatenate((np.full(2 * m_cbf, np.inf), self._upper_hard[m_cbf:]))

    def select(
        self, neighbors: Sequence[tuple[int, float, float]]
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pick the at most ``max_neighbors`` neighbours with the lowest margin.

        Returns
        -------
        ids, xs, ys : arrays
            The selected neighbours, lowest margin first (ties broken by id).
        """
        if not neighbors:
            return np.zeros(0, dtype=int), np.zeros(0), np.zeros(0)
        arr = np.asarray(neighbors, dtype=float).reshape(-1, 3)
        ids, xs, ys = arr[:, 0].astype(int), arr[:, 1], arr[:, 2]
        h = fov_barrier(xs, ys, self._tan_half, self.params.safe_distance)
        margins = fov_margin(h, barrier_gradient_norms(xs, ys, self._tan_half))
        order = np.lexsort((ids, margins))[: self.params.max_neighbors]
        return ids[order], xs[order], ys[order]

    def solve(self, neighbors: Sequence[tuple[int, float, float]], u_des: Sequence[float]) -> CbfResult:
        """Filter the desired command ``u_des`` through the FOV CBF QP (eq. 11).

        Parameters
        ----------
        neighbors : sequence of (id, x, y)
            Detected neighbours in the body frame, m.
        u_des : (vx, vy, omega)
            The task controller's body-frame command u*.

        Returns
        -------
        CbfResult
            Always a finite command; ``status`` says how it was found.
        """
        start = time.perf_counter_ns()
        p = self.params
        u_star = np.asarray(u_des, dtype=float).reshape(3)
        try:
            ids, xs, ys = self.select(neighbors)
        except (ValueError, TypeError):
            return self._hold(start, (), ())
        if not (np.all(np.isfinite(u_star)) and np.all(np.isfinite(xs)) and np.all(np.isfinite(ys))):
            return self._hold(start, (), ())
        n_used = ids.size
        h = fov_barrier(xs, ys, self._tan_half, p.safe_distance)
        used = tuple(int(j) for j in ids)
        h_report = tuple((int(j), float(a), float(b), float(c)) for j, (a, b, c) in zip(ids, h, strict=True))
        rows = 3 * n_used
        A = self._A_hard
        lower = self._lower_hard
        A[: self._m_cbf] = 0.0
        lower[: self._m_cbf] = -np.inf
        if n_used:
            A[:rows] = constraint_matrix(xs, ys, self._tan_half).reshape(rows, 3)
            rhs = constraint_rhs(h, barrier_gradient_norms(xs, ys, self._tan_half), p).reshape(rows)
            lower[:rows] = rhs
        q = -2.0 * self._H * u_star
        x = self._hard.solve(q, A, lower, self._upper_hard)
        if x is not None:
            status = "optimal" if n_used else "unconstrained"
            return self._result(x, status, used, h_report, start)
        if n_used and self._relaxed is not None:
            Ar = self._A_relaxed
            lr = self._lower_relaxed
            Ar[: self._m_cbf, :3] = A[: self._m_cbf]
            lr[: self._m_cbf] = lower[: self._m_cbf]
            qr = np.concatenate((q, np.zeros(self._m_cbf)))
            x = self._relaxed.solve(qr, Ar, lr, self._upper_relaxed)
            if x is not None:
                slack = float(np.max(x[3 : 3 + rows])) if rows else 0.0
                return self._result(x, "relaxed", used, h_report, start, max(slack, 0.0))
        return self._hold(start, used, h_report)

    def _result(self, x, status, used, h_report, start, max_slack: float = 0.0) -> CbfResult:
        u = (float(x[0]), float(x[1]), float(x[2]))
        elapsed = (time.perf_counter_ns() - start) / 1000.0
        return CbfResult(u, status, used, h_report, elapsed, max_slack)

    def _hold(self, start, used, h_report) -> CbfResult:
        elapsed = (time.perf_counter_ns() - start) / 1000.0
        return CbfResult((0.0, 0.0, 0.0), "hold", tuple(used), tuple(h_report), elapsed)


_SOLVED = (int(osqp.SolverStatus.OSQP_SOLVED), int(osqp.SolverStatus.OSQP_SOLVED_INACCURATE))
_OSQP_INF = float(osqp.constant("OSQP_INFTY"))
