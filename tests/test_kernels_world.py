"""The world's compiled geometry (kernels/geometry.py) against the Python it replaces, bit for bit, and the
engine's cheaper lossless checks against the real round trip."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from helpers import scattered_world_model as _model

from swarm_runtime.control import coverage, frames, kernels
from swarm_runtime.control.kernels import geometry
from swarm_runtime.scenario.schema import DensityConfig
from swarm_runtime.wire import messages
from swarm_runtime.wire.messages import Command, QpReport, WorldState
from world_server import model as world_model
from world_server.model import COMPILED_MIN_N, WorldModel


def _python_sensed(model: WorldModel, monkeypatch: pytest.MonkeyPatch):
    with monkeypatch.context() as m:
        m.setattr(world_model.kernels, "COMPILED", False)
        m.setattr(world_model, "VECTOR_MIN_N", 10**9)  # the scalar definition, whatever the count
        return model.all_sensed(), model.all_detections(), model.all_proximity()


@pytest.mark.parametrize("proximity", [0.0, 1.5])
@pytest.mark.parametrize("n", [2, COMPILED_MIN_N, 12, 40])
def test_compiled_sensing_is_the_python_bit_for_bit(n: int, proximity: float, monkeypatch) -> None:
    rng = np.random.default_rng(n + int(10 * proximity))
    seen = 0
    for _ in range(15):
        model = _model(n, rng, spread=float(rng.uniform(2.0, 10.0)), proximity=proximity)
        expected = _python_sensed(model, monkeypatch)
        both = model._sensed_compiled(proximity=proximity > 0.0)
        if kernels.COMPILED:
            assert both is not None  # random poses lie nowhere near a range
            # repr: the same floats to the bit, the same types (int ids, float offsets)
            assert repr(both) == repr(expected[0])
        assert repr((model.all_sensed(), model.all_detections(), model.all_proximity())) == repr(expected)
        seen += sum(map(len, expected[0][0].values()))
    assert seen > 0


def test_compiled_sensing_leaves_the_boundaries_to_the_python(monkeypatch) -> None:
    """On a range, coincident, just beyond: the kernel declines (hypot is not the interpreter's there) or
    decides as the scalar test does; all_sensed equals the scalar definition either way."""
    model = _model(8, np.random.default_rng(3), spread=1.0)
    half, reach, prox = model.beta_rad / 2.0, model.detection_range, model.proximity_range
    fillers = {k: (50.0 + 7.0 * k, 50.0, 0.0) for k in range(10, 14)}
    cases = [
        {0: (0.0, 0.0, 0.0), 1: (reach, 0.0, 0.0)},  # exactly on the range
        {0: (0.0, 0.0, 0.0), 1: (reach * (1 + 1e-15), 0.0, 0.0)},  # just beyond
        {0: (0.0, 0.0, 0.0), 1: (reach * math.cos(half), reach * math.sin(half), 0.0)},
        {0: (0.0, 0.0, 0.0), 1: (math.cos(half), -math.sin(half), 0.0)},  # on the FOV edge (atan2 decides)
        {0: (0.0, 0.0, 0.0), 1: (0.0, 0.0, 1.0)},  # coincident
        {0: (0.0, 0.0, 0.0), 1: (prox, 0.0, 2.0)},  # on the proximity range
        {0: (0.0, 0.0, 0.0), 1: (1.0, 0.5, math.nan)},  # not finite: the Python decides
    ]
    declined = 0
    for poses in cases:
        model.poses = {**poses, **fillers}
        model.ids = tuple(model.poses)
        expected = _python_sensed(model, monkeypatch)
        declined += model._sensed_compiled(proximity=True) is None
        assert repr((model.all_sensed(), model.all_detections(), model.all_proximity())) == repr(expected)
    if kernels.COMPILED:
        assert declined >= 3  # on the ranges, and the nan


def _random_pose_and_command(rng: np.random.Generator) -> tuple[tuple, tuple]:
    scale = rng.choice([1e-7, 1e-3, 1.0, 30.0])
    pose = (float(rng.uniform(-10, 10)), float(rng.uniform(-10, 10)), float(rng.uniform(-math.pi, math.pi)))
    u = (float(rng.normal(0, 1)), float(rng.normal(0, 1)), float(rng.normal(0, 1) * scale))
    return pose, u


def test_integrate_poses_is_integrate_body_velocity_bit_for_bit() -> None:
    rng = np.random.default_rng(7)
    rows = [_random_pose_and_command(rng) for _ in range(3000)]
    rows += [((0.0, 0.0, math.pi), (0.1, 0.0, 0.0)), ((0.0, 0.0, -math.pi), (0.0, 0.0, 0.0))]
    rows += [((1.0, 2.0, 3.14), (0.0, 0.0, 5.0)), ((1.0, 2.0, -3.14), (0.0, 0.0, -5.0))]  # wraps
    rows += [((0.0, 0.0, -0.0), (-0.0, 0.0, -0.0)), ((0.0, 0.0, 0.0), (0.0, 0.0, 4.999e-3))]
    poses = np.array([p for p, _ in rows])
    cmds = np.array([u for _, u in rows])
    new = np.empty_like(poses)
    assert geometry.integrate_poses(poses, cmds, 0.02, new)
    for (pose, u), got in zip(rows, new.tolist(), strict=True):
        assert repr(tuple(got)) == repr(frames.integrate_body_velocity(pose, u, 0.02))


def test_integrate_poses_declines_what_is_not_finite() -> None:
    poses = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]])
    for bad in ([math.nan, 0.0, 0.0], [0.0, 0.0, math.inf], [1e308, 0.0, 0.0]):
        cmds = np.array([[0.1, 0.0, 0.0], bad])
        assert not geometry.integrate_poses(poses, cmds, 0.02 if bad[0] != 1e308 else 1e10, np.empty((2, 3)))


def test_remainder_is_cpythons() -> None:
    rng = np.random.default_rng(11)
    two_pi = 2.0 * math.pi
    values = list(rng.uniform(-20, 20, 5000)) + [k * math.pi for k in range(-9, 10)]
    values += [0.0, -0.0, math.pi, -math.pi, two_pi, -two_pi, 1e-300, -5e-324, 1e17, -3e16]
    for x in values:
        assert math.remainder(x, two_pi).hex() == geometry._remainder(float(x), two_pi).hex()
    for x, y in [(3.0, 2.0), (5.0, 2.0), (-3.0, 2.0), (-5.0, 2.0), (1.5, 1.0), (2.5, 1.0), (-0.5, 1.0)]:
        assert math.remainder(x, y).hex() == geometry._remainder(x, y).hex()  # halfway: the even multiple


def _python_step(model: WorldModel, commands: dict, monkeypatch: pytest.MonkeyPatch) -> dict:
    start = dict(model.poses)
    with monkeypatch.context() as m:
        m.setattr(world_model.kernels, "COMPILED", False)
        model.step(commands)
    after, model.poses = model.poses, start
    return after


@pytest.mark.parametrize("n", [COMPILED_MIN_N, 12])
def test_world_step_compiled_is_the_python(n: int, monkeypatch) -> None:
    rng = np.random.default_rng(n)
    model = _model(n, rng, spread=5.0)
    commands = {i: _random_pose_and_command(rng)[1] for i in model.ids[1:]}  # the first drone hovers
    expected = _python_step(model, commands, monkeypatch)
    assert model._step_compiled(commands)  # the kernel (compiled, or as Python with SWARM_NO_JIT)
    assert repr(model.poses) == repr(expected)
    commands[model.ids[-1]] = (math.nan, 0.0, 0.0)  # not finite: the kernel declines, that drone stays
    expected = _python_step(model, commands, monkeypatch)
    start = dict(model.poses)
    assert not model._step_compiled(commands) and model.poses == start
    model.step(commands)
    assert repr(model.poses) == repr(expected) and model.poses[model.ids[-1]] == start[model.ids[-1]]


def test_density_is_kept_for_a_frozen_spec_only() -> None:
    spec = DensityConfig(kind="gaussian", mean=(1.0, -0.0), sigma=0.5)
    first = coverage._density_of(spec)
    assert first == coverage.Density.of(spec) and coverage._density_of(spec) is first
    assert math.copysign(1.0, first.mean[1]) == -1.0  # kept by identity: -0.0 stays -0.0
    other = DensityConfig(kind="gaussian", mean=(1.0, 0.0), sigma=0.5)  # == spec, another object
    assert math.copysign(1.0, coverage._density_of(other).mean[1]) == 1.0
    mapping = {"kind": "gaussian", "mean": [1.0, 2.0], "sigma": 0.5}
    assert coverage._density_of(mapping) == coverage.Density.of(mapping)
    mapping["sigma"] = 2.0  # a mapping can change: never kept
    assert coverage._density_of(mapping).sigma == 2.0
    with pytest.raises(Exception, match="sigma"):
        coverage._density_of({"kind": "gaussian", "mean": [0, 0], "sigma": -1.0})


def _round_trip_same(msg, lossless, encode, decode) -> None:
    """lossless(msg) is msg only where the real round trip gives msg back, types included."""
    same = lossless(msg)
    try:
        back = decode(encode(msg))
    except Exception:
        assert same is None
        return
    if same is not None:
        assert same is msg and repr(back) == repr(msg)


QP = QpReport("optimal", 12.5, (1, 2), ((1, 0.5, 0.25, 1.0), (2, 0.1, 0.2, 0.3)), (3,))


@pytest.mark.parametrize(
    "h",
    [
        (),
        ((1, 0.5, 0.25, 1.0, 2.0), (2, 0.1, 0.2, 0.3, 0.4)),  # the range row: width 5
        ((1, 0.5, 0.25, 1.0), (2, 0.1, 0.2, 0.3, 0.4)),  # mixed widths
        ((1, 0.5, 0.25),),  # width 3: not an h
        ((1, 0.5, 0.25, 1.0, math.inf),),
        ((True, 0.5, 0.25, 1.0),),
        ((1, 0.5, 0.25, 1),),
        ([1, 0.5, 0.25, 1.0],),
        ((-1, 0.5, 0.25, 1.0),),
    ],
)
def test_lossless_cmd_h_widths_are_the_round_trip(h) -> None:
    cmd = Command(4, 0.08, (0.1, 0.0, -0.0), (0.2, 0.0, 0.0), dataclasses.replace(QP, h=h))
    _round_trip_same(cmd, messages.lossless_cmd, messages.encode_cmd, messages.decode_cmd)
    if h == () or len(h[0]) == 5 and all(type(v) is float and math.isfinite(v) for v in h[0][1:]):
        assert messages.lossless_cmd(cmd) is cmd


@pytest.mark.parametrize(
    "edges",
    [
        (),
        ((1, 2), (2, 1)),
        tuple((i, j) for i in range(12) for j in range(12) if i != j),
        ((1, 2, 3),),
        ((1, True),),
        ((1, -2),),
        ((1, 2.0),),
        ([1, 2],),
        ((1, 2**63),),
    ],
)
def test_lossless_world_state_edges_are_the_round_trip(edges) -> None:
    state = WorldState(3, 0.06, ((1, 0.0, 1.0, -0.0), (2, 1.0, 1.0, 3.0)), edges, {"hover": [1]})
    _round_trip_same(
        state, messages.lossless_world_state, messages.encode_world_state, messages.decode_world_state
    )
    if all(
        type(e) is tuple and len(e) == 2 and all(type(v) is int and 0 <= v < 2**62 for v in e) for e in edges
    ):
        assert messages.lossless_world_state(state) is state
