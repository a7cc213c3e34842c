"""The lockstep's transport: Zenoh's low-latency links (when a run uses them, that they carry the run, that
the default link is kept otherwise), the world's cached command keys, and the sample timestamps read from
NTP64. Over real Zenoh on loopback; every wait bounded; every session closed in a ``with`` block."""

from __future__ import annotations

import json
import logging
import threading
import time
from pathlib import Path
from types import SimpleNamespace

import pytest
import zenoh

from swarm_runtime.bag.recorder import sample_publish_time_ns
from swarm_runtime.orchestrator import launch
from swarm_runtime.process import RejectLog
from swarm_runtime.scenario import load_scenario
from swarm_runtime.wire import keys, messages, transport
from swarm_runtime.wire.messages import Command, QpReport, WorldState
from world_server.intake import CommandIntake, RunStats

pytestmark = pytest.mark.timeout(60)

WAIT = 5.0


def _lowlatency_of(config: zenoh.Config) -> bool:
    return bool(json.loads(config.get_json("transport/unicast/lowlatency")))


def test_lowlatency_only_for_simulations_of_bounded_size() -> None:
    assert transport.lowlatency_fits(3)
    assert transport.lowlatency_fits(transport.LOWLATENCY_MAX_DRONES)
    assert not transport.lowlatency_fits(transport.LOWLATENCY_MAX_DRONES + 1)
    assert not transport.lowlatency_fits(3, hardware=True)
    assert not transport.lowlatency_fits(0)


def test_the_largest_world_state_fits_the_unfragmented_link() -> None:
    """At the largest N that uses the low-latency link, a world/state with every drone seeing every other
    (the edges grow as N^2) stays far below the 40 KB measured to pass unfragmented."""
    n = transport.LOWLATENCY_MAX_DRONES
    poses = tuple((i, 1234.5678901234, -2345.678901234, 3.14159265358979) for i in range(n))
    edges = tuple((i, j) for i in range(n) for j in range(n) if i != j)
    extra = {"hover": list(range(n)), "rejected": 10**9, "wait_us": 123456.789, "stalled": True}
    payload = messages.encode_world_state(WorldState(10**7, 1e5, poses, edges, extra))
    assert len(payload) < 20_000


def test_configs_ask_for_lowlatency_only_when_told(monkeypatch: pytest.MonkeyPatch) -> None:
    ep = "tcp/127.0.0.1:7447"
    assert not _lowlatency_of(transport.router_config(ep))
    router = transport.router_config(ep, lowlatency=True)
    assert _lowlatency_of(router)
    assert not json.loads(router.get_json("transport/unicast/qos/enabled"))
    monkeypatch.delenv(transport.LOWLATENCY_ENV, raising=False)
    assert not _lowlatency_of(transport.client_config(ep))
    monkeypatch.setenv(transport.LOWLATENCY_ENV, "1")
    assert _lowlatency_of(transport.client_config(ep))
    assert not _lowlatency_of(transport.client_config(ep, lowlatency=False))


def _roundtrip(router_ll: bool, client_ll: bool, size: int) -> list[int]:
    """Sizes a router's subscriber got from a client's put of ``size`` bytes then of 1 byte."""
    endpoint = transport.free_tcp_endpoint()
    got: list[int] = []
    done = threading.Event()

    def on(sample: zenoh.Sample) -> None:
        got.append(len(sample.payload.to_bytes()))
        if got[-1] == 1:
            done.set()

    with transport.open_session(transport.router_config(endpoint, lowlatency=router_ll), what="r") as r:
        sub = r.declare_subscriber("t/x", on)
        config = transport.client_config(endpoint, lowlatency=client_ll)
        with transport.open_session(config, what="c") as c:
            pub = transport.block_publisher(c, "t/x")
            deadline = time.monotonic() + WAIT
            while not pub.matching_status.matching and time.monotonic() < deadline:
                time.sleep(0.01)
            pub.put(bytes(size))
            pub.put(b"!")
            done.wait(WAIT)
            pub.undeclare()
        sub.undeclare()
    return got


def test_a_lowlatency_link_carries_a_runs_messages() -> None:
    assert _roundtrip(True, True, 13_000) == [13_000, 1]


@pytest.mark.parametrize(("router_ll", "client_ll"), [(True, False), (False, True)])
def test_without_both_ends_the_link_is_the_default_one(router_ll: bool, client_ll: bool) -> None:
    """A client that does not offer low latency (``swarm agent`` by hand), or a router that does not ask
    for it (a flight), gets the default link: one that fragments a 100 KB message."""
    assert _roundtrip(router_ll, client_ll, 100_000) == [100_000, 1]


