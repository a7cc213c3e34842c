"""One call's hard QP (:class:`HardQp`), its rows' names, and the persistent OSQP instance of a FovCbf.

The rows of the hard QP are one-sided, ``G u >= g``, as 4-tuples (the active-set solver's form; the 4th
entry is the loosening delta of a relaxation LP): the CBF rows first (the FOV neighbours' three rows, then
the proximity rows), then the speed limits (the polygon's sides, ``omega >= -omega_max``,
``omega <= omega_max``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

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


class _PersistentQp:
    """One OSQP instance with FovCbf's fixed sparsity pattern, updated in place whenever it runs (warm start).

    Rows: ``r max_neighbors + max_proximity`` CBF rows (``A_c u >= b``: the FOV neighbours' r rows, r = 3,
    or 4 with the range row, then the proximity rows; unused slots are all-zero rows with no bound),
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
class HardQp:
    """One call's hard QP in the active-set solver's form."""

    used: list[int]  # FOV neighbour ids in the QP, rows r i .. r i + r - 1 are neighbour used[i]'s
    k: int  # number of CBF rows
    q4: tuple[float, float, float, float]
    rows: list[tuple[float, float, float, float]]  # CBF rows, then the speed limits
    g: list[float]
    prox: list[int] = field(default_factory=list)  # proximity ids, row k_fov + i is prox[i]'s distance row
    k_fov: int = 0  # r len(used): the FOV neighbours' rows come first
    per: int = 3  # r, rows per FOV neighbour: h1, h2, h3 (and h4, the range row, with it on)

    def is_distance(self, i: int) -> bool:
        """Whether CBF row i is a distance row (a FOV neighbour's h3 or a proximity row); the others
        (h1, h2, h4) are visibility rows."""
        return i >= self.k_fov or i % self.per == 2


# An active set is kept by row names, so that it carries over whatever the neighbours' order:
# (neighbour id, 0-3) for a CBF row (3: the range row) (a proximity row is its drone's row 2, h3), (None, index) for the
# other rows in their order (polygon sides, omega >= -omega_max, omega <= omega_max); in a relaxation
# LP, (None, -1) is delta >= 0.


def row_names(qp: HardQp, active) -> tuple[tuple[int | None, int], ...]:
    """The names of the rows ``active`` (row indices of this call's ``qp``)."""
    k, k_fov, used, per = qp.k, qp.k_fov, qp.used, qp.per
    return tuple(
        (used[i // per], i % per) if i < k_fov else (qp.prox[i - k_fov], 2) if i < k else (None, i - k)
        for i in active
    )


def rows_of(names, qp: HardQp) -> list[int]:
    """This call's row indices of the named rows that still exist."""
    out = []
    used, k = qp.used, qp.k
    for j, r in names:
        if j is None:
            out.append(k + r)
        elif j in used:
            if r < qp.per:
                out.append(qp.per * used.index(j) + r)
        elif r == 2 and j in qp.prox:
            out.append(qp.k_fov + qp.prox.index(j))
    return out


_OSQP_INF = 1e30


def _import_osqp():
    """Import OSQP (and scipy.sparse, which it pulls in) on first use: a process that only reads
    scenarios, such as the recorder or ``swarm info``, starts half a second faster."""
    global _OSQP_INF
    import osqp
    import scipy.sparse

    _OSQP_INF = float(osqp.constant("OSQP_INFTY"))
    return osqp, scipy.sparse
