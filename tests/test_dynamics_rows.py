"""The lag rows (cbf.dynamics = "lag", control/dynamics_rows.py): each row implies the HOCBF condition,
checked against a simulation of the model (tests/dynamics_reference.py); in a closed loop with a lagging
plant they keep h >= 0 where the kinematic rows let it go negative; the controller, the scenario and the wire
carry them; a lockstep recording verifies exactly."""

from __future__ import annotations

import dataclasses
import math
import random
from dataclasses import dataclass
from types import SimpleNamespace

import dynamics_reference as ref
import pytest
from helpers import assert_bad_field_exits_2, record_run

from swarm_runtime.bag.recording import Recording
from swarm_runtime.bag.verify import verify_recording
from swarm_runtime.control import qp_build
from swarm_runtime.control.cbf import CbfParams, FovCbf
from swarm_runtime.control.controller import DroneController
from swarm_runtime.control.dynamics_rows import OwnTwist, second_order_rhs
from swarm_runtime.control.robust_rows import NeighborInput, RowConstants
from swarm_runtime.control.types import Command, Detections, QpReport
from swarm_runtime.errors import ParameterError
from swarm_runtime.scenario import load_scenario, scenario_from_toml
from swarm_runtime.wire import messages

LAG = CbfParams(v_max=0.5, dynamics="lag", tau_v=0.3, accel_max=1.0, range_row=True, detection_range=6.0)
#: Row index of each barrier in robust_fov_rows' layout with the range row: h1, h2, h3, h4, h1 hi, h2 hi.
ROWS = {"h1": (0, 4), "h2": (1, 5), "h3": (2,), "h4": (3,)}


def _disc(rng: random.Random, radius: float) -> tuple[float, float]:
    a, s = rng.uniform(0, 2 * math.pi), radius * math.sqrt(rng.random())
    return s * math.cos(a), s * math.sin(a)


def _case(rng: random.Random, estimated: bool, p: CbfParams):
    x, y = rng.uniform(0.3, 3.5), rng.uniform(-2.5, 2.5)
    r = 0.0 if rng.random() < 0.4 else rng.uniform(0.0, 0.2)
    own = OwnTwist(*_disc(rng, p.v_max), rng.uniform(-p.omega_max, p.omega_max))
    if estimated:
        vh = _disc(rng, p.v_max)
        e = rng.uniform(0.02, 0.4)
        while True:  # the true velocity: within e of the estimate and within v_max
            dv = _disc(rng, e)
            vj = (vh[0] + dv[0], vh[1] + dv[1])
            if math.hypot(*vj) <= p.v_max:
                break
        n = NeighborInput(7, x, y, r, vh[0], vh[1], e)
    else:
        vj = _disc(rng, p.v_max)
        n = NeighborInput(7, x, y, r)
    aj = _disc(rng, p.accel_max)
    dp = _disc(rng, r)
    return n, own, vj, aj, (x + dp[0], y + dp[1])


@pytest.mark.parametrize(("estimated", "kappa"), [(False, 1.0), (True, 1.0), (False, 3.0), (True, 3.0)])
def test_every_lag_row_implies_the_hocbf_condition_of_the_simulated_model(
    estimated: bool, kappa: float
) -> None:
    """For random true states (position in the disc, admissible neighbour velocity and acceleration) and
    random commands within the own limits that satisfy a barrier's rows, psi_dot + psi / tau >= 0 in the
    reference simulation. Many commands lie close to the row's border (the check is not vacuous)."""
    rng = random.Random(21 + estimated + 10 * kappa)
    p = dataclasses.replace(LAG, lag_gain=kappa)
    c = RowConstants.of(p)
    consts = (p.half_fov_tan, p.safe_distance, p.detection_range, p.gamma_f, p.gamma_s, p.gamma_r)
    checked = near = 0
    side = p.v_max * math.cos(math.pi / p.speed_polygon_sides)
    for _ in range(150):
        n, own, vj, aj, true_p = _case(rng, estimated, p)
        rows = qp_build.robust_fov_rows([(0.0, n)], c, p, p.detection_range, own)
        for kind, idx in ROWS.items():
            for _ in range(6):
                u = (*_disc(rng, side), rng.uniform(-p.omega_max, p.omega_max))
                if (
                    rng.random() < 0.5
                ):  # onto the border of one of the barrier's rows, where the bound is tight
                    i = rng.choice(idx)
                    a, b = rows.rows[i], rows.g[i]
                    a_u = sum(ai * ui for ai, ui in zip(a, u, strict=True))
                    step = (b - a_u) / sum(ai * ai for ai in a) + 1e-12
                    u = tuple(ui + step * ai for ai, ui in zip(a, u, strict=True))
                    if math.hypot(u[0], u[1]) > side or abs(u[2]) > p.omega_max:
                        continue
                slack = min(sum(a * b for a, b in zip(rows.rows[i], u, strict=True)) - rows.g[i] for i in idx)
                if slack < 0.0:
                    continue
                value = ref.hocbf_value(
                    kind, true_p, (own.vx, own.vy, own.omega), u, vj, aj, p.tau_v, consts, kappa
                )
                assert value >= -1e-5, (kind, n, own, vj, aj, true_p, u, value)
                checked += 1
                near += slack < 0.1
    assert checked > 500 and near > 30