def test_run_files_pass_the_offer_to_simulated_runs_only(tmp_path: Path) -> None:
    scenario = load_scenario("paper-coverage")
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    sim = launch.prepare(scenario, "r1", tmp_path / "a")
    assert sim.lowlatency
    assert all(spec.env.get(transport.LOWLATENCY_ENV) == "1" for spec in launch.agents(sim, [0, 1, 2], 1))
    assert launch.recorder(sim, tmp_path / "x.mcap").env.get(transport.LOWLATENCY_ENV) == "1"
    flight = launch.prepare(scenario, "r2", tmp_path / "b", hardware=True)
    assert not flight.lowlatency
    assert all(transport.LOWLATENCY_ENV not in spec.env for spec in launch.agents(flight, [0, 1, 2], 1))


def test_sample_publish_time_is_the_routers_stamp_in_ns() -> None:
    endpoint = transport.free_tcp_endpoint()
    with transport.open_session(transport.router_config(endpoint), what="r") as r:
        sub = r.declare_subscriber("t/y", zenoh.handlers.FifoChannel(8))
        before = time.time_ns()
        r.put("t/y", b"a")
        sample = sub.handler.recv()
        after = time.time_ns()
        stamp = sample_publish_time_ns(sample)
        sub.undeclare()
    assert isinstance(stamp, int)
    assert before - 1_000_000 <= stamp <= after + 1_000_000
    assert sample_publish_time_ns(SimpleNamespace(timestamp=None)) is None


def _cmd_sample(key: str, payload: bytes) -> SimpleNamespace:
    return SimpleNamespace(key_expr=key, payload=SimpleNamespace(to_bytes=lambda: payload), timestamp=None)


def test_cached_command_keys_still_refuse_what_is_not_a_drones_command() -> None:
    scenario = load_scenario("paper-coverage")
    ids = list(scenario.drone_ids)
    stats = RunStats(late_ticks=dict.fromkeys(ids, 0), agent_timeouts=dict.fromkeys(ids, 0))
    recorded: list[str] = []
    rejects = RejectLog(logging.getLogger("test"))
    intake = CommandIntake(
        scenario, ids, keys.world_wake("r1"), stats, rejects, lambda k, p, t=None: recorded.append(k)
    )
    intake.tick_sent.append(time.monotonic())
    good = messages.encode_cmd(Command(0, 0.0, (0.1, 0.0, 0.0), (0.1, 0.0, 0.0), QpReport("optimal", 1.0)))
    for _ in range(2):  # the second time through the cache
        assert intake.handle(_cmd_sample(keys.cmd("r1", ids[0]), good)) == ids[0]
    assert intake.handle(_cmd_sample(keys.cmd("r1", 99), good)) is None  # no drone 99 in this run
    assert intake.handle(_cmd_sample(keys.detections("r1", ids[1]), good)) is None  # not a cmd key
    assert intake.handle(_cmd_sample(keys.cmd("r1", ids[1]), b"\xc1garbage")) is None  # malformed
    assert intake.handle(_cmd_sample(keys.cmd("r1", 99), good)) is None  # still refused
    assert rejects.total == 4
    assert intake.latest[ids[0]].tick == 0 and intake.latest[ids[1]].tick == -1
    assert len(recorded) == 6  # every sample is recorded, refused or not
    assert set(intake._cmd_keys) <= {keys.cmd("r1", i) for i in ids}


def test_the_fast_message_path_writes_the_bytes_of_mcaps_add_message(tmp_path: Path) -> None:
    """The world's recorder appends each message in one pack (:class:`_MessageAppender`); the file must be
    byte for byte what mcap's own ``add_message`` writes, across chunk boundaries and flushes, with times
    out of order and a channel's first message after others'."""
    import random

    from swarm_runtime.bag.recording import Recording, RecordingWriter

    rng = random.Random(7)
    samples = []
    for k in range(3000):
        key = rng.choice([keys.detections("r1", 0), keys.cmd("r1", 1), keys.world_state("r1"), "swarm/r1/x"])
        t = 1_700_000_000_000_000_000 + k * 1000 + rng.randint(-5000, 5000)
        pub = None if rng.random() < 0.3 else t - rng.randint(0, 10**6)
        samples.append((key, rng.randbytes(rng.randint(0, 600)), t, pub))
    paths = []
    for fast in (True, False):
        path = tmp_path / f"{fast}.mcap"
        w = RecordingWriter(path, chunk_size=8192, flush_every=700, library="test")
        assert (w._append is not None) is True  # this mcap has the parts the fast path needs
        if not fast:
            w._append = None
        for i, (key, payload, t, pub) in enumerate(samples):
            w.write(key, payload, log_time_ns=t, publish_time_ns=pub)
            if i == 1234:
                w.flush()
        w.close()
        paths.append(path)
    assert paths[0].read_bytes() == paths[1].read_bytes()
    rec = Recording.open(paths[0])
    assert sum(1 for _ in rec.messages()) == len(samples)
