"""The FOV CBF quadratic program of the paper (eqs. 3-11), solved with a persistent OSQP instance.

Each equation is one function below, written with plain arithmetic so that it takes a neighbour's
coordinates as floats (what :meth:`FovCbf.solve` does, per neighbour, in scalar Python: faster than numpy
for a handful of neighbours) or as numpy arrays (what tests and tools do, many neighbours at once);
:func:`neighbor_rows` stacks them into arrays.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from itertools import combinations

import numpy as np

from swarm_runtime.control import active_set
from swarm_runtime.errors import ParameterError

#: The relaxations of an infeasible hard QP (:class:`CbfParams` ``relaxation``; DESIGN.md).
RELAXATIONS = ("safety-first", "uniform")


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
    max_proximity : int
        At most this many drones sensed by the all-round proximity sensor (and not already in the QP as FOV
        neighbours) get a distance row, lowest h3 first.
    relaxation : str
        What gives way when the hard QP is infeasible: ``"safety-first"`` (the distance rows as little as
        the speed limits allow, then the FOV rows) or ``"uniform"`` (every CBF row by one least amount).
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
    max_proximity: int = 5
    relaxation: str = "safety-first"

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
        if (
            isinstance(self.max_proximity, bool)
            or not isinstance(self.max_proximity, int)
            or self.max_proximity < 0
        ):
            raise ParameterError(f"max_proximity must be an int >= 0, got {self.max_proximity!r}")
        if self.relaxation not in RELAXATIONS:
            raise ParameterError(
                f"relaxation must be one of {', '.join(RELAXATIONS)}, got {self.relaxation!r}"
            )
        H = tuple(self.H)
        if len(H) != 3 or not all(isinstance(v, int | float) and math.isfinite(v) and v > 0 for v in H):
            raise ParameterError(f"H must be 3 finite numbers > 0, got {self.H!r}")
        object.__setattr__(self, "H", tuple(float(v) for v in H))

    @property
    def half_fov_tan(self) -> float:
        """t = tan(beta / 2)."""
        return math.tan(math.radians(self.beta_deg) / 2.0)


# ------------------------------------------------------------------------------------------ the equations
# x, y: a neighbour's position in the body frame (x forward, y left), m; floats or arrays of one shape.


def fov_barrier(x, y, tan_half: float, safe_distance: float) -> tuple:
    """Eq. (3): the barrier values ``(h1, h2, h3) = (t x + y, t x - y, x^2 + y^2 - D^2)``.

    ``h1 >= 0`` keeps the neighbour left of the right border of the field of view, ``h2 >= 0`` right of
    the left border, ``h3 >= 0`` at least D away. ``tan_half`` is ``t = tan(beta / 2)``.
    """
    return (tan_half * x + y, tan_half * x - y, x * x + y * y - safe_distance * safe_distance)


def barrier_gradient_norms(x, y, tan_half: float) -> tuple:
    """``||grad h_k||`` with respect to the neighbour position: ``(sqrt(t^2+1), sqrt(t^2+1), 2 ||p||)``."""
    side = math.sqrt(tan_half * tan_half + 1.0)
    return (side, side, 2.0 * (x * x + y * y) ** 0.5)


def constraint_matrix(x, y, tan_half: float) -> tuple:
    """Eq. (10): the three rows of ``A_c``, with ``h_dot = A_c u + grad h . v_j`` and u = [vx, vy, omega].

    The relative position in the body frame evolves as ``p_dot = -[vx, vy] - omega J p + v_j`` with
    ``J p = (-y, x)`` (eqs. 7-8), which gives the rows ``(-t, -1, t y - x)``, ``(-t, 1, t y + x)``,
    ``(-2x, -2y, 0)``.
    """
    t = tan_half
    return ((-t, -1.0, t * y - x), (-t, 1.0, t * y + x), (-2.0 * x, -2.0 * y, 0.0))


def class_k(h: tuple, gamma_f: float, gamma_s: float) -> tuple:
    """Eq. (5): the extended class-K functions ``alpha = (gamma_F h1^3, gamma_F h2^3, gamma_S h3)``."""
    h1, h2, h3 = h
    return (gamma_f * h1 * h1 * h1, gamma_f * h2 * h2 * h2, gamma_s * h3)


def worst_case_neighbor_term(grad_norms: tuple, v_max: float) -> tuple:
    """Eqs. (8)-(9): the worst a neighbour moving at speed ``v_max`` can do to each ``h_k``.

    ``min over ||v_j|| <= v_max of grad h_k . v_j = -v_max ||grad h_k||`` (moving towards the nearest
    border), so each row's right-hand side grows by ``v_max ||grad h_k||``.
    """
    g1, g2, g3 = grad_norms
    return (v_max * g1, v_max * g2, v_max * g3)


def constraint_rhs(h: tuple, grad_norms: tuple, params: CbfParams) -> tuple:
    """Eq. (11)'s right-hand side: ``A_c u >= -alpha(h) + v_max ||grad h||``, one value per row."""
    a1, a2, a3 = class_k(h, params.gamma_f, params.gamma_s)
    w1, w2, w3 = worst_case_neighbor_term(grad_norms, params.v_max)
    return (w1 - a1, w2 - a2, w3 - a3)