def test_second_order_rhs_is_the_kinematic_rhs_less_tau_times_the_bound() -> None:
    assert second_order_rhs(0.4, 0.3, -2.0) == pytest.approx(1.0)
    assert second_order_rhs(0.4, 0.3, 0.0) == 0.4


def test_the_bound_is_tight_for_a_still_pair_with_the_exact_neighbour() -> None:
    """A still drone, a still neighbour known exactly (e = 0), u = 0: the row's slack and the reference's
    psi_dot + psi / tau differ only by what the bound gives away (the neighbour's acceleration a_max k, the
    worst case the reference does not draw here), i.e. the bound is not loose elsewhere."""
    p = dataclasses.replace(LAG, range_row=False, lag_gain=1.0)
    c = RowConstants.of(p)
    n = NeighborInput(1, 1.2, 0.4, 0.0, 0.0, 0.0, 0.0)
    rows = qp_build.robust_fov_rows([(0.0, n)], c, p, None, OwnTwist(0.0, 0.0, 0.0))
    consts = (p.half_fov_tan, p.safe_distance, 6.0, p.gamma_f, p.gamma_s, p.gamma_r)
    value = ref.hocbf_value("h1", (1.2, 0.4), (0, 0, 0), (0, 0, 0), (0, 0), (0, 0), p.tau_v, consts)
    slack = -rows.g[0]  # u = 0
    assert slack * 1 / p.tau_v == pytest.approx(value - c.k * p.accel_max, abs=1e-4)


# ------------------------------------------------------------------------------------- closed loop


def _chase(
    dynamics: str, *, tau_plant: float = 0.3, a_plant: float = 1.0, seconds: float = 12.0, kappa: float = 3.0
):
    """A drone at rest, hovering (u* = 0); a sensed drone 2 m behind it flies straight at it at v_max (the
    worst case realised). The plant lags (world-frame velocity tau_plant, acceleration limit a_plant, yaw
    rate 0.1 s). Returns (closest distance, statuses)."""
    dt, v_max = 0.02, 0.5
    p = CbfParams(v_max=v_max, dynamics=dynamics, tau_v=0.3, accel_max=1.0, lag_gain=kappa)
    f = FovCbf(p, robust=True)
    x = y = th = om = 0.0
    vw = [0.0, 0.0]
    cx, cy = -2.0, 0.0
    closest, statuses = math.inf, {}
    for _ in range(round(seconds / dt)):
        dx, dy = x - cx, y - cy
        dist = math.hypot(dx, dy)
        closest = min(closest, dist)
        c, s = math.cos(th), math.sin(th)
        bx, by = c * (cx - x) + s * (cy - y), -s * (cx - x) + c * (cy - y)
        twist = (c * vw[0] + s * vw[1], -s * vw[0] + c * vw[1], om)
        res = f.solve_robust([], (0.0, 0.0, 0.0), [(1, bx, by, 0.0)], twist)
        statuses[res.status] = statuses.get(res.status, 0) + 1
        ux, uy, uw = res.u
        sub = 10
        h = dt / sub
        for _ in range(sub):
            tx, ty = c * ux - s * uy, s * ux + c * uy
            ax, ay = (tx - vw[0]) / tau_plant, (ty - vw[1]) / tau_plant
            norm = math.hypot(ax, ay)
            if norm > a_plant:
                ax, ay = ax * a_plant / norm, ay * a_plant / norm
            vw[0] += ax * h
            vw[1] += ay * h
            om += (uw - om) / 0.1 * h
            x += vw[0] * h
            y += vw[1] * h
            th += om * h
            c, s = math.cos(th), math.sin(th)
            cx += v_max * dx / dist * h
            cy += v_max * dy / dist * h
    return closest, statuses


