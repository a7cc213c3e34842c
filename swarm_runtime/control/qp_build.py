"""The CBF rows of one call's QP, assembled from the selected neighbours (the equations are in
:mod:`~swarm_runtime.control.barrier` and :mod:`~swarm_runtime.control.robust_rows`, one function each).

The layout, which :class:`~swarm_runtime.control.cbf_qp.HardQp` and the row names rely on: the FOV
neighbours' rows first, ``per`` consecutive rows each with the distance row h3 at offset 2 (h1, h2, h3, [h4],
then, for robust rows, h1 and h2 at the upper end of the omega interval), then one distance row per
proximity drone.
"""

from __future__ import annotations

import math

from swarm_runtime.control import dynamics_rows, robust_rows
from swarm_runtime.control.barrier import (
    constraint_matrix,
    constraint_rhs,
    distance_row,
    fov_barrier,
    range_constraint_row,
    range_rhs,
)
from swarm_runtime.control.params import CbfParams

__all__ = ["CbfRows", "paper_rows", "proximity_rows", "robust_fov_rows", "robust_proximity_rows"]


class CbfRows:
    """The CBF rows of one call, ``rows[i] . u >= g[i]``, and what the cmd reports of them.

    Attributes
    ----------
    rows : list of (a_vx, a_vy, a_omega)
    g : list of float
    used : list of int
        The FOV neighbours, in row order.
    h_report : list of tuple
        ``(id, h1, h2, h3[, h4])`` per used neighbour.
    inputs : list of tuple
        ``qp.inputs`` entries per used neighbour (robust rows only).
    prox : list of int
        The proximity drones with a distance row, in row order.
    k_fov : int
        The number of FOV rows (they come first).
    """

    __slots__ = ("g", "h_report", "inputs", "k_fov", "prox", "rows", "used")

    def __init__(self) -> None:
        self.rows: list = []
        self.g: list = []
        self.used: list = []
        self.h_report: list = []
        self.inputs: list = []
        self.prox: list = []
        self.k_fov = 0


def paper_rows(chosen, tan_half: float, params: CbfParams) -> CbfRows:
    """Eq. (11)'s rows of each chosen neighbour (:func:`~swarm_runtime.control.selection.rank_fov`'s
    entries), and the range row after the paper's three when ``h`` has four entries."""
    out = CbfRows()
    t = tan_half
    cbf_rows, cbf_g, used, h_report = out.rows, out.g, out.used, out.h_report
    for _, j, x, y, h, norms in chosen:
        if len(h) == 4:  # the range row after the paper's three
            cbf_rows += (*constraint_matrix(x, y, t), range_constraint_row(x, y))
            cbf_g += (*constraint_rhs(h[:3], norms[:3], params), range_rhs(h[3], norms[3], params))
        else:
            cbf_rows += constraint_matrix(x, y, t)
            cbf_g += constraint_rhs(h, norms, params)
        used.append(j)
        h_report.append((j, *h))
    out.k_fov = len(cbf_rows)
    return out


def proximity_rows(out: CbfRows, sensed, params: CbfParams) -> None:
    """Append the distance row alone of each sensed drone (:func:`~swarm_runtime.control.selection.rank_proximity`'s
    entries) to ``out``."""
    for _, j, x, y in sensed:
        row, rhs = distance_row(x, y, params)
        out.rows.append(row)
        out.g.append(rhs)
        out.prox.append(j)


