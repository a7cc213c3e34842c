"""Neighbour tracks (control/tracking.py), the velocity estimator (control/estimator.py) and the inputs
builder (control/neighbor_inputs.py): propagation by odometry, radius growth, timeout, latency, and the
estimator's bound on straight and turning neighbours."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarm_runtime.control.estimator import MIN_SAMPLES, RECENT, VelocityEstimator
from swarm_runtime.control.frames import integrate_body_velocity, vector_world_to_body, world_to_body
from swarm_runtime.control.neighbor_inputs import NeighborInputs
from swarm_runtime.control.tracking import Tracker, TrackingParams, measurement_error_bound
from swarm_runtime.control.types import Detections
from swarm_runtime.errors import ParameterError

DT, V_MAX, W_MAX = 0.02, 0.1, 1.0


def _own_path(ticks: int, u=(0.08, 0.03, 0.7), start=(2.0, 3.0, 0.3)):
    """The own poses of a drone flying a constant body twist (it moves and turns)."""
    poses = [start]
    for _ in range(ticks):
        poses.append(integrate_body_velocity(poses[-1], u, DT))
    return poses


def test_a_static_neighbour_stays_put_in_the_world_while_the_drone_moves_and_turns():
    params = TrackingParams(enabled=True, timeout=2.0)
    tr = Tracker(params, V_MAX, W_MAX, DT)
    neighbour = (4.0, 3.5)
    poses = _own_path(100)
    seen = world_to_body(poses[0], neighbour)
    tr.update(0, poses[0], [(7, *seen)])
    for k in range(1, 101):  # missed from tick 1 on: carried by the odometry alone
        (entry,) = tr.update(k, poses[k], [])
        j, x, y, r, captured, fresh = entry
        assert (j, captured, fresh) == (7, 0, False)
        # Where the neighbour really is in the body frame of the current pose, to round-off.
        assert (x, y) == pytest.approx(world_to_body(poses[k], neighbour), abs=1e-12)
        assert r == pytest.approx(V_MAX * k * DT, rel=1e-12)
    assert poses[100][2] - poses[0][2] == pytest.approx(1.4, abs=1e-9)  # it turned 80 degrees meanwhile


def test_radius_growth_measurement_bound_and_timeout():
    params = TrackingParams(enabled=True, timeout=0.5, epsilon0=0.02, epsilon1=0.05)
    tr = Tracker(params, V_MAX, W_MAX, DT)
    pose = (0.0, 0.0, 0.0)
    (entry,) = tr.update(0, pose, [(3, 3.0, 4.0)])
    eps = (0.02 + 0.05 * 5.0) / (1 - 0.05)
    assert entry == (3, 3.0, 4.0, pytest.approx(eps), 0, True)  # a fresh frame: as measured, r = eps
    # The bound holds for the true range: a true range rho with error <= e0 + e1 rho gives rho_m within it.
    for rho in (0.5, 3.0, 8.0):
        err = 0.02 + 0.05 * rho
        assert measurement_error_bound(rho + err, 0.02, 0.05) >= err - 1e-12
        assert measurement_error_bound(rho - err, 0.02, 0.05) >= err - 1e-12
    for k in range(1, 26):  # 25 ticks = 0.5 s: still in
        (entry,) = tr.update(k, pose, [])
        assert entry[3] == pytest.approx(eps + V_MAX * k * DT)
    assert tr.update(26, pose, []) == []  # 0.52 s > timeout: dropped
    (entry,) = tr.update(27, pose, [(3, 3.0, 4.1)])  # seen again: a fresh track
    assert entry[4] == 27 and entry[5]


def test_tracking_off_passes_detections_through_untouched():
    tr = Tracker(TrackingParams(enabled=False, epsilon0=0.3), V_MAX, W_MAX, DT)
    out = tr.update(5, (1.0, 2.0, 0.4), [(2, 1.234567891, -0.5), (1, 2.0, 0.1)], captured=3)
    assert out == [(1, 2.0, 0.1, 0.0, 3, True), (2, 1.234567891, -0.5, 0.0, 3, True)]
    assert tr.update(6, (1.0, 2.0, 0.4), []) == []  # a miss drops it at once (the paper)


def test_a_late_frame_is_placed_with_the_pose_at_its_capture_and_is_as_old_as_its_frame():
    params = TrackingParams(enabled=True, timeout=1.0)
    tr = Tracker(params, V_MAX, W_MAX, DT)
    poses = _own_path(20)
    neighbour = (3.0, 4.0)
    for k in range(6):
        tr.update(k, poses[k], [])
    # At tick 6 the detections hold the frame of tick 1 (5 ticks late), relative to the pose of tick 1.
    late = world_to_body(poses[1], neighbour)
    (entry,) = tr.update(6, poses[6], [(4, *late)], captured=1)
    assert entry[1:3] == pytest.approx(world_to_body(poses[6], neighbour), abs=1e-12)
    assert entry[3] == pytest.approx(V_MAX * 5 * DT) and entry[4] == 1 and entry[5]
    # Repeated (the world repeats the last frame between frames): the same frame, still aging.
    (entry,) = tr.update(7, poses[7], [(4, *late)], captured=1)
    assert entry[3] == pytest.approx(V_MAX * 6 * DT) and entry[4] == 1


def test_a_frame_older_than_the_pose_history_gets_the_own_motion_margin():
    tr = Tracker(TrackingParams(enabled=True), V_MAX, W_MAX, DT)
    (entry,) = tr.update(3, (0.0, 0.0, 0.0), [(1, 2.0, 0.0)], captured=0)  # first message, frame of tick 0
    gap = 3 * DT
    assert entry[3] == pytest.approx(V_MAX * gap + 2.0 * W_MAX * gap + V_MAX * gap)


def test_params_validation():
    for kwargs in (
        {"timeout": -1.0},
        {"epsilon1": 1.0},
        {"epsilon0": float("nan")},
        {"velocity_window": 0.0},
        {"enabled": 1},
    ):
        with pytest.raises(ParameterError, match=next(iter(kwargs))):
            TrackingParams(**kwargs)


# ------------------------------------------------------------------------------------------- estimator


def _feed(est: VelocityEstimator, path, eps: float = 0.0, rng=None, noise: float = 0.0):
    """Feed world positions path(t) every tick for 3 s; return [(t, estimate, true velocity)]."""
    out = []
    for k in range(150):
        t = k * DT
        p = np.array(path(t))
        if rng is not None:
            d = rng.normal(size=2)
            p = p + noise * d / max(np.linalg.norm(d), 1e-12) * min(abs(rng.normal()), 3.0) / 3.0
        est.add(9, t, (float(p[0]), float(p[1])), eps)
        true_v = (np.array(path(t + 1e-6)) - np.array(path(t - 1e-6))) / 2e-6
        out.append((t, est.estimate(9, t), true_v))
    return out


def test_estimator_starts_at_the_worst_case():
    est = VelocityEstimator(V_MAX, 0.5, 0.1, 0.005)
    assert est.estimate(1, 0.0).e == V_MAX
    res = _feed(est, lambda t: (1.0 + 0.05 * t, 2.0))
    for _t, v, _ in res[: MIN_SAMPLES - 1]:
        assert (v.vx, v.vy, v.e, v.samples) == (0.0, 0.0, V_MAX, 0)
    assert res[-1][1].samples > 0 and res[-1][1].e < 0.03


@pytest.mark.parametrize(
    "name, path",
    [
        ("straight", lambda t: (1.0 + 0.06 * t, 2.0 - 0.05 * t)),
        ("static", lambda t: (4.0, 1.0)),
        # Turning at 1 rad/s at 0.09 m/s: acceleration 0.09 m/s^2, within accel_max = 0.1.
        ("turning", lambda t: (3.0 + 0.09 * math.sin(t), 2.0 - 0.09 * math.cos(t))),
    ],
)
def test_estimator_bound_contains_the_true_velocity(name, path):
    est = VelocityEstimator(V_MAX, 0.5, 0.1, 0.005)
    res = _feed(est, path)
    fitted = [(v, tv) for _, v, tv in res if v.samples]
    assert len(fitted) > 100
    for v, tv in fitted:
        assert math.hypot(v.vx - tv[0], v.vy - tv[1]) <= v.e + 1e-12
        assert math.hypot(v.vx, v.vy) <= V_MAX + 1e-12
    # ... and is useful: well below the worst case once the window is full.
    assert max(v.e for v, _ in fitted[-50:]) < (0.03 if name != "turning" else 0.035)


def test_estimator_bound_with_bounded_measurement_noise():
    """Positions off by at most eps: the bound's measurement part covers it (or the worst case is kept)."""
    rng = np.random.default_rng(3)
    est = VelocityEstimator(V_MAX, 2.0, 0.02, 0.005)
    res = _feed(est, lambda t: (1.0 + 0.04 * t, 2.0 + 0.01 * t), eps=0.004, rng=rng, noise=0.004)
    fitted = [(v, tv) for _, v, tv in res if v.samples]
    assert fitted
    for v, tv in fitted:
        assert math.hypot(v.vx - tv[0], v.vy - tv[1]) <= v.e + 1e-12


