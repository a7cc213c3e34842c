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
from swarm_runtime.control.tasks import desired_input
from swarm_runtime.control.types import Command, Detections, QpReport


class DroneController:
    """The controller of one drone.

    It keeps no state about other drones: each :meth:`step` sees only the current detections. The only
    state is the QP solver's warm start.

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
    """

    def __init__(
        self, task: Any, bounds: Sequence[tuple[float, float]], cbf: CbfParams, *, cbf_enabled: bool = True
    ) -> None:
        self.task = task
        self.bounds = bounds
        self.cbf_enabled = cbf_enabled
        self.cbf = FovCbf(cbf)

    def step(self, det: Detections) -> Command:
        """Compute the command for one detections message (always finite)."""
        u_des = desired_input(self.task, det.pose, det.neighbors, self.bounds)
        # Without the CBF the drone still obeys its own speed limits: the QP with no neighbour rows.
        if self.cbf_enabled:
            res = self.cbf.solve(det.neighbors, u_des, det.proximity)
        else:
            res = self.cbf.solve((), u_des)
        report = QpReport(
            res.status, res.solve_us, res.used, res.h, res.proximity, res.slack_fov, res.slack_distance
        )
        return Command(det.tick, det.t, res.u, u_des, report)
