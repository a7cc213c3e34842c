"""One drone's controller (swarm_runtime.control.controller): the world model's detections, proximity included,
through the task and the CBF into a command whose QP report says which rows entered."""

from __future__ import annotations

import dataclasses

from swarm_runtime.control.cbf import CbfParams, FovCbf
from swarm_runtime.scenario import load_scenario, scenario_from_map
from swarm_runtime.wire.messages import Detections, decode_cmd, encode_cmd
from world_server.model import WorldModel


def _scenario(proximity_range: float, enabled: bool = True):
    # Drone 0 faces +x; drone 1 is 0.55 m behind it (never in its FOV), drone 2 ahead.
    return scenario_from_map(
        {
            "name": "controller-unit",
            "world": {"proximity_range": proximity_range},
            "cbf": {"enabled": enabled},
            "task": {"kind": "waypoint", "goal": [1.0, 3.0]},
            "drones": [
                {"id": 0, "pose": [3.0, 3.0, 0.0]},
                {"id": 1, "pose": [2.45, 3.0, 0.0], "task": {"kind": "hold"}},
                {"id": 2, "pose": [5.0, 3.0, 3.14159], "task": {"kind": "hold"}},
            ],
        }
    )


def _step(scenario, drone: int = 0):
    model = WorldModel(scenario)
    det = Detections(
        0, 0.0, model.poses[drone], tuple(model.detections(drone)), tuple(model.proximity(drone))
    )
    return det, scenario.drone_controller(drone).step(det)


def test_proximity_rows_enter_the_qp_and_the_report():
    det, cmd = _step(_scenario(1.0))
    assert [j for j, _, _ in det.neighbors] == [2] and [j for j, _, _ in det.proximity] == [1]
    assert cmd.qp.used == (2,) and cmd.qp.proximity == (1,)
    # The waypoint lies behind, through drone 1: the distance row stops it backing into drone 1.
    free = FovCbf(CbfParams()).solve(det.neighbors, cmd.u_des)
    assert cmd.u[0] > free.u[0] + 1e-3
    expected = FovCbf(CbfParams()).solve(det.neighbors, cmd.u_des, det.proximity)
    assert cmd.u == expected.u
    assert decode_cmd(encode_cmd(cmd)) == cmd


def test_no_sensor_no_proximity_rows_and_the_papers_qp():
    scenario = _scenario(0.0)
    det, cmd = _step(scenario)
    assert det.proximity == () and cmd.qp.proximity == ()
    controller = scenario.drone_controller(0)
    assert controller.cbf.params == dataclasses.replace(scenario.cbf, max_proximity=0)
    assert controller.cbf._qp.m_cbf == 3 * scenario.cbf.max_neighbors  # the paper's OSQP instance


def test_cbf_off_ignores_every_sensor():
    det, cmd = _step(_scenario(1.0, enabled=False))
    assert det.proximity and cmd.qp.used == () and cmd.qp.proximity == ()
    assert cmd.qp.status == "unconstrained"


def test_ring_12_safe_controller_gets_proximity_rows():
    scenario = load_scenario("ring-12-safe")
    assert scenario.drone_controller(0).cbf.params.max_proximity == scenario.cbf.max_proximity == 5