def test_estimator_falls_back_to_the_worst_case_when_the_bound_reaches_v_max():
    est = VelocityEstimator(V_MAX, 0.5, 0.1, 0.005)
    res = _feed(est, lambda t: (1.0, 2.0), eps=0.05)  # 5 cm errors over half a second: useless
    assert all(v.samples == 0 and v.e == V_MAX for _, v, _ in res)


def test_a_velocity_jump_breaks_the_bound_for_a_few_frames_only():
    """A reversal from +0.08 to -0.08 m/s in one tick is beyond any acceleration bound: the model check
    (the last RECENT frames against the window) restarts the fit, and the bound holds again within
    RECENT ticks of the jump."""
    est = VelocityEstimator(V_MAX, 0.5, 0.1, 0.005)
    res = _feed(est, lambda t: (1.0 + (0.08 * t if t < 1.5 else 0.12 - 0.08 * (t - 1.5)), 2.0))
    missed = [t for t, v, tv in res if math.hypot(v.vx - tv[0], v.vy - tv[1]) > v.e + 1e-12]
    assert missed and min(missed) >= 1.5 - 1e-9 and max(missed) <= 1.5 + RECENT * DT
    assert min(v.samples for t, v, _ in res if 1.5 < t < 1.6) == RECENT  # it restarted


