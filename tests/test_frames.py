"""SE(2) frames: transforms, the exact integration of eq. (2), the FOV test."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarm_runtime.control.frames import (
    body_to_world,
    in_fov,
    integrate_body_velocity,
    points_body_to_world,
    points_world_to_body,
    rotation,
    vector_body_to_world,
    vector_world_to_body,
    world_to_body,
    wrap_angle,
)

# ------------------------------------------------------------------------------------------ helpers


def _eq2_rhs(state: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Eq. (2): d/dt (x, y, theta) = wR_i(theta) (vx, vy, omega), written out by hand."""
    c, s = math.cos(state[2]), math.sin(state[2])
    return np.array([c * u[0] - s * u[1], s * u[0] + c * u[1], u[2]])


def _rk4(pose, u, dt: float, steps: int = 400) -> np.ndarray:
    """Classic RK4 of eq. (2) with ``steps`` sub-steps (theta not wrapped)."""
    x = np.array(pose, dtype=float)
    u = np.asarray(u, dtype=float)
    h = dt / steps
    for _ in range(steps):
        k1 = _eq2_rhs(x, u)
        k2 = _eq2_rhs(x + 0.5 * h * k1, u)
        k3 = _eq2_rhs(x + 0.5 * h * k2, u)
        k4 = _eq2_rhs(x + h * k3, u)
        x = x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


def _euler(pose, u, dt: float, steps: int = 200_000) -> np.ndarray:
    """Many tiny explicit Euler steps of eq. (2), vectorised over the step index (theta is linear in t)."""
    x0, y0, th0 = (float(v) for v in pose)
    vx, vy, om = (float(v) for v in u)
    h = dt / steps
    th = th0 + om * h * np.arange(steps)
    dx = (np.cos(th) * vx - np.sin(th) * vy) * h
    dy = (np.sin(th) * vx + np.cos(th) * vy) * h
    return np.array([x0 + dx.sum(), y0 + dy.sum(), th0 + om * dt])


def _angle_diff(a: float, b: float) -> float:
    return abs(math.remainder(a - b, 2 * math.pi))


def _random_pose(rng) -> tuple[float, float, float]:
    return (float(rng.uniform(-10, 10)), float(rng.uniform(-10, 10)), float(rng.uniform(-math.pi, math.pi)))


# ------------------------------------------------------------------------------------------ wrap / rotation


def test_wrap_angle_range_and_equivalence():
    rng = np.random.default_rng(0)
    values = np.concatenate(
        (rng.uniform(-100, 100, 2000), [0.0, math.pi, -math.pi, 3 * math.pi, -3 * math.pi])
    )
    for a in values:
        w = wrap_angle(float(a))
        assert -math.pi < w <= math.pi
        assert math.isclose(math.cos(w), math.cos(a), abs_tol=1e-9)
        assert math.isclose(math.sin(w), math.sin(a), abs_tol=1e-9)
    assert wrap_angle(-math.pi) == math.pi
    assert wrap_angle(math.pi) == math.pi
    assert wrap_angle(0.0) == 0.0
    assert wrap_angle(2 * math.pi) == pytest.approx(0.0, abs=1e-15)
    assert wrap_angle(0.5) == 0.5


def test_rotation_is_so2():
    for th in np.linspace(-4, 4, 17):
        R = rotation(float(th))
        assert np.allclose(R @ R.T, np.eye(2))
        assert np.linalg.det(R) == pytest.approx(1.0)
        assert np.allclose(R @ [1.0, 0.0], [math.cos(th), math.sin(th)])


# ------------------------------------------------------------------------------------------ transforms


def test_world_body_round_trips():
    rng = np.random.default_rng(1)
    for _ in range(300):
        pose = _random_pose(rng)
        pw = rng.uniform(-10, 10, 2)
        pb = world_to_body(pose, pw)
        assert np.allclose(body_to_world(pose, pb), pw, atol=1e-12)
        # Explicit definition: i_p = wR_i^T (w_p - w_p_i).
        assert np.allclose(pb, rotation(pose[2]).T @ (pw - np.array(pose[:2])), atol=1e-12)
        vw = rng.uniform(-3, 3, 2)
        vb = vector_world_to_body(pose[2], vw)
        assert np.allclose(vector_body_to_world(pose[2], vb), vw, atol=1e-12)
        assert np.allclose(vb, rotation(pose[2]).T @ vw, atol=1e-12)
        assert math.hypot(*vb) == pytest.approx(math.hypot(*vw))


