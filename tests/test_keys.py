"""The Zenoh key layout: every key as DESIGN.md's table spells it, parse round trips, message kinds."""

from __future__ import annotations

import pytest

from swarm_runtime.wire import keys

RUNS = ["r1", "paper-coverage-20240101T120000", "A_b-9", "x"]
IDS = [0, 1, 7, 12, 1234567]


@pytest.mark.parametrize("run", RUNS)
def test_run_level_keys_match_design_table(run):
    assert keys.run_root(run) == f"swarm/{run}"
    assert keys.run_all(run) == f"swarm/{run}/**"
    assert keys.config(run) == f"swarm/{run}/config"
    assert keys.config_any() == "swarm/*/config"
    assert keys.world_state(run) == f"swarm/{run}/world/state"
    assert keys.world_alive(run) == f"swarm/{run}/world/alive"
    assert keys.recorder_alive(run) == f"swarm/{run}/recorder/alive"
    assert keys.detections_all(run) == f"swarm/{run}/drone/*/detections"
    assert keys.cmd_all(run) == f"swarm/{run}/drone/*/cmd"
    assert keys.drone_alive_all(run) == f"swarm/{run}/drone/*/alive"


@pytest.mark.parametrize("run", RUNS)
def test_the_initial_state_is_queried_not_published(run):
    """``world/initial`` is a queryable's key (tick 0's state for late joiners), no sample's: ``parse``,
    which names the keys samples come on (and recordings hold), does not know it."""
    assert keys.world_initial(run) == f"swarm/{run}/world/initial"
    with pytest.raises(ValueError):
        keys.parse(keys.world_initial(run))
    assert keys.message_kind(keys.world_initial(run)) is None


@pytest.mark.parametrize("run", RUNS)
@pytest.mark.parametrize("drone_id", IDS)
def test_drone_keys_match_design_table(run, drone_id):
    assert keys.drone_root(run, drone_id) == f"swarm/{run}/drone/{drone_id}"
    assert keys.detections(run, drone_id) == f"swarm/{run}/drone/{drone_id}/detections"
    assert keys.cmd(run, drone_id) == f"swarm/{run}/drone/{drone_id}/cmd"
    assert keys.drone_alive(run, drone_id) == f"swarm/{run}/drone/{drone_id}/alive"


def test_drone_id_is_spelled_as_an_integer():
    import numpy as np

    assert keys.cmd("r", np.int64(3)) == "swarm/r/drone/3/cmd"
    assert keys.detections("r", True + 1) == "swarm/r/drone/2/detections"


@pytest.mark.parametrize("run", RUNS)
def test_parse_round_trips_every_concrete_key(run):
    assert keys.parse(keys.config(run)) == (run, "config", None)
    assert keys.parse(keys.world_state(run)) == (run, "world/state", None)
    assert keys.parse(keys.world_alive(run)) == (run, "world/alive", None)
    assert keys.parse(keys.recorder_alive(run)) == (run, "recorder/alive", None)
    for leaf in ("events", "poses", "ctl"):
        key = getattr(keys, f"world_{leaf}")(run)
        assert key == f"swarm/{run}/world/{leaf}"
        assert keys.parse(key) == (run, f"world/{leaf}", None)
        assert keys.message_kind(key) == f"world_{leaf}"
    for drone_id in IDS:
        assert keys.parse(keys.detections(run, drone_id)) == (run, "detections", drone_id)
        assert keys.parse(keys.cmd(run, drone_id)) == (run, "cmd", drone_id)
        assert keys.parse(keys.drone_alive(run, drone_id)) == (run, "drone/alive", drone_id)


def test_parse_returns_int_ids():
    _, _, drone_id = keys.parse("swarm/r/drone/42/cmd")
    assert type(drone_id) is int and drone_id == 42