# ----------------------------------------------------------------------------------------- inputs builder


def test_inputs_rotate_the_world_estimate_into_the_body_frame():
    params = TrackingParams(enabled=True, timeout=1.0)
    ni = NeighborInputs(params, V_MAX, W_MAX, DT, estimated=True)
    poses = _own_path(60)
    v_world = np.array([0.05, -0.02])
    for k in range(61):
        p_world = np.array([4.0, 3.0]) + v_world * k * DT
        det = Detections(k, k * DT, poses[k], ((5, *world_to_body(poses[k], p_world)),))
        inputs, prox = ni.step(det)
    (n,) = inputs
    assert prox == []
    assert (n.vx, n.vy) == pytest.approx(vector_world_to_body(poses[60][2], v_world), abs=1e-9)
    assert n.e < 0.03 and n.r == 0.0
    # Worst-case model: no estimate (e None, reported as v_max).
    ni = NeighborInputs(params, V_MAX, W_MAX, DT, estimated=False)
    (n,) = ni.step(Detections(0, 0.0, poses[0], ((5, 1.0, 0.0),)))[0]
    assert n.e is None and n.as_list(V_MAX)[4:] == [0.0, 0.0, V_MAX]


def test_inputs_are_deterministic():
    params = TrackingParams(enabled=True, timeout=0.3, epsilon0=0.01, epsilon1=0.02)
    rng = np.random.default_rng(4)
    dets = []
    poses = _own_path(80)
    for k in range(80):
        nb = tuple(
            (j, float(rng.uniform(0.5, 4)), float(rng.uniform(-2, 2))) for j in range(4) if rng.random() < 0.7
        )
        dets.append(Detections(k, k * DT, poses[k], nb, ((9, 0.4, 0.3),)))
    a = [NeighborInputs(params, V_MAX, W_MAX, DT, estimated=True) for _ in range(2)]
    for det in dets:
        assert a[0].step(det) == a[1].step(det)


def test_late_proximity_frames_are_placed_with_their_capture_pose():
    """With tracking on, a proximity frame 3 ticks late is moved into the current body frame (the own motion
    since its capture taken out) and gets the disc eps + v_max * age; with tracking off it passes as is."""
    poses = _own_path(10)
    other = (2.4, 3.3)
    params = TrackingParams(enabled=True, epsilon0=0.01)
    ni = NeighborInputs(params, V_MAX, W_MAX, DT, estimated=False)
    for k in range(7):
        ni.step(Detections(k, k * DT, poses[k], ()))
    late = world_to_body(poses[4], other)

    class LateDetections:  # a detections message with the sensor model's frame ticks
        tick, t, pose, neighbors, proximity = 7, 7 * DT, poses[7], (), ((3, *late),)
        captured, proximity_captured = None, 4

    _, prox = ni.step(LateDetections)
    ((j, x, y, r),) = prox
    assert j == 3 and (x, y) == pytest.approx(world_to_body(poses[7], other), abs=1e-12)
    assert r == pytest.approx(0.01 + V_MAX * 3 * DT)
    off = NeighborInputs(TrackingParams(), V_MAX, W_MAX, DT, estimated=True)
    assert off.step(LateDetections)[1] == [(3, late[0], late[1], 0.0)]
