"""The lag plant (swarm_runtime/dynamics/lag.py) against an independent reference: the model's ODE
integrated numerically (scipy's RK45 at tight tolerances), tick by tick with the command held."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from swarm_runtime.dynamics import GUST_STREAM, LagParams, LagPlant, build_plant, gust_step, lag_step
from swarm_runtime.errors import SwarmError
from swarm_runtime.scenario.plant import PlantConfig

DT = 0.02


def _ode_tick(state: np.ndarray, target: tuple[float, float], w: float, p: LagParams) -> np.ndarray:
    """One tick of ``[x, y, theta, vx, vy, omega]`` under the continuous model, the world-frame target held
    (no acceleration limit: the reference of the unsaturated lag)."""

    def f(_t: float, s: np.ndarray) -> list[float]:
        return [
            s[3] + p.wind[0],
            s[4] + p.wind[1],
            s[5],
            (target[0] - s[3]) / p.tau_v,
            (target[1] - s[4]) / p.tau_v,
            (w - s[5]) / p.tau_omega,
        ]

    sol = solve_ivp(f, (0.0, DT), state, method="RK45", rtol=1e-12, atol=1e-14)
    return sol.y[:, -1]


def test_lag_step_is_the_exact_solution_of_the_lag() -> None:
    v, u, tau = (0.3, -0.2), (-0.1, 0.4), 0.25
    v1, d = lag_step(v, u, DT, tau)
    a = math.exp(-DT / tau)
    for k in range(2):
        assert v1[k] == pytest.approx(u[k] + a * (v[k] - u[k]), abs=1e-15)
        # the displacement is the integral of u + (v - u) exp(-t / tau)
        assert d[k] == pytest.approx(DT * u[k] + tau * (1 - a) * (v[k] - u[k]), abs=1e-15)
    # and one dimension (a yaw rate) the same way
    (w1,), (dth,) = lag_step((0.5,), (-1.0,), DT, 0.1)
    assert w1 == pytest.approx(-1.0 + math.exp(-0.2) * 1.5)


def test_the_acceleration_limit_clips_the_change_and_flies_it_at_constant_acceleration() -> None:
    v, u, tau, a_max = (0.0, 0.0), (1.0, 1.0), 0.1, 2.0
    v1, d = lag_step(v, u, DT, tau, a_max)
    assert math.hypot(*v1) == pytest.approx(a_max * DT, rel=1e-12)
    assert v1[0] == pytest.approx(v1[1])  # along the lag's own direction
    assert d == pytest.approx(tuple(0.5 * DT * x for x in v1), rel=1e-12)
    # below the limit, the limit changes nothing
    assert lag_step(v, (0.01, 0.0), DT, tau, a_max) == lag_step(v, (0.01, 0.0), DT, tau)


def test_the_plant_matches_the_ode_tick_by_tick() -> None:
    """Turning while accelerating, with wind: poses and velocities equal the ODE's over 200 ticks."""
    p = LagParams(tau_v=0.3, tau_omega=0.1, accel_max=math.inf, wind=(0.05, -0.02))
    poses = {0: (1.0, 2.0, 0.3)}
    plant = LagPlant(p, poses, DT, seed=0)
    state = np.array([1.0, 2.0, 0.3, 0.0, 0.0, 0.0])
    for k in range(200):
        u = (0.4 * math.cos(0.05 * k), 0.1, 0.8 if k < 100 else -0.5)
        theta = state[2]
        target = (
            math.cos(theta) * u[0] - math.sin(theta) * u[1],
            math.sin(theta) * u[0] + math.cos(theta) * u[1],
        )
        state = _ode_tick(state, target, u[2], p)
        plant.step(poses, {0: u})
        x, y, th = poses[0]
        assert (x, y) == pytest.approx((state[0], state[1]), abs=1e-9)
        assert math.remainder(th - state[2], 2 * math.pi) == pytest.approx(0.0, abs=1e-9)
        (_, v, omega) = next(iter(plant.velocities()))
        assert v == pytest.approx((state[3], state[4]), abs=1e-9) and omega == pytest.approx(
            state[5], abs=1e-9
        )