def distance_row(x: float, y: float, params: CbfParams) -> tuple[tuple[float, float, float], float]:
    """Eqs. (3), (5) and (8)-(11) for the distance barrier h3 alone: ``(row, rhs)`` with ``row . u >= rhs``.

    The row of a drone sensed by the proximity sensor that is not in the QP as a FOV neighbour: the third
    row of eq. (10), ``(-2x, -2y, 0)``, and ``-gamma_S h3 + v_max ||grad h3||`` (the same worst-case term
    and gain as a FOV neighbour's distance row).
    """
    t = params.half_fov_tan
    h = fov_barrier(x, y, t, params.safe_distance)
    return constraint_matrix(x, y, t)[2], constraint_rhs(h, barrier_gradient_norms(x, y, t), params)[2]


def fov_margin(h: tuple, grad_norms: tuple):
    """A neighbour's margin: ``min_k h_k / ||grad h_k||``, its distance to the nearest border of the safe set."""
    (h1, h2, h3), (g1, g2, g3) = h, grad_norms
    if isinstance(h3, np.ndarray):
        return np.minimum(np.minimum(h1 / g1, h2 / g2), h3 / np.maximum(g3, 1e-12))
    return min(h1 / g1, h2 / g2, h3 / max(g3, 1e-12))


def speed_polygon(v_max: float, sides: int) -> tuple[np.ndarray, float]:
    """The planar speed limit as half-planes ``normals @ [vx, vy] <= offset``.

    A regular polygon with ``sides`` vertices on the circle of radius ``v_max``, one vertex on the body
    x axis; the edge between vertices k and k+1 has outward normal at angle ``(2k+1) pi / sides`` and lies
    ``v_max cos(pi / sides)`` from the origin.
    """
    angles = (2.0 * np.arange(sides) + 1.0) * math.pi / sides
    return np.column_stack((np.cos(angles), np.sin(angles))), v_max * math.cos(math.pi / sides)


