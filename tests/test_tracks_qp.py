"""Tracks and the estimated model in the QP and the agent: FovCbf.solve_robust against an independent
reference, the paper bit for bit at r = 0, the controller in a closed loop, qp.inputs on the wire, the
scenario fields, and ``swarm verify`` on a tracked recording."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from swarm_runtime.control.cbf import CbfParams, FovCbf
from swarm_runtime.control.robust_rows import NeighborInput
from swarm_runtime.control.types import Detections
from swarm_runtime.errors import DecodeError, ParameterError, ScenarioError
from swarm_runtime.scenario import load_scenario, scenario_from_map
from swarm_runtime.wire import messages

sys.path.insert(0, str(Path(__file__).resolve().parent))
import cbf_reference as ref  # noqa: E402
import tracks_reference as tref  # noqa: E402
from helpers import CLI, clean_env, record_run  # noqa: E402


def _random_case(rng, n: int, p: CbfParams, radii: bool, estimates: bool):
    inputs = []
    for j in rng.permutation(30)[:n]:
        b = math.radians(rng.uniform(-60, 60))
        d = rng.uniform(0.45, 4.0)
        r = float(rng.uniform(0, 0.3)) if radii and rng.random() < 0.7 else 0.0
        if estimates and rng.random() < 0.8:
            v = rng.normal(size=2) * 0.04
            e = float(rng.uniform(0.005, p.v_max))
            inputs.append(
                NeighborInput(int(j), d * math.cos(b), d * math.sin(b), r, float(v[0]), float(v[1]), e)
            )
        else:
            inputs.append(NeighborInput(int(j), d * math.cos(b), d * math.sin(b), r))
    prox = []
    for j in range(40, 40 + int(rng.integers(0, 3))):
        a = rng.uniform(-math.pi, math.pi)
        d = rng.uniform(0.45, 1.0)
        prox.append((j, d * math.cos(a), d * math.sin(a), float(rng.uniform(0, 0.05)) if radii else 0.0))
    scale = rng.choice([0.3, 1.0, 5.0])
    u_des = (*(rng.normal(size=2) * p.v_max * scale), float(rng.normal() * p.omega_max * scale))
    return inputs, prox, u_des


@pytest.mark.parametrize("range_row", [False, True])
@pytest.mark.parametrize("relaxation", ["safety-first", "uniform", "fewest-edges"])
def test_zero_radius_worst_case_inputs_are_the_paper(relaxation, range_row):
    """solve_robust on exact detections with the worst case is solve(): the same rows (bit for bit, plus
    the omega interval's second end held 1 m/s looser, never active), so the same status, report and
    slacks, and u to round-off, along a warm-started sequence."""
    rng = np.random.default_rng(0)
    p = CbfParams(relaxation=relaxation, range_row=range_row, detection_range=4.0)
    a, b = FovCbf(p), FovCbf(p, robust=True)
    for _ in range(200):
        inputs, prox, u_des = _random_case(rng, int(rng.integers(0, 7)), p, False, False)
        plain = a.solve([(n.id, n.x, n.y) for n in inputs], u_des, [q[:3] for q in prox])
        robust = b.solve_robust(inputs, u_des, prox)
        assert robust.u == pytest.approx(plain.u, abs=1e-12)
        assert (robust.status, robust.used, robust.h, robust.proximity) == (
            plain.status,
            plain.used,
            plain.h,
            plain.proximity,
        )
        assert (robust.slack_fov, robust.slack_distance) == pytest.approx(
            (plain.slack_fov, plain.slack_distance), abs=1e-12
        )
        assert robust.inputs == tuple(
            (j, *next((n.x, n.y) for n in inputs if n.id == j), 0.0, 0.0, 0.0, p.v_max) for j in robust.used
        )


@pytest.mark.parametrize("range_row", [False, True])
@pytest.mark.parametrize("relaxation", ["safety-first", "uniform"])
def test_robust_and_estimated_qp_match_the_independent_reference(relaxation, range_row):
    rng = np.random.default_rng(1)
    p = CbfParams(relaxation=relaxation, range_row=range_row, detection_range=4.0, gamma_r=1.5)
    range_kw = {"range_row": True, "R": 4.0, "gamma_r": 1.5} if range_row else {}
    rp = ref.ref_params(p)
    cbf = FovCbf(p, robust=True)
    statuses = {"optimal": 0, "relaxed": 0}
    for _ in range(100):
        inputs, prox, u_des = _random_case(rng, int(rng.integers(1, 7)), p, True, True)
        res = cbf.solve_robust(inputs, u_des, prox)
        assert res.found
        # Rebuilt from what the result reports: the used inputs and the proximity drones that entered.
        used_prox = [(x, y, r) for j in res.proximity for (jj, x, y, r) in prox if jj == j]
        u, status, df, dd = tref.solve(res.inputs, used_prox, u_des, rp, relaxation, **range_kw)
        assert status == res.status
        assert u is not None
        assert np.allclose(res.u, u, atol=2e-6), (res.u, u)
        if status == "relaxed":
            assert res.slack_fov == pytest.approx(df, abs=1e-6) and res.slack_distance == pytest.approx(
                dd, abs=1e-6
            )
        statuses[status] += 1

        # The used neighbours are those of lowest margin over their disc.
        def margin(n):
            m = ref.margin(n.x, n.y, rp)
            if range_row:
                m = min(m, (16.0 - n.x**2 - n.y**2) / (2 * math.hypot(n.x, n.y)))
            return m - n.r

        margins = sorted((margin(n), n.id) for n in inputs)
        assert list(res.used) == [j for _, j in margins[: p.max_neighbors]]
    assert statuses["optimal"] > 10 and statuses["relaxed"] > 10


def test_a_bad_input_holds():
    with pytest.raises(ParameterError, match="robust=True"):
        FovCbf(CbfParams()).solve_robust([], (0.0, 0.0, 0.0))
    cbf = FovCbf(CbfParams(), robust=True)
    res = cbf.solve_robust([NeighborInput(1, 1.0, 0.0, -0.1)], (0.1, 0.0, 0.0))
    assert res.status == "hold" and res.u == (0.0, 0.0, 0.0)
    res = cbf.solve_robust([NeighborInput(1, 1.0, float("nan"))], (0.1, 0.0, 0.0))
    assert res.status == "hold"


# ------------------------------------------------------------------------------------ scenario and wire

TRACKED = {
    "tracking": {"enabled": True, "timeout": 1.0, "epsilon0": 0.01, "epsilon1": 0.01},
}


def _scenario(extra: dict, duration: float = 6.0, model: str | None = None):
    base = load_scenario("paper-coverage").to_map()
    base["duration"] = duration
    base["world"]["proximity_range"] = 1.0
    base["cbf"]["relaxation"] = "safety-first"
    if model is not None:
        base["cbf"]["neighbor_model"] = model
    base.update(extra)
    return scenario_from_map(base)


def test_scenario_fields_validate_and_round_trip():
    s = _scenario(TRACKED, model="estimated")
    assert s.tracking.enabled and s.tracking.epsilon1 == 0.01 and s.cbf.neighbor_model == "estimated"
    assert scenario_from_map(s.to_map()) == s
    # Off: the map (and so the recorded TOML) is what it was, no tracking table, no neighbor_model.
    off = _scenario({})
    assert "tracking" not in off.to_map() and "neighbor_model" not in off.to_map()["cbf"]
    assert "tracking" not in off.to_toml() and "neighbor_model" not in off.to_toml()
    for table, field, value in (
        ("tracking", "timeout", -1.0),
        ("tracking", "epsilon1", 1.5),
        ("tracking", "enabled", "yes"),
        ("tracking", "velocity_window", 0.0),
        ("tracking", "bogus", 1),
    ):
        with pytest.raises(ScenarioError) as info:
            _scenario({table: {field: value}})
        assert info.value.field == f"{table}.{field}"
    with pytest.raises(ScenarioError) as info:
        _scenario({}, model="psychic")
    assert info.value.field == "cbf.neighbor_model"


def test_qp_inputs_round_trip_and_are_absent_when_off():
    from swarm_runtime.sweep.engine import run_lockstep

    run = run_lockstep(_scenario(TRACKED, 2.0, "estimated"))
    seen_radius = False
    for cmds in run.cmds.values():
        for _, cmd in cmds:
            assert cmd.qp.inputs is not None and len(cmd.qp.inputs) == len(cmd.qp.used)
            assert [row[0] for row in cmd.qp.inputs] == list(cmd.qp.used)
            seen_radius |= any(row[3] > 0 for row in cmd.qp.inputs)
            again = messages.decode_cmd(messages.encode_cmd(cmd))
            assert again == cmd
    assert seen_radius
    off = run_lockstep(_scenario({}, 1.0))
    _, cmd = off.cmds[0][0]
    assert cmd.qp.inputs is None and "inputs" not in messages.cmd_to_map(cmd)["qp"]
    # The cmd's JSON Schema describes qp.inputs (and rejects a negative radius, as the decoder does).
    from test_messages import satisfies

    _, tracked_cmd = next(c for c in run.cmds[0] if c[1].qp.inputs)
    assert satisfies(messages.SCHEMAS["cmd"], messages.cmd_to_map(tracked_cmd)) == []
    # A malformed entry is a decode error naming the field.
    bad = messages.cmd_to_map(cmd)
    bad["qp"]["inputs"] = [[1, 0.0, 0.0, -1.0, 0.0, 0.0, 0.1]]
    with pytest.raises(DecodeError, match=r"qp.inputs\[0\]\[3\]"):
        messages.cmd_from_map(bad)
    assert satisfies(messages.SCHEMAS["cmd"], bad) != []


def test_tracks_keep_missed_neighbours_in_the_qp_and_the_swarm_safe():
    """A closed loop (the world model, the agents' controllers) whose camera misses each neighbour on 30 %
    of ticks: a missed neighbour stays among the used ones as a track whose radius grows by v_max dt per
    missed tick, no pair comes closer than D, and without tracks the misses drop the neighbours at once."""
    from world_server.model import WorldModel

    def run(tracking: dict, model: str | None):
        s = _scenario(tracking, 6.0, model)
        world = WorldModel(s)
        ctl = {i: s.drone_controller(i) for i in world.ids}
        rng = np.random.default_rng(3)
        kept_as_track, closest, last_r = 0, math.inf, {}
        for tick in range(s.ticks):
            seen, near = world.all_detections(), world.all_proximity()
            cmds = {}
            for i in world.ids:
                shown = tuple(n for n in seen[i] if rng.random() > 0.3)
                det = Detections(tick, tick * s.dt, world.poses[i], shown, tuple(near[i]))
                cmd = ctl[i].step(det)
                cmds[i] = cmd.u
                shown_ids = {n[0] for n in shown}
                for row in cmd.qp.inputs or ():
                    j, r = row[0], row[3]
                    if j not in shown_ids:
                        kept_as_track += 1
                        assert r >= last_r.get((i, j), 0.0) + s.cbf.v_max * s.dt * 0.999
                    last_r[(i, j)] = r
                if cmd.qp.inputs is None:
                    assert set(cmd.qp.used) <= shown_ids
            world.step(cmds)
            P = np.array([world.poses[i][:2] for i in world.ids])
            d = np.linalg.norm(P[:, None] - P[None], axis=-1) + np.eye(len(P)) * 1e9
            closest = min(closest, float(d.min()))
        return kept_as_track, closest

    tracked, closest = run(TRACKED, "estimated")
    assert tracked > 100 and closest >= 0.5
    tracked, closest = run({}, None)
    assert tracked == 0


@pytest.mark.slow
@pytest.mark.timeout(180)
def test_swarm_verify_and_offline_rebuild_of_a_tracked_recording(tmp_path):
    """`swarm run` of a tracked, estimated scenario; `swarm verify` reproduces every command exactly, and a
    sample of QPs rebuilt from the recorded qp.inputs (and the recorded proximity detections) by the
    independent reference gives the recorded u."""
    from swarm_runtime.bag.recording import Recording
    from swarm_runtime.wire import keys

    s = _scenario(TRACKED, 8.0, "estimated")
    path = tmp_path / "tracked.toml"
    path.write_text(s.to_toml())
    rec_path = record_run(tmp_path, str(path), 8.0, timeout=150)
    proc = subprocess.run(
        [*CLI, "verify", str(rec_path), "--json"],
        env=clean_env(),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    report = json.loads(proc.stdout)
    assert report["ok"] and report["compared"] == 3 * 400
    assert max(d["max_du"] for d in report["drones"]) == 0.0

    rp = ref.ref_params(s.cbf)
    eps0, eps1 = s.tracking.epsilon0, s.tracking.epsilon1
    dets, cmds = {}, {}
    with Recording.open(rec_path) as rec:
        for msg in rec.messages(kinds=["detections", "cmd"]):
            drone = keys.drone_of(msg.topic)
            if msg.kind == "detections":
                d = messages.decode_detections(msg.payload)
                dets[(drone, d.tick)] = d
            else:
                c = messages.decode_cmd(msg.payload)
                cmds[(drone, c.tick)] = c
    rng = np.random.default_rng(7)
    sample = [key for key in sorted(cmds) if cmds[key].qp.used]
    sample = [sample[i] for i in rng.choice(len(sample), size=min(60, len(sample)), replace=False)]
    rebuilt = 0
    for key in sample:
        cmd, det = cmds[key], dets[key]
        near = {j: (x, y) for j, x, y in det.proximity}
        prox = []
        for j in cmd.qp.proximity:
            x, y = near[j]
            prox.append((x, y, (eps0 + eps1 * math.hypot(x, y)) / (1 - eps1)))
        u, status, _, _ = tref.solve(cmd.qp.inputs, prox, cmd.u_des, rp, s.cbf.relaxation)
        assert status == cmd.qp.status and u is not None
        assert np.allclose(cmd.u, u, atol=2e-6), (key, cmd.u, u)
        rebuilt += 1
    assert rebuilt >= 30