def test_vectorised_transforms_match_scalar():
    rng = np.random.default_rng(2)
    pose = _random_pose(rng)
    pts = rng.uniform(-5, 5, (50, 2))
    body = points_world_to_body(pose, pts)
    assert body.shape == (50, 2)
    assert np.allclose(body, [world_to_body(pose, p) for p in pts], atol=1e-12)
    assert np.allclose(points_body_to_world(pose, body), pts, atol=1e-12)
    assert np.allclose(points_body_to_world(pose, pts), [body_to_world(pose, p) for p in pts], atol=1e-12)
    assert points_world_to_body(pose, np.zeros((0, 2))).shape == (0, 2)


def test_body_axes():
    pose = (1.0, 2.0, math.pi / 2)  # facing +y
    assert np.allclose(world_to_body(pose, (1.0, 3.0)), (1.0, 0.0))  # straight ahead
    assert np.allclose(world_to_body(pose, (0.0, 2.0)), (0.0, 1.0))  # to the left
    assert np.allclose(body_to_world(pose, (0.0, -1.0)), (2.0, 2.0))  # right of it


# ------------------------------------------------------------------------------------------ eq. (2)


OMEGA_KINDS = ["zero", "tiny", "small", "moderate", "large", "huge"]


@pytest.mark.parametrize("omega_kind", OMEGA_KINDS)
def test_integration_matches_rk4(omega_kind):
    rng = np.random.default_rng(100 + OMEGA_KINDS.index(omega_kind))
    for _ in range(25 if omega_kind not in ("large", "huge") else 8):
        pose = _random_pose(rng)
        vx, vy = rng.uniform(-2, 2, 2)
        dt = float(rng.uniform(0.005, 1.0))
        om = {
            "zero": 0.0,
            "tiny": float(rng.uniform(-1, 1)) * 1e-9,
            "small": float(rng.uniform(-1, 1)) * 1e-4 / dt,  # around the series switch
            "moderate": float(rng.uniform(-2, 2)),
            "large": float(rng.uniform(-20, 20)),
            "huge": float(rng.choice([-1, 1]) * rng.uniform(50, 200)),
        }[omega_kind]
        u = (float(vx), float(vy), om)
        steps = max(400, int(abs(om * dt) * 50))  # RK4 sub-steps of at most 0.02 rad
        want = _rk4(pose, u, dt, steps=steps)
        got = integrate_body_velocity(pose, u, dt)
        assert got[0] == pytest.approx(want[0], abs=1e-10)
        assert got[1] == pytest.approx(want[1], abs=1e-10)
        # RK4 sums the heading over thousands of sub-steps: allow for its rounding.
        assert _angle_diff(got[2], want[2]) < 1e-9
        assert -math.pi < got[2] <= math.pi


def test_integration_matches_tiny_euler_steps():
    rng = np.random.default_rng(3)
    for om in (0.0, 1e-7, 0.3, -2.5, 15.0):
        pose = _random_pose(rng)
        u = (float(rng.uniform(-1, 1)), float(rng.uniform(-1, 1)), om)
        dt = 0.5
        want = _euler(pose, u, dt, steps=200_000)
        got = integrate_body_velocity(pose, u, dt)
        # Euler is first order: error ~ |v| |omega| dt^2 / (2 N).
        tol = 1e-6 * (1 + abs(om))
        assert np.allclose(got[:2], want[:2], atol=tol)
        assert _angle_diff(got[2], want[2]) < 1e-12


def test_small_phi_series_is_continuous():
    """Across the switch to the Taylor series the displacement is smooth (no jump at |phi| = 1e-4)."""
    pose = (0.3, -0.2, 0.7)
    u_lin = (0.8, -0.4)
    dt = 1.0
    for phi in (1e-4 * (1 - 1e-9), 1e-4 * (1 + 1e-9), -1e-4 * (1 - 1e-9), -1e-4 * (1 + 1e-9)):
        got = integrate_body_velocity(pose, (*u_lin, phi / dt), dt)
        want = _rk4(pose, (*u_lin, phi / dt), dt, steps=50)
        assert np.allclose(got[:2], want[:2], atol=1e-14)