def robust_fov_rows(
    chosen, c: robust_rows.RowConstants, params: CbfParams, detection_range, own=None
) -> CbfRows:
    """The robust rows of each chosen input (:func:`~swarm_runtime.control.selection.rank_robust`'s entries):
    h1, h2 (omega coefficient's lower end), h3, [h4], then h1, h2 at its upper end: the paper's layout first,
    so that row 2 is the distance row and row names carry over.

    ``own``: the drone's measured twist (:class:`~swarm_runtime.control.dynamics_rows.OwnTwist`) with
    ``cbf.dynamics = "lag"``: each right-hand side becomes the second-order row's
    (:func:`~swarm_runtime.control.dynamics_rows.second_order_rhs`); None: the first-order rows."""
    out = CbfRows()
    t, D, R = c.t, params.safe_distance, detection_range
    cbf_rows, cbf_g, used, h_report, report = out.rows, out.g, out.used, out.h_report, out.inputs
    for _, n in chosen:
        x, y, r, vx, vy, e = n.x, n.y, n.r, n.vx, n.vy, n.e
        row1, row1_hi, g1 = robust_rows.fov_side_rows(x, y, r, 1, c, vx, vy, e)
        row2, row2_hi, g2 = robust_rows.fov_side_rows(x, y, r, -1, c, vx, vy, e)
        row3, g3 = robust_rows.distance_row(x, y, r, c)
        if own is not None:
            g1, g2, g3 = _lag_rhs(x, y, r, c, own, vx, vy, e, (row1, row2, row3), (g1, g2, g3))
        cbf_rows += (row1, row2, row3)
        cbf_g += (g1, g2, g3)
        h = fov_barrier(x, y, t, D)
        if R is not None:
            row4, g4 = robust_rows.range_row(x, y, r, c, vx, vy, e)
            if own is not None:
                m4 = dynamics_rows.range_drift_bound(x, y, r, c, own, vx, vy, e)
                spread4 = 2.0 * r * math.hypot(own.vx, own.vy)
                g4 = dynamics_rows.second_order_rhs(g4, c.tau_v, m4, c.lag_gain, _dot(row4, own), spread4)
            cbf_rows.append(row4)
            cbf_g.append(g4)
            h = (*h, R * R - (x * x + y * y))
        cbf_rows += (row1_hi, row2_hi)
        # With r = 0 both ends coincide: the copies are held 1 m/s looser (never active), not duplicated
        # (a duplicate row would make the active set rank-deficient).
        cbf_g += (g1, g2) if r else (g1 - 1.0, g2 - 1.0)
        used.append(n.id)
        h_report.append((n.id, *h))
        report.append(tuple(n.as_list(params.v_max)))
    out.k_fov = len(cbf_rows)
    return out


def robust_proximity_rows(out: CbfRows, ranked, c: robust_rows.RowConstants, own=None) -> None:
    """Append the robust distance row of each ranked sensed drone
    (:func:`~swarm_runtime.control.selection.rank_robust_proximity`'s entries) to ``out``; with ``own`` (the
    measured twist, ``cbf.dynamics = "lag"``) the second-order row."""
    for _, j, x, y, r in ranked:
        row, rhs = robust_rows.distance_row(x, y, r, c)
        if own is not None:
            m3 = dynamics_rows.distance_drift_bound(x, y, r, c, own)
            spread = 2.0 * r * math.hypot(own.vx, own.vy)
            rhs = dynamics_rows.second_order_rhs(rhs, c.tau_v, m3, c.lag_gain, _dot(row, own), spread)
        out.rows.append(row)
        out.g.append(rhs)
        out.prox.append(j)


def _dot(row, own) -> float:
    """``row . (v, omega)``: a row's own term on the measured twist."""
    return row[0] * own.vx + row[1] * own.vy + row[2] * own.omega


def _lag_rhs(x, y, r, c, own, vx, vy, e, rows, rhs) -> tuple[float, float, float]:
    """The second-order right-hand sides of h1, h2 and h3
    (:func:`~swarm_runtime.control.dynamics_rows.second_order_rhs`). ``rows``: their rows at the disc's
    centre (h1 and h2 with the omega coefficient ``c^ - r k``: the own term is taken at ``c^``, its spread over
    the disc ``r k |omega|``)."""
    tau, kappa, spread = c.tau_v, c.lag_gain, r * c.k
    row1, row2, row3 = rows
    m1 = dynamics_rows.fov_drift_bound(x, y, r, 1, c, own, vx, vy, e)
    m2 = dynamics_rows.fov_drift_bound(x, y, r, -1, c, own, vx, vy, e)
    m3 = dynamics_rows.distance_drift_bound(x, y, r, c, own)
    turn = spread * abs(own.omega)
    g1 = dynamics_rows.second_order_rhs(rhs[0], tau, m1, kappa, _dot(row1, own) + spread * own.omega, turn)
    g2 = dynamics_rows.second_order_rhs(rhs[1], tau, m2, kappa, _dot(row2, own) + spread * own.omega, turn)
    spread3 = 2.0 * r * math.hypot(own.vx, own.vy)
    g3 = dynamics_rows.second_order_rhs(rhs[2], tau, m3, kappa, _dot(row3, own), spread3)
    return g1, g2, g3