def test_the_lag_rows_keep_the_distance_where_the_kinematic_rows_lose_it() -> None:
    """Under a 0.3 s lag the kinematic distance row lets the chaser in closer than D (it asks for the flight
    velocity at once); the lag rows start fleeing early enough and stay feasible throughout."""
    D = CbfParams().safe_distance
    kinematic, _ = _chase("kinematic")
    assert kinematic < D - 0.02
    for kappa in (1.0, 3.0):
        lag, statuses = _chase("lag", kappa=kappa)
        assert lag >= D and set(statuses) == {"optimal"}, (kappa, lag, statuses)


def test_the_lag_rows_hold_on_a_faster_plant_than_modelled() -> None:
    """A plant faster than the model (0.1 s): the rows are conservative, h stays >= 0."""
    assert _chase("lag", tau_plant=0.1, a_plant=3.0)[0] >= CbfParams().safe_distance


# ------------------------------------------------------------------------------------- the solver and the controller


def test_solve_robust_with_lag_needs_a_twist_and_holds_on_a_bad_one() -> None:
    f = FovCbf(LAG, robust=True)
    with pytest.raises(ParameterError, match="twist"):
        f.solve_robust([NeighborInput(1, 1.0, 0.2)], (0.1, 0, 0))
    assert f.solve_robust([NeighborInput(1, 1.0, 0.2)], (0.1, 0, 0), (), (math.nan, 0, 0)).status == "hold"
    assert f.solve_robust([NeighborInput(1, 1.0, 0.2)], (0.1, 0, 0), (), (0.0, 0.0, 0.0)).found


def test_kinematic_dynamics_ignores_the_twist_bit_for_bit() -> None:
    """dynamics = "kinematic": the same answers with or without a twist (the first-order rows)."""
    p = CbfParams(v_max=0.5)
    a, b = FovCbf(p, robust=True), FovCbf(p, robust=True)
    rng = random.Random(3)
    for _ in range(50):
        nb = [NeighborInput(j, rng.uniform(0.4, 3), rng.uniform(-2, 2)) for j in range(4)]
        ra = a.solve_robust(nb, (0.4, 0.1, 0.2))
        rb = b.solve_robust(nb, (0.4, 0.1, 0.2), (), (0.3, -0.1, 0.5))
        assert ra.u == rb.u and ra.status == rb.status


@dataclass(frozen=True)
class _TwistDetections(Detections):
    """Detections with the measured twist a non-kinematic plant sends (plant's branch adds the field)."""

    twist: tuple[float, float, float] | None = None


def _controller(**cbf) -> DroneController:
    params = CbfParams(v_max=0.5, dynamics="lag", **cbf)
    return DroneController(SimpleNamespace(kind="hold"), [(0, 0), (10, 0), (10, 6), (0, 6)], params)


def test_the_controller_uses_the_measured_twist_or_else_its_last_command() -> None:
    ctl = _controller()
    det = Detections(0, 0.0, (2.0, 3.0, 0.0), ((4, 0.8, 0.1),))
    first = ctl.step(det)
    assert first.qp.twist == (0.0, 0.0, 0.0)  # at rest before the first command
    assert first.qp.inputs is not None and first.qp.inputs[0][:4] == (4, 0.8, 0.1, 0.0)
    second = ctl.step(dataclasses.replace(det, tick=1, t=0.02))
    assert second.qp.twist == first.u  # no twist in the detections: the last command
    measured = ctl.step(_TwistDetections(2, 0.04, (2.0, 3.0, 0.0), ((4, 0.8, 0.1),), twist=(0.2, -0.1, 0.3)))
    assert measured.qp.twist == (0.2, -0.1, 0.3)


def test_kinematic_controller_reports_no_twist() -> None:
    ctl = DroneController(SimpleNamespace(kind="hold"), [(0, 0), (10, 0), (10, 6), (0, 6)], CbfParams())
    cmd = ctl.step(Detections(0, 0.0, (2.0, 3.0, 0.0), ((4, 0.8, 0.1),)))
    assert cmd.qp.twist is None and cmd.qp.inputs is None


