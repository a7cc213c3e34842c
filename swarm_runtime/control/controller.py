"""One drone's onboard controller: detections in, command out (task controller, then the FOV CBF).

Pure and transport-free: the agent process, ``swarm verify``, the sweep engine and the tests all run this
same object, so a recording can be re-checked offline tick by tick (same warm starts, same answers). It
knows nothing of scenario files: :meth:`swarm_runtime.scenario.Scenario.drone_controller` hands it its
parts.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from swarm_runtime.control.cbf import CbfParams, FovCbf
from swarm_runtime.control.coverage import Density
from swarm_runtime.control.kernels.warm import warm_up
from swarm_runtime.control.neighbor_inputs import NeighborInputs
from swarm_runtime.control.robust_rows import NeighborInput
from swarm_runtime.control.tasks import desired_input
from swarm_runtime.control.tracking import TrackingParams
from swarm_runtime.control.types import Command, Detections, QpReport
from swarm_runtime.errors import ParameterError


def kernel_groups(task: Any, cbf: CbfParams) -> tuple[str, ...]:
    """The groups of compiled kernels (:data:`swarm_runtime.control.kernels.warm.GROUPS`) a controller of
    this task and these CBF parameters calls: the coverage task's density (``uniform`` or ``gaussian``)
    and ``fewest-edges`` with that relaxation."""
    groups: list[str] = []
    if getattr(task, "kind", None) == "coverage":
        try:
            groups.append(Density.of(getattr(task, "density", None)).kind)
        except ParameterError:  # a bad density is the first tick's error, as it always was
            groups.append("uniform")
    if cbf.relaxation == "fewest-edges":
        groups.append("fewest-edges")
    return tuple(groups)


class DroneController:
    """The controller of one drone.

    Without tracks and with the worst-case neighbour model (the paper) it keeps no state about other
    drones: each :meth:`step` sees only the current detections, and the only state is the QP solver's
    warm start. With ``tracking.enabled`` or ``cbf.neighbor_model = "estimated"`` it owns a
    :class:`~swarm_runtime.control.neighbor_inputs.NeighborInputs` (tracks and velocity estimates, fed by
    the detections alone, deterministic) and solves :meth:`~swarm_runtime.control.cbf.FovCbf.solve_robust`;
    each command's report then carries the rows' ``inputs``.

    With ``cbf.dynamics = "lag"`` every neighbour enters through ``solve_robust`` (from a track, or as
    detected with r = 0) and the rows are the second-order rows on the drone's own velocity: the
    detections' measured ``twist`` when they carry one (a plant other than kinematic), else the last
    command this controller gave (what a kinematic drone flies: its body-frame velocity over a tick is the
    command; zero before the first). The report's ``twist`` says which velocity was used.

    Parameters
    ----------
    task : object
        The task controller's configuration (``kind`` and its gains, see
        :func:`swarm_runtime.control.tasks.desired_input`).
    bounds : sequence of (x, y)
        The room Q, a convex polygon, world frame, m.
    cbf : CbfParams
        The FOV CBF's parameters (``max_proximity = 0`` for a drone without a proximity sensor).
    cbf_enabled : bool
        False: the task's u* held to the speed limits only (the paper's Fig. 9).
    tracking : TrackingParams, optional
        The ``[tracking]`` table (None: off).
    dt : float
        The tick length, s (what a frame's age in ticks is in seconds).
    """

    def __init__(
        self,
        task: Any,
        bounds: Sequence[tuple[float, float]],
        cbf: CbfParams,
        *,
        cbf_enabled: bool = True,
        tracking: TrackingParams | None = None,
        dt: float = 0.02,
    ) -> None:
        # The compiled kernels this controller calls loaded now (or compiled once, under a lock): an agent
        # builds its controller before it says it is ready, so the first tick does not pay the loading
        # (0.2-1.3 s); only those it calls, since each further group costs 10-35 ms more of start-up.
        warm_up(kernel_groups(task, cbf))
        self.task = task
        self.bounds = bounds
        self.cbf_enabled = cbf_enabled
        estimated = cbf.neighbor_model == "estimated"
        tracked = tracking is not None and tracking.enabled
        self.lag = cbf.lag
        self.cbf = FovCbf(cbf, robust=tracked or estimated or self.lag)
        self.inputs: NeighborInputs | None = None
        # The last command's body-frame velocity: the own twist when the detections carry none.
        self.last_u: tuple[float, float, float] = (0.0, 0.0, 0.0)
        if tracked or estimated:
            if tracking is None:  # the estimator's acceleration bound is the rows' (cbf.accel_max) under lag
                tracking = TrackingParams(accel_max=cbf.accel_max) if self.lag else TrackingParams()
            self.inputs = NeighborInputs(
                tracking,
                cbf.v_max,
                cbf.omega_max,
                dt,
                estimated=estimated,
            )

    def _choose(self, inputs):
        return [n for _, n in self.cbf.select_robust(inputs)]

    def step(self, det: Detections) -> Command:
        """Compute the command for one detections message (always finite)."""
        u_des = desired_input(self.task, det.pose, det.neighbors, self.bounds)
        inputs = twist = None
        # Without the CBF the drone still obeys its own speed limits: the QP with no neighbour rows.
        if not self.cbf_enabled:
            res = self.cbf.solve((), u_des)
        elif self.inputs is not None or self.lag:
            if self.lag:
                twist = self.own_twist(det)
            if self.inputs is not None:
                # Only the neighbours that enter the QP need a velocity estimate (the selection uses positions).
                neighbors, proximity = self.inputs.step(det, self._choose)
            else:
                neighbors = [NeighborInput(int(j), float(x), float(y)) for j, x, y in det.neighbors]
                proximity = [(int(j), float(x), float(y), 0.0) for j, x, y in det.proximity]
            res = self.cbf.solve_robust(neighbors, u_des, proximity, twist)
            inputs = res.inputs
        else:
            res = self.cbf.solve(det.neighbors, u_des, det.proximity)
        self.last_u = res.u
        report = QpReport(
            res.status,
            res.solve_us,
            res.used,
            res.h,
            res.proximity,
            res.slack_fov,
            res.slack_distance,
            inputs,
            twist,
        )
        return Command(det.tick, det.t, res.u, u_des, report)

    def own_twist(self, det: Detections) -> tuple[float, float, float]:
        """The drone's own body-frame velocity for the lag rows: the detections' measured ``twist``, else
        the last command (class text)."""
        measured = getattr(det, "twist", None)
        if measured is not None:
            return (float(measured[0]), float(measured[1]), float(measured[2]))
        return self.last_u
