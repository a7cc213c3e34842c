"""The FOV CBF quadratic program of the paper (eqs. 3-11), solved with a persistent OSQP instance."""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from itertools import combinations

import numpy as np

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

    def __post_init__(self) -> None:
        def positive(name: str) -> None:
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ParameterError(f"{name} must be a finite number > 0, got {value!r}")

        if not (isinstance(self.beta_deg, int | float) and 0.0 < self.beta_deg < 180.0):
            raise ParameterError(f"beta_deg must be in (0, 180) degrees, got {self.beta_deg!r}")
        for name in ("safe_distance", "v_max", "omega_max", "gamma_f", "gamma_s"):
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
        infeasible: the least uniformly loosened QP was solved), ``hold`` (the solver failed: u = 0).
    used : tuple of int
        Ids of the neighbours that entered the QP, lowest margin first.
    h : tuple of (id, h1, h2, h3)
        Eq. (3) values of the used neighbours.
    solve_us : float
        Wall time of the whole call, microseconds.
    max_slack : float
        How much every CBF row was loosened (0 unless ``relaxed``).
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
    "eps_abs": 1e-5,
    "eps_rel": 1e-5,
    "eps_prim_inf": 1e-9,
    "eps_dual_inf": 1e-9,
    "max_iter": 200,
    "warm_starting": True,
    "check_termination": 5,
}


#: ADMM rounds of ``max_iter`` iterations each (see :meth:`_PersistentQp.solve`).
HARD_ROUNDS = 10
#: Extra loosening of every CBF row in the relaxed QP, beyond the least feasible amount.
RELAX_MARGIN = 1e-6
#: A least relaxation this small means the hard QP is feasible (the LP's own tolerance is 1e-7).
_FEASIBLE_DELTA = 1e-7

#: Constraint and multiplier tolerances of the exact polish.
_FEAS_TOL = 1e-9
_DUAL_TOL = 1e-9


_NEED_NUMPY = object()


def _solve_small(M: list[list[float]], rhs: list[float]) -> list[float] | None:
    """Gaussian elimination with partial pivoting for k <= 3; None if (numerically) singular."""
    k = len(rhs)
    a = [row[:] + [rhs[i]] for i, row in enumerate(M)]
    for col in range(k):
        piv = max(range(col, k), key=lambda r: abs(a[r][col]))
        if abs(a[piv][col]) < 1e-13 * max(1.0, max(abs(v) for row in M for v in row)):
            return None
        a[col], a[piv] = a[piv], a[col]
        for r in range(col + 1, k):
            f = a[r][col] / a[col][col]
            for c in range(col, k + 1):
                a[r][c] -= f * a[col][c]
    out = [0.0] * k
    for r in range(k - 1, -1, -1):
        out[r] = (a[r][k] - sum(a[r][c] * out[c] for c in range(r + 1, k))) / a[r][r]
    return out


