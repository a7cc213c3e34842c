"""The world's sensor model (world_server.sensor): noise statistics, seeding, dropouts, latency and frame
period, each against independent code written here; perfect sensing passes the truth through untouched."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarm_runtime.control import frames
from swarm_runtime.scenario import load_scenario, scenario_from_map, with_overrides
from swarm_runtime.scenario.sensing import SensorChannel
from swarm_runtime.wire import messages
from world_server.model import WorldModel
from world_server.sensor import (
    CAMERA_STREAM,
    PROXIMITY_STREAM,
    ChannelModel,
    SensorModel,
    detection_probability,
    tick_detections,
)

#: Tolerance in standard errors for statistical checks (a false alarm every ~1.7 million runs).
Z = 5.0


def _channel(**kw) -> SensorChannel:
    return SensorChannel(**kw)


def _measure_many(ch: SensorChannel, truth, frames_: int, drone: int = 0, seed: int = 7, reach: float = 6.0):
    model = ChannelModel(ch, reach, seed, [drone], CAMERA_STREAM)
    return [model.measure(drone, t, truth) for t in range(frames_)]


def test_noise_mean_and_std_match_the_configured_values() -> None:
    r0, b0 = 3.0, 0.3
    truth = ((5, r0 * math.cos(b0), r0 * math.sin(b0)),)
    ch = _channel(bearing_std_deg=2.0, range_std=0.1)
    n = 20_000
    out = _measure_many(ch, truth, n)
    pts = np.array([p[0][1:] for _, p in out])
    assert all(c is None for c, _ in out)  # neither late nor slow: no captured
    r = np.hypot(pts[:, 0], pts[:, 1])
    b = np.arctan2(pts[:, 1], pts[:, 0])
    range_err = r / r0 - 1.0  # a fraction of the range
    bearing_err = np.degrees(b - b0)
    for err, sigma in ((range_err, 0.1), (bearing_err, 2.0)):
        assert abs(err.mean()) < Z * sigma / math.sqrt(n)
        # the sample std of n normals has a standard error of sigma / sqrt(2 (n - 1))
        assert abs(err.std(ddof=1) - sigma) < Z * sigma / math.sqrt(2 * (n - 1))
    # bearing and range errors are independent
    assert abs(np.corrcoef(range_err, bearing_err)[0, 1]) < Z / math.sqrt(n)


def test_the_draws_are_the_documented_ones() -> None:
    """Independent code: per frame, m uniforms then a (2, m) block of normals (range row, bearing row)
    from default_rng([seed, drone, stream]); detected iff u < p(r)."""
    ch = _channel(bearing_std_deg=1.5, range_std=0.05, p_detect=0.9, p_detect_far=0.6)
    truth = ((1, 1.0, 0.2), (4, 2.5, -1.0), (9, 4.0, 1.5))
    seed, drone, reach = 11, 3, 6.0
    model = ChannelModel(ch, reach, seed, [drone], PROXIMITY_STREAM)
    rng = np.random.default_rng([seed, drone, PROXIMITY_STREAM])
    kept = 0
    for tick in range(200):
        _, got = model.measure(drone, tick, truth)
        u = rng.random(3)
        z = rng.standard_normal((2, 3))
        want = []
        for k, (j, x, y) in enumerate(truth):
            r = math.hypot(x, y)
            p = 0.9 + (0.6 - 0.9) * min(r / reach, 1.0)
            if u[k] < p:
                rr = r * (1.0 + 0.05 * z[0, k])
                bb = math.atan2(y, x) + math.radians(1.5) * z[1, k]
                want.append((j, rr * math.cos(bb), rr * math.sin(bb)))
        assert [g[0] for g in got] == [w[0] for w in want]
        np.testing.assert_allclose([g[1:] for g in got], [w[1:] for w in want], rtol=0, atol=1e-12)
        kept += len(got)
    assert 0 < kept < 600


def test_same_seed_same_detections_other_drone_independent() -> None:
    ch = _channel(bearing_std_deg=2.0, range_std=0.1, p_detect=0.8)
    truth = ((1, 2.0, 0.5),)
    ids = [0, 1, 2]
    a = ChannelModel(ch, 6.0, 3, ids, CAMERA_STREAM)
    b = ChannelModel(ch, 6.0, 3, ids, CAMERA_STREAM)
    c = ChannelModel(ch, 6.0, 4, ids, CAMERA_STREAM)
    n = 4000
    ra, rb, rc, r_other = [], [], [], []
    for tick in range(n):
        # served in different orders: a drone's draws do not depend on the others'
        ra.append([a.measure(i, tick, truth) for i in ids])
        rb.append([b.measure(i, tick, truth) for i in reversed(ids)][::-1])
        rc.append(c.measure(0, tick, truth))
        r_other.append(ra[-1][1])
    assert ra == rb
    assert [x[0] for x in ra] != rc  # another seed, other draws

    def range_errors(series):
        return np.array([math.hypot(*p[0][1:]) if p else math.nan for _, p in series])

    e0, e1 = range_errors([x[0] for x in ra]), range_errors(r_other)
    both = ~np.isnan(e0) & ~np.isnan(e1)
    assert both.sum() > 0.5 * n
    assert abs(np.corrcoef(e0[both], e1[both])[0, 1]) < Z / math.sqrt(both.sum())
    # the dropouts too: detection of drone 0 and drone 1 independent
    d0, d1 = ~np.isnan(e0), ~np.isnan(e1)
    joint, p0, p1 = (d0 & d1).mean(), d0.mean(), d1.mean()
    assert abs(joint - p0 * p1) < Z * math.sqrt(p0 * p1 * (1 - p0 * p1) / n)


@pytest.mark.parametrize(
    ("p_near", "p_far", "r", "expected"),
    [
        (0.7, 0.7, 3.0, 0.7),
        (0.9, 0.5, 3.0, 0.7),
        (0.9, 0.5, 6.0, 0.5),
        (0.9, 0.5, 0.0, 0.9),
        (0.9, 0.5, 9.0, 0.5),
    ],
)
def test_dropout_rate_is_p_detect_falling_linearly_with_range(p_near, p_far, r, expected) -> None:
    ch = _channel(p_detect=p_near, p_detect_far=p_far)
    assert detection_probability(ch, r, 6.0) == pytest.approx(expected)
    truth = ((2, r * math.cos(0.1), r * math.sin(0.1)),)
    n = 20_000
    out = _measure_many(ch, truth, n)
    rate = sum(1 for _, p in out if p) / n
    assert abs(rate - expected) < Z * math.sqrt(expected * (1 - expected) / n)
    # without noise, a detected neighbour is the truth bit for bit
    assert all(p == truth for _, p in out if p)


@pytest.mark.parametrize(("latency", "period"), [(0, 3), (3, 1), (5, 2), (2, 4)])
def test_latency_and_period_deliver_the_newest_arrived_frame(latency: int, period: int) -> None:
    ch = _channel(latency_ticks=latency, period_ticks=period)
    model = ChannelModel(ch, 6.0, 0, [0], CAMERA_STREAM)
    for tick in range(60):
        truth = ((1, 1.0 + tick, 0.0),)  # the truth says when it was taken
        captured, points = model.measure(0, tick, truth)
        newest = (tick - latency) // period * period  # independent: last capture tick c = 0 mod k, c + L <= t
        if newest < 0:
            assert (captured, points) == (None, ())  # no frame has arrived yet
        else:
            assert captured == newest
            assert points == ((1, 1.0 + newest, 0.0),)


def _scenario(sensor: dict | None, n: int = 4, **world):
    sc = load_scenario("ring-12")
    data = sc.to_map()
    data["drones"] = data["drones"][:n]
    data["world"].update(world)
    if sensor is not None:
        data["sensor"] = sensor
    return scenario_from_map(data)


def test_a_delayed_frame_is_relative_to_the_pose_at_capture() -> None:
    sc = _scenario({"camera": {"latency_ticks": 4, "period_ticks": 3}}, proximity_range=3.0)
    model, sensor = WorldModel(sc), SensorModel.of(sc)
    assert sensor is not None
    history = []
    rng = np.random.default_rng(0)
    checked = 0
    for tick in range(40):
        history.append(dict(model.poses))
        seen, sensed = tick_detections(model, sensor, tick, tick * sc.dt)
        assert seen == model.all_detections()  # the truth, for world/state's edges
        for i, det in sensed.items():
            assert det.pose == model.poses[i]  # always the current odometry
            assert det.proximity_captured is None and det.proximity == tuple(model.all_proximity()[i])
            if det.captured is None:
                assert tick < 4 and det.neighbors == ()
                continue
            then = history[det.captured]
            for j, x, y in det.neighbors:
                assert (x, y) == frames.world_to_body(then[i], then[j][:2])
                checked += 1
        model.step({i: (0.1, 0.0, float(rng.uniform(-1, 1))) for i in model.ids})
    assert checked > 20


def test_perfect_sensing_passes_the_truth_through_and_draws_nothing() -> None:
    perfect = _scenario({"camera": {}, "proximity": {"p_detect": 1.0}}, proximity_range=3.0)
    absent = _scenario(None, proximity_range=3.0)
    assert SensorModel.of(perfect) is None and SensorModel.of(absent) is None
    m1, m2 = WorldModel(perfect), WorldModel(absent)
    seen1, msgs1 = tick_detections(m1, SensorModel.of(perfect), 0, 0.0)
    seen2, msgs2 = tick_detections(m2, None, 0, 0.0)
    assert seen1 == seen2
    for i in m1.ids:
        payload = messages.encode_detections(msgs1[i])
        assert payload == messages.encode_detections(msgs2[i])
        assert b"captured" not in payload
        assert msgs1[i].neighbors == tuple(seen1[i])
    # a perfect channel inside a noisy model passes its truth through too
    noisy_camera = _scenario({"camera": {"range_std": 0.1}}, proximity_range=3.0)
    sensor = SensorModel.of(noisy_camera)
    assert sensor is not None and sensor.proximity.channel.perfect
    truth = ((3, 0.5, 0.25),)
    assert sensor.proximity.measure(0, 0, truth) == (None, truth)
    # no proximity sensor (range 0): its error model has nothing to sense and sends no frame ticks
    late_ring = {"proximity": {"latency_ticks": 3, "range_std": 0.1}}
    assert SensorModel.of(_scenario(late_ring, proximity_range=0.0)) is None
    assert SensorModel.of(_scenario(late_ring, proximity_range=1.0)) is not None


def test_a_sensing_run_keeps_the_truth_and_differs_from_perfect() -> None:
    """In-process: world/state holds the true poses and edges; the detections what was measured."""
    from swarm_runtime.sweep.engine import run_lockstep

    noisy = {"camera": {"bearing_std_deg": 2.0, "range_std": 0.1, "p_detect": 0.8, "latency_ticks": 2}}
    sc = with_overrides(_scenario(noisy, n=6, proximity_range=1.0), duration=1.0)
    run = run_lockstep(sc)
    again = run_lockstep(sc)
    assert [s.poses for s in run.states] == [s.poses for s in again.states]  # deterministic for a seed
    for st in run.states:
        model = WorldModel(sc)
        model.poses = {int(r[0]): (r[1], r[2], r[3]) for r in st.poses}
        assert list(st.edges) == WorldModel.edges(model.all_detections())
    dets = run.detections()
    assert set(dets) == set(sc.drone_ids) and all(len(v) == sc.ticks for v in dets.values())
    assert any(d.captured == t - 2 for v in dets.values() for t, d in v)
    other = run_lockstep(with_overrides(sc, seed=sc.seed + 1)).detections()
    assert [d.neighbors for _, d in other[0]] != [
        d.neighbors for _, d in dets[0]
    ]  # another seed, other noise