def test_qp_twist_crosses_the_wire() -> None:
    report = QpReport(
        "optimal",
        3.0,
        (4,),
        ((4, 1.0, 0.5, 0.4),),
        (),
        0.0,
        0.0,
        ((4, 1.0, 0.2, 0.0, 0.0, 0.0, 0.5),),
        (0.1, -0.2, 0.3),
    )
    cmd = Command(5, 0.1, (0.1, 0.0, 0.2), (0.2, 0.0, 0.0), report)
    back = messages.decode_cmd(messages.encode_cmd(cmd))
    assert back == cmd and back.qp.twist == (0.1, -0.2, 0.3)
    plain = dataclasses.replace(cmd, qp=dataclasses.replace(report, twist=None))
    assert "twist" not in messages.cmd_to_map(plain)["qp"]
    assert messages.decode_cmd(messages.encode_cmd(plain)).qp.twist is None


# ------------------------------------------------------------------------------------- the scenario


def test_a_kinematic_scenario_resolves_to_the_toml_it_always_did() -> None:
    text = load_scenario("paper-coverage").to_toml()
    assert "dynamics" not in text and "tau_v" not in text and "accel_max" not in text


def test_lag_fields_round_trip_and_set_the_estimators_bound() -> None:
    base = load_scenario("paper-validation").to_toml()
    lag = base.replace("[cbf]\n", '[cbf]\ndynamics = "lag"\ntau_v = 0.2\naccel_max = 2.5\n', 1)
    s = scenario_from_toml(lag + "\n[tracking]\nenabled = true\n")
    assert s.cbf.dynamics == "lag" and s.cbf.tau_v == 0.2 and s.cbf.accel_max == 2.5
    assert s.tracking is not None and s.tracking.accel_max == 2.5  # tracking.accel_max defaults to cbf's
    assert scenario_from_toml(s.to_toml()) == s
    explicit = scenario_from_toml(lag + "\n[tracking]\naccel_max = 0.7\n")
    assert explicit.tracking is not None and explicit.tracking.accel_max == 0.7
    kinematic = scenario_from_toml(base + "\n[tracking]\nenabled = true\n")
    assert kinematic.tracking is not None and kinematic.tracking.accel_max == 0.1  # as every row before


@pytest.mark.parametrize(
    ("line", "field"),
    [
        ('dynamics = "second-order"', "cbf.dynamics"),
        ("tau_v = 0.0", "cbf.tau_v"),
        ("accel_max = -1", "cbf.accel_max"),
        ('dynamics = "lag"\ntau_v = 0.05', "cbf.lag_gain"),  # kappa / tau_v faster than the tick
    ],
)
def test_a_bad_lag_field_exits_2_naming_it(tmp_path, line: str, field: str) -> None:
    assert_bad_field_exits_2(tmp_path, f'name = "bad"\n[cbf]\n{line}\n', field)


# ------------------------------------------------------------------------------------- verify


@pytest.mark.slow
@pytest.mark.timeout(180)
@pytest.mark.parametrize("plant", ["", '[plant]\nkind = "lag"\ntau_v = 0.3\n'])
def test_a_lag_recording_verifies_exactly(tmp_path, plant: str) -> None:
    """swarm run on a lag-rows scenario, on the kinematic plant (the twist is the last command) and on the
    lag plant (the detections' measured twist), then swarm verify re-runs the dynamics-aware controllers:
    |du| = 0, and every cmd carries qp.twist: the detections' twist when they have one."""
    text = (
        load_scenario("paper-validation")
        .to_toml()
        .replace("[cbf]\n", '[cbf]\ndynamics = "lag"\n', 1)
        .replace("v_max = 0.1", "v_max = 0.5")
    )
    path = tmp_path / "lag.toml"
    path.write_text(text + "\n" + plant)
    rec = Recording.open(record_run(tmp_path, str(path), 1))
    report = verify_recording(rec, tolerance=0.0)
    assert report.ok, report.failure_reason()
    assert all(d.max_du == 0.0 and d.compared > 0 for d in report.drones.values())
    twists = {}
    for m in rec.messages():
        if m.kind == "detections":
            det = m.decode()
            twists[(m.topic.split("/")[-2], det.tick)] = det.twist
    cmds = [(m.topic.split("/")[-2], m.decode()) for m in rec.messages() if m.kind == "cmd"]
    assert cmds and all(c.qp.twist is not None and c.qp.inputs is not None for _, c in cmds)
    if plant:
        assert all(c.qp.twist == twists[(d, c.tick)] for d, c in cmds)
        assert any(c.qp.twist != (0.0, 0.0, 0.0) for _, c in cmds)
