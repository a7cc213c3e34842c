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
        self.cbf = FovCbf(cbf, robust=tracked or estimated)
        self.inputs: NeighborInputs | None = None
        if tracked or estimated:
            self.inputs = NeighborInputs(
                tracking if tracking is not None else TrackingParams(),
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
        inputs = None
        # Without the CBF the drone still obeys its own speed limits: the QP with no neighbour rows.
        if not self.cbf_enabled:
            res = self.cbf.solve((), u_des)
        elif self.inputs is not None:
            # Only the neighbours that enter the QP need a velocity estimate (the selection uses positions).
            neighbors, proximity = self.inputs.step(det, self._choose)
            res = self.cbf.solve_robust(neighbors, u_des, proximity)
            inputs = res.inputs
        else:
            res = self.cbf.solve(det.neighbors, u_des, det.proximity)
        report = QpReport(
            res.status,
            res.solve_us,
            res.used,
            res.h,
            res.proximity,
            res.slack_fov,
            res.slack_distance,
            inputs,
        )
        return Command(det.tick, det.t, res.u, u_des, report)