def test_a_drone_at_rest_answers_a_step_with_the_time_constant() -> None:
    p = LagParams(tau_v=0.3, accel_max=math.inf)
    poses = {0: (0.0, 0.0, 0.0)}
    plant = LagPlant(p, poses, DT, seed=0)
    ticks = round(0.3 / DT)
    for _ in range(ticks):
        plant.step(poses, {0: (0.5, 0.0, 0.0)})
    vx = plant.twist(0, poses[0][2])[0]
    assert vx == pytest.approx(0.5 * (1 - math.exp(-1)), rel=1e-9)  # 63 % after tau
    # a missing command is hover: the velocity decays towards 0
    for _ in range(200):
        plant.step(poses, {})
    assert abs(plant.twist(0, poses[0][2])[0]) < 1e-5


def test_the_twist_is_the_ground_velocity_in_the_body_frame() -> None:
    p = LagParams(tau_v=0.1, accel_max=math.inf, wind=(0.1, 0.0))
    poses = {0: (0.0, 0.0, math.pi / 2)}
    plant = LagPlant(p, poses, DT, seed=0)
    for _ in range(300):
        plant.step(poses, {0: (0.2, 0.0, 0.0)})  # forward = world +y at this heading
    vx, vy, omega = plant.twist(0, poses[0][2])
    # ground velocity (0.1, 0.2) seen from a drone facing +y: forward 0.2, to its right 0.1 (y = -0.1)
    assert (vx, vy, omega) == pytest.approx((0.2, -0.1, 0.0), abs=1e-9)


def test_gusts_are_seeded_per_drone_and_ornstein_uhlenbeck() -> None:
    p = LagParams(gust_std=0.2, gust_tau=0.5)
    start = {0: (0.0, 0.0, 0.0), 1: (5.0, 0.0, 0.0)}
    a, b = dict(start), dict(start)
    pa, pb = LagPlant(p, a, DT, seed=7), LagPlant(p, b, DT, seed=7)
    only_0 = {0: start[0]}
    p0 = LagPlant(p, only_0, DT, seed=7)
    for _ in range(50):
        pa.step(a, {})
        pb.step(b, {})
        p0.step(only_0, {})
    assert a == b  # same seed, same run
    assert a[0] == only_0[0]  # a drone's draws do not depend on the other drones
    assert a[0] != a[1]
    c = dict(start)
    pc = LagPlant(p, c, DT, seed=8)
    for _ in range(50):
        pc.step(c, {})
    assert c[0] != a[0]  # another seed, other gusts
    # the exact OU transition has the stationary std and the autocorrelation exp(-lag / tau)
    rng = np.random.default_rng([3, 0, GUST_STREAM])
    g, xs = (0.0,), []
    for _ in range(200_000):
        g = gust_step(g, (rng.standard_normal(),), DT, 0.2, 0.5)
        xs.append(g[0])
    x = np.array(xs[1000:])
    assert x.std() == pytest.approx(0.2, rel=0.05)
    lag = round(0.5 / DT)
    assert np.corrcoef(x[:-lag], x[lag:])[0, 1] == pytest.approx(math.exp(-1), abs=0.05)


def test_without_gusts_nothing_is_drawn_and_different_seeds_agree() -> None:
    p = LagParams(wind=(0.1, 0.1))
    a, b = {0: (0.0, 0.0, 0.0)}, {0: (0.0, 0.0, 0.0)}
    pa, pb = LagPlant(p, a, DT, seed=1), LagPlant(p, b, DT, seed=2)
    for _ in range(10):
        pa.step(a, {0: (0.1, 0.0, 0.1)})
        pb.step(b, {0: (0.1, 0.0, 0.1)})
    assert a == b


def test_build_plant_is_none_for_kinematic_and_checks_parameters() -> None:
    assert build_plant(None, {0: (0, 0, 0)}, DT, 0) is None
    assert build_plant(PlantConfig(), {0: (0, 0, 0)}, DT, 0) is None
    assert isinstance(build_plant(PlantConfig(kind="lag", tau_v=0.1), {0: (0, 0, 0)}, DT, 0), LagPlant)
    with pytest.raises(SwarmError, match="tau_v"):
        LagParams(tau_v=0.0)
    with pytest.raises(SwarmError, match="gust_std"):
        LagParams(gust_std=-1.0)