def _polish3(P, q, A, lower, upper, x, y):
    """:func:`polish_active_set` for 3 variables in scalar Python (same rules, same tolerances)."""
    scale = max(1.0, max((abs(v) for v in y), default=0.0))
    x0, x1, x2 = x
    active = []  # (row index, bound value, is_lower)
    for i, (a0, a1, a2) in enumerate(A):
        yi = y[i]
        ax = a0 * x0 + a1 * x1 + a2 * x2
        lo, hi = lower[i], upper[i]
        if yi < -1e-6 * scale and ax - lo < 1e-4 * (1.0 + abs(lo)):
            active.append((abs(yi), i, lo, True))
        elif yi > 1e-6 * scale and hi - ax < 1e-4 * (1.0 + abs(hi)):
            active.append((abs(yi), i, hi, False))
    if len(active) > 3:
        # Keep the rows with the largest multipliers (a vertex is fixed by 3 rows; the rest is noise).
        active = sorted(active, key=lambda r: -r[0])[:3]
        active.sort(key=lambda r: r[1])
    d_inv = [1.0 / P[0], 1.0 / P[1], 1.0 / P[2]]
    dq = [d_inv[j] * q[j] for j in range(3)]
    if not active:
        xs = [-dq[0], -dq[1], -dq[2]]
    else:
        rows = [A[i] for _, i, _, _ in active]
        bk = [b for _, _, b, _ in active]
        M = [[sum(r[j] * d_inv[j] * c[j] for j in range(3)) for c in rows] for r in rows]
        rhs = [-(bk[n] + sum(rows[n][j] * dq[j] for j in range(3))) for n in range(len(rows))]
        nu = _solve_small(M, rhs)
        if nu is None:
            return _NEED_NUMPY
        xs = [-d_inv[j] * (q[j] + sum(rows[n][j] * nu[n] for n in range(len(rows)))) for j in range(3)]
        for n, (_, _, b, is_lower) in enumerate(active):
            sign = -nu[n] if is_lower else nu[n]
            if sign < -_DUAL_TOL * scale:
                return None
            r = rows[n]
            if abs(r[0] * xs[0] + r[1] * xs[1] + r[2] * xs[2] - b) > _FEAS_TOL * (1.0 + abs(b)) * 10.0:
                return None
    if not all(math.isfinite(v) for v in xs):
        return None
    for i, (a0, a1, a2) in enumerate(A):
        ax = a0 * xs[0] + a1 * xs[1] + a2 * xs[2]
        tol = _FEAS_TOL * (1.0 + abs(ax))
        if ax < lower[i] - tol or ax > upper[i] + tol:
            return None
    return xs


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
    bound); the equality-constrained KKT system is solved exactly and the answer is accepted only when
    the KKT conditions hold: primal feasible, the active rows tight (complementary slackness) and the
    multipliers of the right sign. Then it is the exact optimum (the problem is strictly convex).

    Returns
    -------
    array or None
        The polished solution, or None when the guessed active set does not certify optimality.
    """
    if P_diag.size == 3 and A.shape[0] <= 64:
        # The drone's QP: the same steps in scalar Python, several times faster than numpy on 3 x m.
        out = _polish3(
            P_diag.tolist(), q.tolist(), A.tolist(), lower.tolist(), upper.tolist(), x.tolist(), y.tolist()
        )
        if out is _NEED_NUMPY:
            pass  # a singular KKT system: the numpy path below (least squares) decides
        else:
            return None if out is None else np.array(out)
    scale = max(1.0, float(np.max(np.abs(y)))) if y.size else 1.0
    # A row is taken as active when its multiplier has clearly left zero and the row is (nearly) tight:
    # OSQP's iterates carry multiplier noise of about its tolerance on inactive rows.
    Ax0 = A @ x
    lower_active = (y < -1e-6 * scale) & (Ax0 - lower < 1e-4 * (1.0 + np.abs(lower)))
    upper_active = (y > 1e-6 * scale) & (upper - Ax0 < 1e-4 * (1.0 + np.abs(upper)))
    active = lower_active | upper_active
    if active.sum() > P_diag.size:
        # More candidate rows than variables: keep those with the largest multipliers (a vertex of the
        # feasible set is fixed by as many rows as there are variables; the rest is multiplier noise).
        weakest = np.argsort(np.where(active, np.abs(y), np.inf))[: active.sum() - P_diag.size]
        lower_active[weakest] = upper_active[weakest] = False
        active = lower_active | upper_active
    d_inv = 1.0 / P_diag
    if not active.any():
        x_star = -d_inv * q
    else:
        Ak = A[active]
        bk = np.where(lower_active, lower, upper)[active]
        M = (Ak * d_inv) @ Ak.T
        rhs = -(bk + Ak @ (d_inv * q))
        # More active rows than variables make M singular: a least-squares multiplier is still a valid
        # candidate, and the checks below decide. (An ill-conditioned M gives a candidate the checks
        # reject too.)
        try:
            if Ak.shape[0] > P_diag.size:
                raise np.linalg.LinAlgError
            nu = np.linalg.solve(M, rhs)
        except np.linalg.LinAlgError:
            nu = np.linalg.lstsq(M, rhs, rcond=1e-12)[0]
        x_star = -d_inv * (q + Ak.T @ nu)
        signs = np.where(lower_active[active], -nu, nu)
        if np.any(signs < -_DUAL_TOL * scale):
            return None
        # Complementary slackness: every row taken as active must be tight at the answer.
        Akx = Ak @ x_star
        if np.any(np.abs(Akx - bk) > _FEAS_TOL * (1.0 + np.abs(bk)) * 10.0):
            return None
    if not np.all(np.isfinite(x_star)):
        return None
    Ax = A @ x_star
    tol = _FEAS_TOL * (1.0 + np.abs(Ax))
    if np.any(Ax < lower - tol) or np.any(Ax > upper + tol):
        return None
    return x_star


def enumerate_active_sets(
    H_diag: np.ndarray,
    u_star: np.ndarray,
    A: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    tol: float = 1e-9,
) -> np.ndarray | None:
    """Exact ``argmin (u - u*)' H (u - u*)`` s.t. ``lower <= A u <= upper`` for 3 variables, by enumeration.

    Every set of at most 3 linearly independent tight rows is a KKT candidate; the one that is feasible
    with non-negative multipliers is the optimum (strictly convex problem). Vectorised over candidates
    (a few thousand 3x3 solves, about a millisecond): the fallback for the rare, nearly degenerate
    problems (a feasible set that is almost a point) on which ADMM crawls.

    Returns
    -------
    array or None
        The optimum, or None if no candidate is feasible (the problem is infeasible).
    """
    finite_lo, finite_hi = np.isfinite(lower), np.isfinite(upper)
    G = np.vstack((A[finite_lo], -A[finite_hi]))  # rows G u >= g
    g = np.concatenate((lower[finite_lo], -upper[finite_hi]))
    keep = np.any(G != 0.0, axis=1)
    G, g = G[keep], g[keep]
    h_inv = 1.0 / H_diag
    m = G.shape[0]
    candidates = [u_star[None, :]]
    for k in (1, 2, 3):
        if m < k:
            break
        subsets = np.array(list(combinations(range(m), k)))
        Gs = G[subsets]  # (N, k, 3)
        M = np.einsum("nkj,j,nlj->nkl", Gs, h_inv, Gs)
        ok = np.abs(np.linalg.det(M)) > 1e-12
        if not ok.any():
            continue
        Gs, M, sub = Gs[ok], M[ok], subsets[ok]
        rhs = g[sub] - np.einsum("nkj,j->nk", Gs, u_star)
        lam = np.linalg.solve(M, rhs[..., None])[..., 0]
        good = np.all(lam >= -tol, axis=1)
        if good.any():
            candidates.append(u_star + np.einsum("j,nkj,nk->nj", h_inv, Gs[good], lam[good]))
    X = np.vstack(candidates)
    feasible = np.all(g - tol * (1.0 + np.abs(g)) <= X @ G.T, axis=1)
    if not feasible.any():
        return None
    X = X[feasible]
    cost = np.einsum("nj,j,nj->n", X - u_star, H_diag, X - u_star)
    return X[int(np.argmin(cost))]


class _PersistentQp:
    """One OSQP instance with a fixed sparsity pattern, updated in place every call (warm start)."""

    def __init__(self, P_diag: np.ndarray, pattern: np.ndarray, rounds: int, **overrides: object) -> None:
        osqp, sp = _import_osqp()
        self.P_diag = P_diag
        self.rounds = rounds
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
        self._rho0 = float(self.solver.settings.rho)

    def solve(self, q: np.ndarray, A: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray | None:
        """Update and solve; return the exact (certified) solution, or None if there is none."""
        lower_c = np.maximum(lower, -_OSQP_INF)
        upper_c = np.minimum(upper, _OSQP_INF)
        Ax = A[self.rows, self.cols]
        if self._ext is not None:
            self._ext.update_data_vec(q=q, l=lower_c, u=upper_c)
            self._ext.update_data_mat(P_x=None, P_i=None, A_x=Ax, A_i=None)
        else:  # pragma: no cover - public API fallback for other osqp builds
            self.solver.update(q=q, Ax=Ax, l=lower, u=upper)
        self.iterations = 0
        # ADMM in short rounds, each continuing from the last iterate (warm start), each followed by the
        # exact polish: a certified answer ends it. The warm start from the previous tick is what makes a
        # tick cheap, but after a very different problem it can also stall ADMM or end it on a wrong
        # "solved" or "infeasible" verdict; so before giving up, the same rounds run once more from a
        # cold start (zero iterate, default rho). The caller's relaxation runs only after both failed.
        for cold in (False, True):
            if cold:
                self._cold_start()
            verdict, x = self._rounds(q, A, lower, upper)
            if verdict == "certified":
                return x
            if verdict == "infeasible":
                return None
        return None

    def _rounds(self, q, A, lower, upper) -> tuple[str, np.ndarray | None]:
        for _ in range(self.rounds):
            status, x, y = self._solve_once()
            if status not in _SOLVED and status not in _UNFINISHED:
                return "infeasible", None  # infeasibility certificate, or a solver error
            polished = polish_active_set(self.P_diag, q, A, lower, upper, np.array(x), np.array(y))
            if polished is not None:
                return "certified", polished
            if status in _SOLVED:
                # Converged to OSQP's tolerance (1e-6), yet no active set certifies it: degenerate, or
                # a bad warm start. Not exact enough to return; the caller falls back.
                return "uncertified", None
        return "failed", None

    def _cold_start(self) -> None:
        if self._ext is not None:
            self._ext.warm_start(np.zeros(self.n), np.zeros(self.m))
            self._ext.update_rho(self._rho0)
        else:  # pragma: no cover
            self.solver.warm_start(x=np.zeros(self.n), y=np.zeros(self.m))

    def _solve_once(self):
        if self._ext is not None:
            self._ext.solve()
            info = self._ext.info
            self.iterations += info.iter
            return info.status_val, self._ext.solution.x, self._ext.solution.y
        res = self.solver.solve(raise_error=False)  # pragma: no cover
        self.iterations += res.info.iter
        return res.info.status_val, res.x, res.y


class FovCbf:
    """The FOV CBF safety filter of one drone: neighbours in, the closest safe command out (eq. 11).

    OSQP is set up once, for ``max_neighbors`` neighbours, and each :meth:`solve` updates the problem in
    place (warm start). Rows: 3 CBF rows per neighbour slot (unused slots are switched off), the speed
    polygon and the yaw-rate bound.

    When the hard QP is infeasible (the neighbours' worst case asks more than the own speed limits
    allow), the relaxation is lexicographic: first the least uniform amount ``delta`` by which every CBF
    row must be loosened for the speed-limited QP to be feasible (a 4-variable LP, HiGHS), then the
    same QP with every CBF row loosened by ``delta``. The speed limits are never relaxed; ``delta`` is
    reported as ``max_slack``.

    Parameters
    ----------
    params : CbfParams
        Parameters; the defaults are the paper's.
    """

    def __init__(self, params: CbfParams | None = None) -> None:
        # Imported here, not on first use: the rare relaxed path must not stall a live drone ~0.3 s.
        from scipy.optimize import linprog

        self._linprog = linprog
        self.params = params if params is not None else CbfParams()
        p = self.params
        self._tan_half = p.half_fov_tan
        self._side_norm = math.sqrt(self._tan_half**2 + 1.0)
        self._H = np.array(p.H)
        self._normals, self._offset = speed_polygon(p.v_max, p.speed_polygon_sides)
        m_cbf = 3 * p.max_neighbors
        m_speed = p.speed_polygon_sides + 1
        self._m_cbf = m_cbf
        pattern = np.zeros((m_cbf + m_speed, 3), dtype=bool)
        pattern[:m_cbf, :] = True
        pattern[m_cbf : m_cbf + p.speed_polygon_sides, :2] = True
        pattern[-1, 2] = True
        self._qp = _PersistentQp(2.0 * self._H, pattern, HARD_ROUNDS)
        self._A = np.zeros((m_cbf + m_speed, 3))
        self._A[m_cbf : m_cbf + p.speed_polygon_sides, :2] = self._normals
        self._A[-1, 2] = 1.0
        self._upper = np.full(m_cbf + m_speed, np.inf)
        self._upper[m_cbf : m_cbf + p.speed_polygon_sides] = self._offset
        self._upper[-1] = p.omega_max
        self._lower = np.full(m_cbf + m_speed, -np.inf)
        self._lower[-1] = -p.omega_max

    def select(self, neighbors: Sequence[tuple[int, float, float]]) -> list[tuple[float, int, float, float]]:
        """The at most ``max_neighbors`` neighbours with the lowest margin (:func:`fov_margin`).

        Returns
        -------
        list of (margin, id, x, y)
            Lowest margin first, ties broken by id. Scalar Python: for a handful of neighbours it is
            several times faster than the vectorised functions it mirrors.

        Raises
        ------
        ValueError
            If a neighbour is not ``(id, x, y)`` with finite coordinates.
        """
        t, side, D2 = self._tan_half, self._side_norm, self.params.safe_distance**2
        scored = []
        for item in neighbors:
            j, x, y = int(item[0]), float(item[1]), float(item[2])
            if not (math.isfinite(x) and math.isfinite(y)):
                raise ValueError(f"neighbour {j} has a non-finite position")
            g3 = max(2.0 * math.hypot(x, y), 1e-12)
            margin = min((t * x + y) / side, (t * x - y) / side, (x * x + y * y - D2) / g3)
            scored.append((margin, j, x, y))
        scored.sort(key=lambda s: (s[0], s[1]))
        return scored[: self.params.max_neighbors]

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
        try:
            u_star = [float(v) for v in u_des]
            chosen = self.select(neighbors)
        except (ValueError, TypeError, IndexError):
            return self._hold(start, (), ())
        if len(u_star) != 3 or not all(math.isfinite(v) for v in u_star):
            return self._hold(start, (), ())
        t, D2, gf, gs, vmax = self._tan_half, p.safe_distance**2, p.gamma_f, p.gamma_s, p.v_max
        side_term = vmax * self._side_norm
        rows, rhs, used, h_report = [], [], [], []
        for _, j, x, y in chosen:
            # eq. (3) values, eq. (10) rows, eq. (5) alpha and the worst-case neighbour term (eqs. 8-9).
            h1, h2, h3 = t * x + y, t * x - y, x * x + y * y - D2
            rows += ((-t, -1.0, t * y - x), (-t, 1.0, t * y + x), (-2.0 * x, -2.0 * y, 0.0))
            rhs += (
                -gf * h1**3 + side_term,
                -gf * h2**3 + side_term,
                -gs * h3 + vmax * 2.0 * math.hypot(x, y),
            )
            used.append(j)
            h_report.append((j, h1, h2, h3))
        n_rows = len(rows)
        A, lower = self._A, self._lower
        A[n_rows : self._m_cbf] = 0.0
        lower[n_rows : self._m_cbf] = -np.inf
        if n_rows:
            A[:n_rows] = rows
            lower[:n_rows] = rhs
        q = -2.0 * self._H * u_star
        x = self._qp.solve(q, A, lower, self._upper)
        if x is not None:
            return self._result(x, "optimal" if n_rows else "unconstrained", used, h_report, start)
        # OSQP found no certified answer: either the QP is infeasible, or it is nearly degenerate. The
        # LP below decides which; the exact enumeration solves what ADMM could not.
        delta = self._least_relaxation(A[:n_rows], lower[:n_rows]) if n_rows else 0.0
        if delta is None:
            return self._hold(start, used, h_report)
        if delta <= _FEASIBLE_DELTA:
            x = enumerate_active_sets(self._H, np.array(u_star), A, lower - _FEASIBLE_DELTA, self._upper)
            if x is not None:
                return self._result(x, "optimal" if n_rows else "unconstrained", used, h_report, start)
            return self._hold(start, used, h_report)
        # Loosen by delta plus a margin (1e-6: a micrometre per second, physically nothing), so the
        # loosened feasible set is not a single point, where ADMM crawls.
        lower[:n_rows] -= delta + RELAX_MARGIN
        x = self._qp.solve(q, A, lower, self._upper)
        if x is None:
            x = enumerate_active_sets(self._H, np.array(u_star), A, lower, self._upper)
        if x is not None:
            return self._result(x, "relaxed", used, h_report, start, delta)
        return self._hold(start, used, h_report)

    def _least_relaxation(self, A_cbf: np.ndarray, b_cbf: np.ndarray) -> float | None:
        """``min delta >= 0`` such that ``A_cbf u >= b_cbf - delta`` within the speed limits (an LP)."""
        p = self.params
        k = A_cbf.shape[0]
        sides = p.speed_polygon_sides
        A_ub = np.zeros((k + sides, 4))
        A_ub[:k, :3] = -A_cbf
        A_ub[:k, 3] = -1.0
        A_ub[k:, :2] = self._normals
        b_ub = np.concatenate((-b_cbf, np.full(sides, self._offset)))
        bounds = [(None, None), (None, None), (-p.omega_max, p.omega_max), (0.0, None)]
        res = self._linprog(
            np.array([0.0, 0.0, 0.0, 1.0]), A_ub=A_ub, b_ub=b_ub, bounds=bounds, method="highs"
        )
        if res.status != 0 or not np.isfinite(res.fun):
            return None
        return max(float(res.x[3]), 0.0)

    def _result(self, x, status, used, h_report, start, max_slack: float = 0.0) -> CbfResult:
        u = (float(x[0]), float(x[1]), float(x[2]))
        elapsed = (time.perf_counter_ns() - start) / 1000.0
        return CbfResult(u, status, tuple(used), tuple(h_report), elapsed, max_slack)

    def _hold(self, start, used, h_report) -> CbfResult:
        elapsed = (time.perf_counter_ns() - start) / 1000.0
        return CbfResult((0.0, 0.0, 0.0), "hold", tuple(used), tuple(h_report), elapsed)


_SOLVED: tuple[int, ...] = ()
_UNFINISHED: tuple[int, ...] = ()
_OSQP_INF = 1e30


def _import_osqp():
    """Import OSQP (and scipy.sparse, which it pulls in) on first use: a process that only reads
    scenarios, such as the recorder or ``swarm info``, starts half a second faster."""
    global _SOLVED, _UNFINISHED, _OSQP_INF
    import osqp
    import scipy.sparse

    if not _SOLVED:
        _SOLVED = (int(osqp.SolverStatus.OSQP_SOLVED), int(osqp.SolverStatus.OSQP_SOLVED_INACCURATE))
        # Out of iterations is not a verdict: the iterate is kept if the exact polish certifies it.
        _UNFINISHED = (int(osqp.SolverStatus.OSQP_MAX_ITER_REACHED),)
        _OSQP_INF = float(osqp.constant("OSQP_INFTY"))
    return osqp, scipy.sparse
