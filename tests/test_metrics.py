"""Run metrics from a recording (swarm_runtime.bag.metrics): guarded pairs, relaxed ticks and slacks, written
to a real MCAP file and read back."""

from __future__ import annotations

import json
from pathlib import Path

import msgpack

from swarm_runtime.bag.metrics import compute, summary_rows
from swarm_runtime.bag.recording import Recording, RecordingWriter
from swarm_runtime.scenario import scenario_from_map
from swarm_runtime.wire import keys, messages
from swarm_runtime.wire.messages import Command, QpReport, WorldState

RUN = "metrics-unit"
BASE_NS = 1_700_000_000_000_000_000


def _scenario():
    return scenario_from_map(
        {
            "name": "metrics-unit",
            "duration": 0.1,
            "world": {"proximity_range": 1.0},
            "drones": [
                {"id": 0, "pose": [1.0, 1.0, 0.0]},
                {"id": 1, "pose": [3.0, 1.0, 3.14159]},
                {"id": 2, "pose": [1.0, 3.0, 0.0]},
            ],
        }
    )


# Ticks 0-4. Drone 0 sees 1 at tick 0 (the only initial edge). Drones 0 and 2 never see each other but
# their proximity sensors put each in the other's QP from tick 2 on; at tick 3 they are 0.4 m apart
# (< D = 0.5 m): a guarded close approach. Drones 1 and 2 come 0.45 m apart at tick 4 unguarded.
POSES = {
    0: [(0, 1.0, 1.0, 0.0), (1, 3.0, 1.0, 3.1), (2, 1.0, 3.0, 0.0)],
    1: [(0, 1.0, 1.0, 0.0), (1, 3.0, 1.0, 3.1), (2, 1.0, 2.0, 0.0)],
    2: [(0, 1.0, 1.0, 0.0), (1, 3.0, 1.0, 3.1), (2, 1.0, 1.6, 0.0)],
    3: [(0, 1.0, 1.0, 0.0), (1, 3.0, 1.0, 3.1), (2, 1.0, 1.4, 0.0)],
    4: [(0, 1.0, 1.0, 0.0), (1, 3.0, 1.0, 3.1), (2, 3.0, 1.45, 0.0)],
}


def _cmd(tick: int, drone: int, *, new_fields: bool = True) -> bytes:
    proximity = ()
    if tick in (2, 3) and drone in (0, 2):
        proximity = (2 - drone,)
    relaxed = tick == 3 and drone == 0
    qp = QpReport(
        "relaxed" if relaxed else "optimal",
        40.0 + tick,
        (1,) if drone == 0 else (),
        ((1, 1.0, 1.0, 3.0),) if drone == 0 else (),
        proximity,
        0.25 if relaxed else 0.0,
        0.02 if relaxed else 0.0,
    )
    body = messages.cmd_to_map(Command(tick, 0.02 * tick, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), qp))
    if not new_fields:  # as written before the proximity sensor
        del body["qp"]["proximity"], body["qp"]["slack"]
    return msgpack.packb(body, use_bin_type=True)


def _record(path: Path, *, new_fields: bool = True) -> Path:
    with RecordingWriter(path, scenario_toml=_scenario().to_toml()) as w:
        for tick, poses in POSES.items():
            t = BASE_NS + 20_000_000 * tick
            edges = ((0, 1),) if tick == 0 else ()
            state = WorldState(tick, 0.02 * tick, tuple(poses), edges)
            w.write(keys.world_state(RUN), messages.encode_world_state(state), log_time_ns=t)
            for d in (0, 1, 2):
                w.write(keys.cmd(RUN, d), _cmd(tick, d, new_fields=new_fields), log_time_ns=t + 1000 + d)
    return path


def test_proximity_rows_guard_pairs_and_slacks_are_reported(tmp_path: Path) -> None:
    m = compute(Recording.open(_record(tmp_path / "run.mcap")))
    assert m.initial_edges == [(0, 1)]
    assert m.guarded_pairs == 2 and m.proximity_guarded_pairs == 1  # (0, 1) by the edge, (0, 2) by rows
    assert m.collisions_guarded == 1 and m.collisions_unguarded == 1
    assert abs(m.min_pair_distance_guarded - 0.4) < 1e-12
    assert abs(m.min_pair_distance_all - 0.4) < 1e-12
    assert m.ticks_relaxed == 1 and m.qp_status == {"optimal": 14, "relaxed": 1}
    assert m.max_slack_fov == 0.25 and m.max_slack_distance == 0.02
    out = json.loads(json.dumps(m.to_dict()))
    for name in ("ticks_relaxed", "max_slack_distance", "max_slack_fov", "guarded_pairs"):
        assert name in out
    rows = dict(summary_rows(m))
    assert rows["ticks relaxed"].startswith("1 of 5")
    assert rows["max distance slack"] == "0.02" and rows["max FOV slack"] == "0.25"
    assert rows["guarded pairs"].startswith("2") and "1 by proximity" in rows["guarded pairs"]
    assert rows["collisions (< D)"] == "1 guarded pairs, 1 unguarded pairs"


def test_a_recording_without_the_new_fields_has_no_proximity_guards(tmp_path: Path) -> None:
    m = compute(Recording.open(_record(tmp_path / "old.mcap", new_fields=False)))
    assert m.decode_errors == 0
    assert m.guarded_pairs == 1 and m.proximity_guarded_pairs == 0
    assert m.collisions_guarded == 0 and m.collisions_unguarded == 2  # (0, 2) is unguarded now
    assert m.ticks_relaxed == 1 and m.max_slack_fov == 0.0 and m.max_slack_distance == 0.0
