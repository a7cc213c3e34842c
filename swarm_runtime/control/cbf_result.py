"""The answer of the FOV CBF's QP (:class:`CbfResult`, re-exported by :mod:`swarm_runtime.control.cbf`)."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["CbfResult", "fill_result"]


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


def fill_result(res: CbfResult, u, status, used, h, solve_us, solver, proximity, slack) -> None:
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