def neighbor_rows(xs, ys, params: CbfParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The equations above for many neighbours at once, stacked.

    Parameters
    ----------
    xs, ys : (n,) array_like
        Body-frame neighbour positions, m.
    params : CbfParams

    Returns
    -------
    A : (n, 3, 3) array
        Eq. (10) rows per neighbour.
    b : (n, 3) array
        Eq. (11) right-hand sides.
    h : (n, 3) array
        Eq. (3) values.
    """
    xs, ys = np.asarray(xs, dtype=float), np.asarray(ys, dtype=float)
    t = params.half_fov_tan

    def stack(values: tuple) -> np.ndarray:
        return np.stack(np.broadcast_arrays(*values, xs), axis=-1)[..., :-1]

    h = fov_barrier(xs, ys, t, params.safe_distance)
    b = constraint_rhs(h, barrier_gradient_norms(xs, ys, t), params)
    A = np.stack([stack(row) for row in constraint_matrix(xs, ys, t)], axis=-2)
    return A, stack(b), stack(h)


# ------------------------------------------------------------------------------------------ the solver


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
        Ids of the FOV neighbours that entered the QP with their three rows, lowest margin first.
    h : tuple of (id, h1, h2, h3)
        Eq. (3) values of the used neighbours.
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
        How much the FOV rows (h1, h2 of the used neighbours) were loosened (0 unless ``relaxed``).
    slack_distance : float
        How much the distance rows (h3 of the used neighbours and every proximity row) were loosened.
        With ``relaxation = "uniform"`` both slacks are the one uniform loosening.
    """

    u: tuple[float, float, float]
    status: str
    used: tuple[int, ...]
    h: tuple[tuple[int, float, float, float], ...]
    solve_us: float
    max_slack: float = 0.0
    solver: str = "osqp"
    proximity: tuple[int, ...] = ()
    slack_fov: float = 0.0
    slack_distance: float = 0.0

    @property
    def found(self) -> bool:
        """True when a QP solution (hard or relaxed) was found."""
        return self.status != "hold"


#: OSQP settings of every FovCbf instance (passed to its own solver: nothing process-global). OSQP's own
#: polishing prints to stdout, so it is off; the certified polish of :class:`FovCbf` (step 2) does that
#: job exactly.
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

#: Extra loosening of every CBF row in the relaxed QP, beyond the least feasible amount: a micrometre per
#: second, physically nothing, so the relaxed feasible set is a sliver, never a single point on which
#: round-off would decide feasibility.
RELAX_MARGIN = 1e-6


class _PersistentQp:
    """One OSQP instance with FovCbf's fixed sparsity pattern, updated in place whenever it runs (warm start).

    Rows: ``3 max_neighbors + max_proximity`` CBF rows (``A_c u >= b``: the FOV neighbours' three rows,
    then the proximity rows; unused slots are all-zero rows with no bound),
    the speed polygon's sides (``n . v <= offset``) and the yaw-rate row (``|omega| <= omega_max``).
    Only the CBF part of A and of the lower bounds, and q, change from call to call.
    """

    def __init__(self, P_diag: np.ndarray, m_cbf: int, normals: np.ndarray, offset: float, omega_max: float):
        osqp, sp = _import_osqp()
        sides = normals.shape[0]
        self.m_cbf, self.m = m_cbf, m_cbf + sides + 1
        A = np.zeros((self.m, 3))
        A[:m_cbf, :] = 1.0  # structural nonzeros; the values come with every call
        A[m_cbf : m_cbf + sides, :2] = normals
        A[-1, 2] = 1.0
        pattern = A != 0.0
        cols, rows = np.nonzero(pattern.T)  # CSC order: column-major over the pattern
        indptr = np.concatenate(([0], np.cumsum(pattern.sum(axis=0)))).astype(np.int64)
        self.Ax = A[rows, cols].copy()
        # Where each column's CBF entries sit in the CSC value array.
        self._col_starts = (0, int(indptr[1]), int(indptr[2]))
        self.lower = np.full(self.m, -_OSQP_INF)
        self.lower[-1] = -omega_max
        upper = np.full(self.m, _OSQP_INF)
        upper[m_cbf : m_cbf + sides] = offset
        upper[-1] = omega_max
        self.solver = osqp.OSQP()
        self.solver.setup(
            sp.csc_matrix(np.diag(P_diag)),
            np.zeros(3),
            sp.csc_matrix((self.Ax, rows, indptr), shape=pattern.shape),
            self.lower,
            upper,
            **OSQP_SETTINGS,
        )
        # The extension object behind the public wrapper: its update/solve skip the wrapper's per-call
        # bookkeeping (derivative cache, info namespace), a third of the cost of a 3-variable solve.
        self._ext = getattr(self.solver, "_solver", None)
        if not all(hasattr(self._ext, a) for a in ("update_data_vec", "update_data_mat", "solve", "info")):
            self._ext = None  # pragma: no cover - other osqp builds: the public API below
        self._upper = upper
        self._k_last = m_cbf  # rows in use at the last call (all, to start: they are all switched off)

    def warm_start(self, x: list[float], y: list[float]) -> None:
        """Start the next ADMM run from ``(x, y)`` instead of the last iterate."""
        if self._ext is not None:
            self._ext.warm_start(np.array(x), np.array(y))
        else:  # pragma: no cover
            self.solver.warm_start(x=np.array(x), y=np.array(y))

    def solve(self, q: list[float], cbf_rows: list, cbf_lower: list[float]) -> list[float]:
        """Update the CBF rows, their bounds and q, run ADMM from the last iterate; return its multipliers
        y (its iterate x and its verdict are not needed: the certified polish uses y, and decides)."""
        k = len(cbf_rows)
        Ax, lower = self.Ax, self.lower
        if k:
            for start, column in zip(self._col_starts, zip(*cbf_rows, strict=True), strict=True):
                Ax[start : start + k] = column
            lower[:k] = cbf_lower
        if k < self._k_last:  # switch off the rows used last time and not now
            for start in self._col_starts:
                Ax[start + k : start + self._k_last] = 0.0
            lower[k : self._k_last] = -_OSQP_INF
        self._k_last = k
        q_arr = np.array(q)
        ext = self._ext
        if ext is not None:
            ext.update_data_vec(q=q_arr, l=lower, u=None)
            ext.update_data_mat(P_x=None, P_i=None, A_x=Ax, A_i=None)
            ext.solve()
            return ext.solution.y.tolist()
        self.solver.update(q=q_arr, Ax=Ax, l=lower, u=self._upper)  # pragma: no cover
        return self.solver.solve(raise_error=False).y.tolist()  # pragma: no cover


@dataclass
class _Qp:
    """One call's hard QP in the active-set solver's form."""

    used: list[int]  # FOV neighbour ids in the QP, rows 3i..3i+2 are neighbour used[i]'s
    k: int  # number of CBF rows
    q4: tuple[float, float, float, float]
    rows: list[tuple[float, float, float, float]]  # CBF rows, then the speed limits
    g: list[float]
    prox: list[int] = field(default_factory=list)  # proximity ids, row k_fov + i is prox[i]'s distance row
    k_fov: int = 0  # 3 len(used): the FOV neighbours' rows come first

    def is_distance(self, i: int) -> bool:
        """Whether CBF row i is a distance row (a FOV neighbour's h3 or a proximity row)."""
        return i >= self.k_fov or i % 3 == 2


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


#: Safety-first's second LP, when delta_d = 0 (the distance rows feasible), holds the distance rows at 0
#: plus the first of these (relative to the row's scale ``1 + |g|``, capped at RELAX_MARGIN / 2) with
#: which it solves: exactly at the border, round-off could decide where several of them meet.
_HOLD_MARGINS = (1e-12, 1e-10, 1e-8)

#: A least loosening this small cannot tell an infeasible hard QP from a feasible one (row tolerance).
_INFEASIBLE_DELTA = 1e-9


class FovCbf:
    """The FOV CBF safety filter of one drone: neighbours in, the closest safe command out (eq. 11).

    The hard QP: ``min (u - u*)' H (u - u*)`` over u = (vx, vy, omega) subject to eq. (11) for each used
    neighbour (3 rows each), the distance row alone (:func:`distance_row`) for each sensed drone that is
    not a used neighbour (at most ``max_proximity``, lowest h3 first), the own speed polygon and
    ``|omega| <= omega_max``. How it is solved:

    0. Hot start: the rows active at the last answer are held tight, exactly; if the KKT conditions hold
       (multipliers >= 0, every row satisfied), that is the exact optimum and no iteration is needed.
       Between two ticks at 50 Hz the active set rarely changes.
       Else, u* held to the speed limits alone (exactly, by the method of step 3 on those rows): if that
       satisfies every CBF row, it is the optimum, since the CBF rows only shrink the feasible set. The
       filter then passes the task's command through, as a safety filter should when it is safe.
    1. Otherwise OSQP, set up once for ``3 max_neighbors + max_proximity`` CBF rows and updated in place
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
       never relaxed; the deltas are ``slack_fov`` and ``slack_distance``. When the last answer was
       relaxed too, its LPs' optima and loosened active set are certified again first (a relaxed hot
       start, like step 0).

    Parameters
    ----------
    params : CbfParams
        Parameters; the defaults are the paper's.
    """

    def __init__(self, params: CbfParams | None = None) -> None:
        self.params = params if params is not None else CbfParams()
        p = self.params
        self._tan_half = p.half_fov_tan
        H = p.H
        # The cost (u - u*)' H (u - u*) is 1/2 u' (2H) u - (2 H u*)' u + const.
        self._d_inv = (0.5 / H[0], 0.5 / H[1], 0.5 / H[2], 1.0)
        normals, offset = speed_polygon(p.v_max, p.speed_polygon_sides)
        m_cbf = 3 * p.max_neighbors + p.max_proximity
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
        scored = []
        for item in neighbors:
            j, x, y = int(item[0]), float(item[1]), float(item[2])
            if not (math.isfinite(x) and math.isfinite(y)):
                raise ValueError(f"neighbour {j} has a non-finite position")
            h = fov_barrier(x, y, t, D)
            norms = barrier_gradient_norms(x, y, t)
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
        D2 = self.params.safe_distance * self.params.safe_distance
        taken = set(used)
        scored = []
        for item in proximity:
            j, x, y = int(item[0]), float(item[1]), float(item[2])
            if not (math.isfinite(x) and math.isfinite(y)):
                raise ValueError(f"sensed drone {j} has a non-finite position")
            if j not in taken:
                scored.append((x * x + y * y - D2, j, x, y))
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
        H = p.H
        q = [-2.0 * H[0] * u_star[0], -2.0 * H[1] * u_star[1], -2.0 * H[2] * u_star[2]]
        k = len(cbf_rows)
        # used, k, q4, then the one-sided rows G u >= g (4-tuples, the active-set solver's form: CBF rows,
        # speed limits) and g, prox, k_fov (positional: keywords cost a microsecond a call here).
        qp = _Qp(
            used,
            k,
            (q[0], q[1], q[2], 0.0),
            [(a, b, c, 0.0) for a, b, c in cbf_rows] + self._limit_rows,
            cbf_g + self._limit_g,
            prox,
            k_fov,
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

    def _norms(self, qp: _Qp) -> list[float]:
        return [active_set.row_norm(r, self._d_inv) for r in qp.rows[: qp.k]] + self._limit_norms

    def _exact_shortcut(self, qp: _Qp):
        """Steps 0 and 0b: the last active set, then u* held to the speed limits; (x, active, nu, solver)
        when one of them certifies, else None."""
        if self._last_active is not None:
            guess = self._rows_of(self._last_active, qp)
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

    def _osqp_polished(self, qp: _Qp, q: list[float], cbf_rows: list, cbf_g: list[float]):
        """Steps 1-2: OSQP's iterate, made exact by the certified polish; (x, active, nu, "osqp") or None."""
        if self._warm is not None:
            self._warm_start_osqp(qp)
        y = self._qp.solve(q, cbf_rows, cbf_g)
        k, m_cbf, sides = qp.k, self._qp.m_cbf, self._sides
        mult = [-v for v in y[:k]] + y[m_cbf : m_cbf + sides] + [-y[-1], y[-1]]
        guess = active_set.guess_active_set(mult, 3)
        certified = active_set.certify_prepared(self._d_inv, qp.q4, qp.rows, qp.g, guess)
        return None if certified is None else (certified[0], guess, certified[1], "osqp")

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

    def _stage_lp(self, qp: _Qp, stage: int, delta_d: float = 0.0, hold: float = 0.0, v_fixed=None) -> _Lp:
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

    def _second_stage(self, qp: _Qp, first, guess_names):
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

    def _relaxed(self, qp: _Qp, proof: list[int]) -> tuple[tuple[float, ...], float, float] | None:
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
        self._last_relaxed = (tuple(lp_names), self._names(qp, active), hold)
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

    def _relaxed_hot_start(self, qp: _Qp) -> tuple[tuple[float, ...], float, float] | None:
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
        again = active_set.certify_prepared(
            self._d_inv, qp.q4, qp.rows, loosened, self._rows_of(qp_names, qp)
        )
        if again is None:
            return None
        self._last_relaxed = (lp_names, qp_names, hold)
        return again[0], delta_f, delta_d

    def _loosened(self, qp: _Qp, delta_f: float, delta_d: float) -> list[float]:
        """The CBF rows' right-hand sides loosened by ``delta + RELAX_MARGIN`` of their sort."""
        if delta_f == delta_d:
            return [v - delta_d - RELAX_MARGIN for v in qp.g[: qp.k]] + self._limit_g
        fov, dist = delta_f + RELAX_MARGIN, delta_d + RELAX_MARGIN
        return [v - (dist if qp.is_distance(i) else fov) for i, v in enumerate(qp.g[: qp.k])] + self._limit_g

    # An active set is kept by row names, so that it carries over whatever the neighbours' order:
    # (neighbour id, 0-2) for a CBF row (a proximity row is its drone's row 2, h3), (None, index) for the
    # other rows in their order (polygon sides, omega >= -omega_max, omega <= omega_max); in a relaxation
    # LP, (None, -1) is delta >= 0.

    @staticmethod
    def _names(qp: _Qp, active) -> tuple[tuple[int | None, int], ...]:
        k, k_fov, used = qp.k, qp.k_fov, qp.used
        return tuple(
            (used[i // 3], i % 3) if i < k_fov else (qp.prox[i - k_fov], 2) if i < k else (None, i - k)
            for i in active
        )

    @staticmethod
    def _rows_of(names, qp: _Qp) -> list[int]:
        """This call's row indices of the named rows that still exist."""
        out = []
        used, k = qp.used, qp.k
        for j, r in names:
            if j is None:
                out.append(k + r)
            elif j in used:
                out.append(3 * used.index(j) + r)
            elif r == 2 and j in qp.prox:
                out.append(qp.k_fov + qp.prox.index(j))
        return out

    def _lp_names(self, qp: _Qp, lp: _Lp, active) -> tuple[tuple[int | None, int], ...]:
        return tuple((None, -1) if lp.index[i] < 0 else self._names(qp, (lp.index[i],))[0] for i in active)

    def _lp_qp_rows(self, qp: _Qp, names) -> list[int]:
        """The QP rows of LP row names (the delta row left out)."""
        return self._rows_of([n for n in names if n != (None, -1)], qp)

    def _lp_rows_of(self, qp: _Qp, lp: _Lp, names) -> list[int]:
        """This call's LP row indices of the named LP rows that still exist."""
        rows = lp.of_qp_rows(self._lp_qp_rows(qp, names))
        if (None, -1) in names:
            rows.append(len(lp.rows) - 1)
        return rows

    def _remember(self, qp: _Qp, active, x, nu, solver: str) -> None:
        """Keep the active set for the next hot start and, unless OSQP found the answer, the answer as
        OSQP's next warm start (its own iterate is then of an older problem)."""
        names = self._names(qp, active)
        self._last_active, self._last_relaxed = names, None
        self._warm = None if solver == "osqp" else (x, names, tuple(nu))

    def _warm_start_osqp(self, qp: _Qp) -> None:
        """Start ADMM from the last exact answer: its x, and its multipliers in OSQP's convention (y < 0 on
        an active lower bound: CBF rows, omega >= -omega_max; y > 0 on an active upper bound: polygon
        sides, omega <= omega_max), on this call's rows."""
        x, names, nu = self._warm
        osqp_qp = self._qp
        y = [0.0] * osqp_qp.m
        for name, v in zip(names, nu, strict=True):
            j, r = name
            if j is not None:
                rows = self._rows_of((name,), qp)
                if rows:
                    y[rows[0]] = -v
            elif r < self._sides:
                y[osqp_qp.m_cbf + r] = v
            else:
                y[-1] = -v if r == self._sides else v
        osqp_qp.warm_start(list(x[:3]), y)
        self._warm = None

    def _result(self, x, status, qp: _Qp, h_report, start, solver: str, slack=None) -> CbfResult:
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

    def _hold(self, start, qp: _Qp | None = None, h_report=()) -> CbfResult:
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
    )


_OSQP_INF = 1e30


def _import_osqp():
    """Import OSQP (and scipy.sparse, which it pulls in) on first use: a process that only reads
    scenarios, such as the recorder or ``swarm info``, starts half a second faster."""
    global _OSQP_INF
    import osqp
    import scipy.sparse

    _OSQP_INF = float(osqp.constant("OSQP_INFTY"))
    return osqp, scipy.sparse
