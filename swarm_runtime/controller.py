"""One drone's onboard controller: detections in, command out (task controller, then the FOV CBF).

Pure and transport-free: the agent process, ``swarm verify`` and the tests all run this same object, so
a recording can be re-checked offline tick by tick (same warm starts, same answers).
"""

from __future__ import annotations

import dataclasses

from .cbf import FovCbf
from .messages import Command, Detections, QpReport
from .scenario import Scenario
from .tasks import desired_input


class DroneController:
    """The controller of drone ``drone_id`` in ``scenario``.

    It keeps no state about other drones: each :meth:`step` sees only the current detections. The only
    state is the QP solver's warm start.
    """

    def __init__(self, scenario: Scenario, drone_id: int) -> None:
        self.scenario = scenario
        self.drone_id = int(drone_id)
        self.task = scenario.drone(self.drone_id).task
        self.bounds = scenario.world.bounds
        self.cbf_enabled = scenario.cbf_enabled
        params = scenario.cbf
        if scenario.world.proximity_range <= 0.0:
            # No proximity sensor, so no proximity rows: the QP (and its OSQP instance, which would carry
            # max_proximity unused rows through every ADMM iteration) is the paper's, exactly.
            params = dataclasses.replace(params, max_proximity=0)
        self.cbf = FovCbf(params)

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