def test_half_steps_compose():
    rng = np.random.default_rng(4)
    for _ in range(300):
        pose = _random_pose(rng)
        u = (
            float(rng.uniform(-2, 2)),
            float(rng.uniform(-2, 2)),
            float(rng.choice([0.0, 1e-8, rng.uniform(-30, 30)])),
        )
        dt = float(rng.uniform(0.001, 2.0))
        one = integrate_body_velocity(pose, u, dt)
        two = integrate_body_velocity(integrate_body_velocity(pose, u, dt / 2), u, dt / 2)
        assert np.allclose(one[:2], two[:2], atol=1e-11)
        assert _angle_diff(one[2], two[2]) < 1e-12


def test_integration_special_cases():
    pose = (1.0, 2.0, 0.5)
    assert integrate_body_velocity(pose, (0.0, 0.0, 0.0), 1.0) == pytest.approx(pose)
    assert integrate_body_velocity(pose, (1.0, 1.0, 1.0), 0.0) == pytest.approx(pose)
    # Straight line along the heading.
    x, y, th = integrate_body_velocity((0.0, 0.0, math.pi / 2), (2.0, 0.0, 0.0), 1.5)
    assert (x, y, th) == pytest.approx((0.0, 3.0, math.pi / 2), abs=1e-12)
    # A full circle returns to the start: radius v / omega.
    start = (1.0, -1.0, 0.3)
    end = integrate_body_velocity(start, (0.5, 0.0, 2 * math.pi), 1.0)
    assert np.allclose(end[:2], start[:2], atol=1e-12)
    assert _angle_diff(end[2], start[2]) < 1e-12
    # Half a circle counter-clockwise, body facing +x: centre at (0, r), ends at (0, 2r) facing -x.
    r = 0.5
    end = integrate_body_velocity((0.0, 0.0, 0.0), (r * math.pi, 0.0, math.pi), 1.0)
    assert np.allclose(end[:2], (0.0, 2 * r), atol=1e-12)
    assert _angle_diff(end[2], math.pi) < 1e-12
    # Negative dt integrates backwards.
    fwd = integrate_body_velocity(start, (0.3, -0.2, 1.3), 0.7)
    back = integrate_body_velocity(fwd, (0.3, -0.2, 1.3), -0.7)
    assert np.allclose(back[:2], start[:2], atol=1e-12)
    assert _angle_diff(back[2], start[2]) < 1e-12


def test_integration_returns_plain_floats_and_wraps():
    x, y, th = integrate_body_velocity(np.array([0.0, 0.0, 3.0]), np.array([0.0, 0.0, 1.0]), 1.0)
    assert all(type(v) is float for v in (x, y, th))
    assert th == pytest.approx(4.0 - 2 * math.pi)


# ------------------------------------------------------------------------------------------ FOV


def test_in_fov_boundaries():
    beta = math.radians(90.0)
    assert in_fov((1.0, 0.0), beta, 5.0)
    assert in_fov((1.0, 1.0), beta, 5.0)  # exactly on the left border (inclusive)
    assert in_fov((1.0, -1.0), beta, 5.0)  # exactly on the right border
    assert not in_fov((1.0, 1.0 + 1e-9), beta, 5.0)
    assert not in_fov((1.0, -1.0 - 1e-9), beta, 5.0)
    assert in_fov((5.0, 0.0), beta, 5.0)  # exactly at the range (inclusive)
    assert not in_fov((5.0 + 1e-9, 0.0), beta, 5.0)
    assert not in_fov((0.0, 0.0), beta, 5.0)  # itself
    assert not in_fov((-1.0, 0.0), beta, 5.0)  # behind
    assert not in_fov((0.0, 1.0), beta, 5.0)  # beside
    assert not in_fov((-1.0, 1e-12), math.radians(179.9), 5.0)
    assert in_fov((-0.1, 1.0), math.radians(200.0), 5.0)  # sector wider than a half plane


def test_in_fov_agrees_with_eq3_sector():
    """Inside the range, in_fov is exactly h1 >= 0 and h2 >= 0 of eq. (3) (off the borders)."""
    rng = np.random.default_rng(5)
    for beta_deg in (30.0, 100.0, 170.0):
        beta = math.radians(beta_deg)
        t = math.tan(beta / 2)
        for x, y in rng.uniform(-3, 3, (2000, 2)):
            h1, h2 = t * x + y, t * x - y
            if min(abs(h1), abs(h2)) < 1e-9:
                continue
            assert in_fov((x, y), beta, 10.0) == (h1 >= 0 and h2 >= 0)
            if math.hypot(x, y) > 2.0:
                assert not in_fov((x, y), beta, 2.0)