BAD_KEYS = [
    "",
    "swarm",
    "swarm/",
    "swarm/r",
    "swarm/r/",
    "swarm//config",
    "other/r/config",
    "Swarm/r/config",
    "/swarm/r/config",
    "swarm/r/config/",
    "swarm/r/config/extra",
    "swarm/r/configs",
    "swarm/r/world",
    "swarm/r/world/states",
    "swarm/r/world/state/x",
    "swarm/r/recorder",
    "swarm/r/recorder/state",
    "swarm/r/drone",
    "swarm/r/drone/1",
    "swarm/r/drone//cmd",
    "swarm/r/drone/x/cmd",
    "swarm/r/drone/1.5/cmd",
    "swarm/r/drone/1e3/cmd",
    "swarm/r/drone/+1/cmd",
    "swarm/r/drone/ 1/cmd",
    "swarm/r/drone/1/command",
    "swarm/r/drone/1/cmd/x",
    "swarm/r/drone/1/detections/",
    "swarm/r/drone/*/cmd",
    "swarm/r/drone/**",
    "swarm/r/**",
    "swarm/r/a/b/config",
]


@pytest.mark.parametrize("key", BAD_KEYS)
def test_bad_keys_raise_value_error(key):
    with pytest.raises(ValueError):
        keys.parse(key)
    assert keys.message_kind(key) is None


@pytest.mark.parametrize(
    "key", ["swarm/*/config", "swarm/**/world/state", "swarm/a b/config", "swarm/r$/drone/1/cmd"]
)
def test_parse_rejects_run_segments_that_are_not_run_ids(key):
    with pytest.raises(ValueError):
        keys.parse(key)


@pytest.mark.parametrize("key", ["swarm/r/drone/-1/cmd", "swarm/r/drone/\u0661/cmd", "swarm/r/drone/007/cmd"])
def test_parse_rejects_non_canonical_drone_ids(key):
    with pytest.raises(ValueError):
        keys.parse(key)


def test_parse_rejects_non_strings():
    with pytest.raises(ValueError):
        keys.parse(None)  # type: ignore[arg-type]


@pytest.mark.parametrize("run", RUNS)
def test_message_kind(run):
    assert keys.message_kind(keys.config(run)) == "config"
    assert keys.message_kind(keys.world_state(run)) == "world_state"
    assert keys.message_kind(keys.detections(run, 3)) == "detections"
    assert keys.message_kind(keys.cmd(run, 3)) == "cmd"
    for liveliness in (keys.world_alive(run), keys.recorder_alive(run), keys.drone_alive(run, 3)):
        assert keys.message_kind(liveliness) is None


def test_message_kinds_are_the_schema_kinds():
    from swarm_runtime.wire import messages

    kinds = {
        keys.message_kind(k)
        for k in (keys.config("r"), keys.world_state("r"), keys.detections("r", 0), keys.cmd("r", 0))
        + (keys.world_events("r"), keys.world_poses("r"), keys.world_ctl("r"), keys.world_vehicles("r"))
    }
    assert kinds == set(messages.SCHEMAS) == set(messages.DECODERS)


@pytest.mark.parametrize("run", RUNS)
def test_check_run_id_accepts_valid(run):
    assert keys.check_run_id(run) == run


@pytest.mark.parametrize("run", ["", "a/b", "*", "**", "a b", "a$", "é", "a.b", "\nr"])
def test_check_run_id_rejects_invalid(run):
    with pytest.raises(ValueError):
        keys.check_run_id(run)


@pytest.mark.parametrize("which", ["check_run_id", "parse", "message_kind"])
def test_trailing_newline_is_rejected(which):
    if which == "check_run_id":
        with pytest.raises(ValueError):
            keys.check_run_id("r\n")
    elif which == "parse":
        with pytest.raises(ValueError):
            keys.parse("swarm/r/config\n")
    else:
        assert keys.message_kind("swarm/r/drone/1/cmd\n") is None


@pytest.mark.parametrize("run", RUNS)
def test_drone_of(run):
    assert keys.drone_of(keys.detections(run, 3)) == 3
    assert keys.drone_of(keys.cmd(run, 12)) == 12
    assert keys.drone_of(keys.drone_alive(run, 0)) == 0
    for other in (keys.config(run), keys.world_state(run), keys.world_alive(run), keys.recorder_alive(run)):
        assert keys.drone_of(other) is None
    assert keys.drone_of("not/a/swarm/key") is None
    assert keys.drone_of(f"swarm/{run}/drone/03/cmd") is None  # not canonical: not a key of the layout
