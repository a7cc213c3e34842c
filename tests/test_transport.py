"""Transport: configs, sessions and the router's access control, checked over real Zenoh on loopback.

Every wait is bounded (``try_recv`` polled against a deadline) and every session is closed in a ``with``
block: a session left open with a callback subscriber hangs the interpreter at exit.

A "not delivered" check is always paired with an allowed sample sent after the forbidden one on the same
path (a sentinel): once the sentinel has arrived, plus a short grace, the forbidden one would have too.
"""

from __future__ import annotations

import contextlib
import json
import os
import stat
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
import zenoh

from swarm_runtime.errors import TransportError
from swarm_runtime.wire import keys
from swarm_runtime.wire.credentials import Credentials, RunCredentials
from swarm_runtime.wire.transport import (
    AGENT_RUNTIME_ENV,
    block_publisher,
    client_config,
    free_tcp_endpoint,
    open_session,
    router_config,
)

RUN = "r1"
WAIT = 3.0  # s: bound on anything that should happen
GRACE = 0.3  # s: how long after a sentinel we still watch for a forbidden sample

pytestmark = pytest.mark.timeout(60)


# ----------------------------------------------------------------------------------------------- helpers


def wait_for(pred: Callable[[], bool], timeout: float = WAIT, what: str = "condition") -> None:
    """Poll ``pred`` until true or fail the test after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while not pred():
        if time.monotonic() > deadline:
            pytest.fail(f"timed out after {timeout} s waiting for {what}")
        time.sleep(0.005)


class Inbox:
    """Collects what a channel subscriber (or liveliness subscriber) receives, by polling ``try_recv``."""

    def __init__(self, sub: zenoh.Subscriber) -> None:
        self.sub = sub
        self.closed = False
        self.samples: list[zenoh.Sample] = []

    def poll(self) -> list[zenoh.Sample]:
        while not self.closed:
            try:
                s = self.sub.try_recv()
            except zenoh.ZError:  # "channel is empty and closed": its session is gone
                self.closed = True
                break
            if s is None:
                break
            self.samples.append(s)
        return self.samples

    def got(self) -> list[tuple[str, bytes]]:
        """``(key, payload)`` of every PUT so far."""
        return [
            (str(s.key_expr), s.payload.to_bytes()) for s in self.poll() if s.kind == zenoh.SampleKind.PUT
        ]

    def events(self) -> list[tuple[str, str]]:
        """``(key, kind)`` of every sample so far (liveliness: PUT = appeared, DELETE = gone)."""
        return [(str(s.key_expr), "PUT" if s.kind == zenoh.SampleKind.PUT else "DELETE") for s in self.poll()]

    def wait_payload(self, payload: bytes, timeout: float = WAIT) -> None:
        wait_for(lambda: any(p == payload for _, p in self.got()), timeout, f"payload {payload!r}")

    def settle(self, grace: float = GRACE) -> None:
        """Keep collecting for ``grace`` s."""
        end = time.monotonic() + grace
        while time.monotonic() < end:
            self.poll()
            time.sleep(0.005)


def wait_matching(pub: zenoh.Publisher, what: str) -> None:
    """Wait until ``pub`` knows of a matching subscriber (a client's publisher sends nothing before)."""
    wait_for(lambda: bool(pub.matching_status.matching), what=f"a subscriber matching {what}")


@dataclass
class Net:
    """A router with the ACL of run r1 (drones 1 and 2) and its endpoint."""

    endpoint: str
    creds: RunCredentials
    router: zenoh.Session

    @contextlib.contextmanager
    def client(self, creds: Credentials | None, what: str = "test client") -> Iterator[zenoh.Session]:
        with open_session(client_config(self.endpoint, creds), what=what) as session:
            yield session


@pytest.fixture
def net() -> Iterator[Net]:
    creds = RunCredentials.generate(RUN, [1, 2])
    endpoint = free_tcp_endpoint()
    with open_session(router_config(endpoint, creds), what="router") as router:
        yield Net(endpoint, creds, router)


# -------------------------------------------------------------------------------------------- configs


def test_router_and_client_configs() -> None:
    creds = RunCredentials.generate(RUN, [1])
    rc = router_config(["tcp/127.0.0.1:7447", "tcp/127.0.0.1:7448"], creds)
    assert json.loads(rc.get_json("mode")) == "router"
    assert json.loads(rc.get_json("listen/endpoints")) == ["tcp/127.0.0.1:7447", "tcp/127.0.0.1:7448"]
    assert json.loads(rc.get_json("scouting/multicast/enabled")) is False
    assert json.loads(rc.get_json("access_control/enabled")) is True
    dictionary = Path(json.loads(rc.get_json("transport/auth/usrpwd/dictionary_file")))
    assert stat.S_IMODE(dictionary.stat().st_mode) == 0o600
    lines = dictionary.read_text().splitlines()
    assert f"{creds.drones[1].user}:{creds.drones[1].password}" in lines
    assert len(lines) == len(creds.all())

    open_rc = router_config("tcp/127.0.0.1:7447", timestamping=False)
    assert json.loads(open_rc.get_json("access_control/enabled")) is False
    assert json.loads(open_rc.get_json("transport/auth/usrpwd/dictionary_file")) is None

    cc = client_config("tcp/127.0.0.1:7447", creds.drones[1])
    assert json.loads(cc.get_json("mode")) == "client"
    assert json.loads(cc.get_json("connect/endpoints")) == ["tcp/127.0.0.1:7447"]
    assert json.loads(cc.get_json("transport/auth/usrpwd/user")) == "drone-1-r1"
    assert json.loads(cc.get_json("scouting/multicast/enabled")) is False

    with pytest.raises(TransportError):
        client_config([])


def test_small_helpers() -> None:
    ep = free_tcp_endpoint()
    assert ep.startswith("tcp/127.0.0.1:") and int(ep.rsplit(":", 1)[1]) > 0
    assert set(AGENT_RUNTIME_ENV) == {"ZENOH_RUNTIME"}
    assert "worker_threads: 1" in AGENT_RUNTIME_ENV["ZENOH_RUNTIME"]


def test_unreachable_router_is_a_transport_error() -> None:
    t0 = time.monotonic()
    with pytest.raises(TransportError, match=r"^drone 1: cannot open Zenoh session \(client connecting to"):
        open_session(client_config(free_tcp_endpoint()), what="drone 1")
    assert time.monotonic() - t0 < WAIT


# ------------------------------------------------------------------------------------ access control, live


def test_a_drone_command_reaches_the_world(net: Net) -> None:
    c = net.creds
    local = Inbox(net.router.declare_subscriber(keys.cmd_all(RUN)))
    with net.client(c.world, "world") as world, net.client(c.drones[1], "drone 1") as d1:
        remote = Inbox(world.declare_subscriber(keys.cmd_all(RUN)))
        pub = block_publisher(d1, keys.cmd(RUN, 1))
        assert pub.congestion_control == zenoh.CongestionControl.BLOCK
        wait_matching(pub, "drone 1's cmd")
        pub.put(b"cmd-via-publisher")
        d1.put(keys.cmd(RUN, 1), b"cmd-via-session-put")
        for inbox in (local, remote):
            inbox.wait_payload(b"cmd-via-publisher")
            inbox.wait_payload(b"cmd-via-session-put")
        assert {k for k, _ in remote.got()} == {keys.cmd(RUN, 1)}
        # The router stamps what it routes (timestamping on).
        assert all(s.timestamp is not None for s in remote.samples)


def test_a_a_drone_publisher_needs_the_world_on_cmd_keys(net: Net) -> None:
    """Pitfall pinned: a world subscribed only to ``swarm/<run>/**`` is not announced to a drone, whose
    declared publisher then sends nothing; once the world also subscribes ``swarm/<run>/drone/*/cmd`` it
    does."""
    c = net.creds
    wide = Inbox(net.router.declare_subscriber(keys.run_all(RUN)))
    with net.client(c.drones[1], "drone 1") as d1:
        pub = block_publisher(d1, keys.cmd(RUN, 1))
        end = time.monotonic() + GRACE
        while time.monotonic() < end:
            assert not pub.matching_status.matching
            time.sleep(0.01)
        pub.put(b"unannounced")
        narrow = Inbox(net.router.declare_subscriber(keys.cmd_all(RUN)))
        wait_matching(pub, "drone 1's cmd")
        pub.put(b"announced")
        narrow.wait_payload(b"announced")
        wide.wait_payload(b"announced")  # same publisher, in order: "unannounced" would be here by now
    assert [p for _, p in wide.got()] == [b"announced"]


def test_b_a_forged_command_is_dropped(net: Net) -> None:
    c = net.creds
    world = Inbox(net.router.declare_subscriber(keys.cmd_all(RUN)))
    with net.client(c.drones[1], "drone 1") as d1, net.client(c.drones[2], "drone 2") as d2:
        forger = block_publisher(d2, keys.cmd(RUN, 1))
        own2 = block_publisher(d2, keys.cmd(RUN, 2))
        own1 = block_publisher(d1, keys.cmd(RUN, 1))
        wait_matching(own1, "drone 1's cmd")
        wait_matching(own2, "drone 2's cmd")
        # Denied without an error on the sender's side: both forms raise nothing.
        forger.put(b"forged-by-2-publisher")
        d2.put(keys.cmd(RUN, 1), b"forged-by-2-put")
        own2.put(b"sentinel-2")
        own1.put(b"sentinel-1")
        world.wait_payload(b"sentinel-1")
        world.wait_payload(b"sentinel-2")
        world.settle()
    got = world.got()
    assert (keys.cmd(RUN, 2), b"sentinel-2") in got
    assert all(not p.startswith(b"forged") for _, p in got), got


def test_c_detections_reach_only_their_drone(net: Net) -> None:
    c = net.creds
    with net.client(c.drones[1], "drone 1") as d1, net.client(c.drones[2], "drone 2") as d2:
        d1_own = Inbox(d1.declare_subscriber(keys.detections(RUN, 1)))
        d2_spy = Inbox(d2.declare_subscriber(keys.detections(RUN, 1)))  # accepted locally, no error
        d2_wild = Inbox(d2.declare_subscriber(keys.run_all(RUN)))
        d2_own = Inbox(d2.declare_subscriber(keys.detections(RUN, 2)))
        pub1 = block_publisher(net.router, keys.detections(RUN, 1))
        pub2 = block_publisher(net.router, keys.detections(RUN, 2))
        wait_matching(pub1, "drone 1's detections")
        wait_matching(pub2, "drone 2's detections")
        pub1.put(b"det-1")
        pub2.put(b"det-2")
        net.router.put(keys.world_state(RUN), b"state")
        d1_own.wait_payload(b"det-1")
        d2_own.wait_payload(b"det-2")
        for inbox in (d2_spy, d2_wild):
            inbox.settle()
    assert d1_own.got() == [(keys.detections(RUN, 1), b"det-1")]
    assert d2_own.got() == [(keys.detections(RUN, 2), b"det-2")]
    assert d2_spy.got() == []
    # A subscriber wider than its grant is refused at the router; locally it still sees what its session
    # receives for drone 2's other, allowed, subscriber, and nothing else.
    assert d2_wild.got() == [(keys.detections(RUN, 2), b"det-2")]


def test_d_a_drone_cannot_put_world_state_or_config(net: Net) -> None:
    c = net.creds
    everything = Inbox(net.router.declare_subscriber(keys.run_all(RUN)))
    with net.client(c.drones[2], "drone 2") as d2:
        d2.put(keys.world_state(RUN), b"fake-state")
        d2.put(keys.config(RUN), b"fake-config")
        d2.put(keys.detections(RUN, 2), b"fake-detections")
        d2.put(keys.cmd(RUN, 2), b"sentinel")
        everything.wait_payload(b"sentinel")
        everything.settle()
    assert everything.got() == [(keys.cmd(RUN, 2), b"sentinel")]


@pytest.mark.parametrize("who", ["wrong password", "unknown user", "no credentials"])
def test_e_bad_credentials_are_refused_at_open(net: Net, who: str) -> None:
    creds = {
        "wrong password": Credentials(net.creds.drones[1].user, "not-the-password"),
        "unknown user": Credentials("mallory", "whatever"),
        "no credentials": None,
    }[who]
    t0 = time.monotonic()
    with pytest.raises(TransportError, match="cannot open Zenoh session") as info:
        open_session(client_config(net.endpoint, creds), what=who)
    assert isinstance(info.value.__cause__, zenoh.ZError)
    assert time.monotonic() - t0 < WAIT


def test_e_credentials_must_match_the_router_kind() -> None:
    """An open router takes anonymous clients and refuses credentialed ones (measured on zenoh 1.10)."""
    endpoint = free_tcp_endpoint()
    creds = RunCredentials.generate(RUN, [1])
    with open_session(router_config(endpoint), what="open router") as router:
        inbox = Inbox(router.declare_subscriber(keys.run_all(RUN)))
        with open_session(client_config(endpoint), what="anonymous") as anon:
            anon.put(keys.cmd(RUN, 1), b"anon")
            inbox.wait_payload(b"anon")
        with pytest.raises(TransportError, match="cannot open Zenoh session"):
            open_session(client_config(endpoint, creds.drones[1]), what="drone 1")


def test_f_the_recorder_reads_everything_and_writes_nothing(net: Net) -> None:
    c = net.creds
    world_cmds = Inbox(net.router.declare_subscriber(keys.cmd_all(RUN)))
    world_all = Inbox(net.router.declare_subscriber(keys.run_all(RUN)))
    assert c.monitor is not None
    with (
        net.client(c.recorder, "recorder") as rec,
        net.client(c.monitor, "monitor") as mon,
        net.client(c.drones[1], "drone 1") as d1,
    ):
        recorded = Inbox(rec.declare_subscriber(keys.run_all(RUN)))
        state_pub = block_publisher(net.router, keys.world_state(RUN))
        wait_matching(state_pub, "world state")
        cmd_pub = block_publisher(d1, keys.cmd(RUN, 1))
        wait_matching(cmd_pub, "drone 1's cmd")
        state_pub.put(b"state")
        net.router.put(keys.detections(RUN, 1), b"det-1")
        cmd_pub.put(b"cmd-1")
        for p in (b"state", b"det-1", b"cmd-1"):
            recorded.wait_payload(p)

        # The monitor subscribes only now (so the matching above was the recorder's); repeat until its
        # subscription has reached the router.
        monitored = Inbox(mon.declare_subscriber(keys.world_state(RUN)))

        def monitor_sees_state() -> bool:
            state_pub.put(b"state-again")
            time.sleep(0.02)
            return bool(monitored.got())

        wait_for(monitor_sees_state, what="the monitor to receive the world state")
        # A plain session.put (on a key without a declared publisher) is sent, and the router drops it.
        rec.put(keys.cmd(RUN, 1), b"recorder-forged-cmd")
        rec.put(keys.world_state(RUN), b"recorder-forged-state")
        mon.put(keys.cmd(RUN, 1), b"monitor-forged-cmd")
        # A reader is never told of subscribers, so a declared publisher of its stays silent anyway.
        rec_pub = block_publisher(rec, keys.cmd(RUN, 1))
        rec_pub.put(b"recorder-forged-cmd-publisher")
        cmd_pub.put(b"sentinel")
        world_cmds.wait_payload(b"sentinel")
        world_all.settle()
    assert {k for k, _ in recorded.got()} >= {
        keys.world_state(RUN),
        keys.detections(RUN, 1),
        keys.cmd(RUN, 1),
    }
    assert all(b"forged" not in p for _, p in world_all.got())
    assert all(b"forged" not in p for _, p in world_cmds.got())


def test_g_the_config_queryable_answers_drones(net: Net) -> None:
    c = net.creds

    def answer(query: zenoh.Query) -> None:
        query.reply(keys.config(RUN), b"the-scenario")

    def answer_state(query: zenoh.Query) -> None:
        query.reply(keys.world_state(RUN), b"the-state")

    cfg_q = net.router.declare_queryable(keys.config(RUN), answer, complete=True)
    state_q = net.router.declare_queryable(keys.world_state(RUN), answer_state, complete=True)
    try:
        with net.client(c.drones[1], "drone 1") as d1, net.client(c.recorder, "recorder") as rec:
            for session in (d1, rec):
                for key in (keys.config(RUN), keys.config_any()):
                    replies = list(session.get(key, timeout=WAIT))
                    assert [r.ok.payload.to_bytes() for r in replies if r.ok] == [b"the-scenario"], key
            # A declared querier works too (it is told of the queryable).
            querier = d1.declare_querier(keys.config(RUN), timeout=WAIT)
            wait_for(lambda: bool(querier.matching_status.matching), what="the config queryable")
            assert [r.ok.payload.to_bytes() for r in querier.get() if r.ok] == [b"the-scenario"]
            # The recorder may query the world state; a drone may not: its query is dropped, no reply.
            assert [
                r.ok.payload.to_bytes() for r in rec.get(keys.world_state(RUN), timeout=WAIT) if r.ok
            ] == [b"the-state"]
            assert list(d1.get(keys.world_state(RUN), timeout=0.5)) == []
    finally:
        cfg_q.undeclare()
        state_q.undeclare()


def test_h_liveliness_of_a_drone(net: Net) -> None:
    c = net.creds
    token = net.router.liveliness().declare_token(keys.world_alive(RUN))
    seen = Inbox(net.router.liveliness().declare_subscriber(f"{keys.run_root(RUN)}/*/*/alive", history=True))
    try:
        with net.client(c.drones[2], "drone 2") as d2:
            # Drone 2 pretending to be drone 1 is never seen.
            fake = d2.liveliness().declare_token(keys.drone_alive(RUN, 1))
            d2.liveliness().declare_token(keys.drone_alive(RUN, 2))
            wait_for(lambda: (keys.drone_alive(RUN, 2), "PUT") in seen.events(), what="drone 2's token")
            with net.client(c.drones[1], "drone 1") as d1:
                # The drone sees the world's token, by query and by subscription. (The query comes first:
                # zenoh 1.10 sometimes answers a liveliness get with nothing, ACL or not, when the same
                # session already holds a history liveliness subscriber on that key.)
                alive = [
                    str(r.ok.key_expr)
                    for r in d1.liveliness().get(keys.world_alive(RUN), timeout=WAIT)
                    if r.ok
                ]
                assert alive == [keys.world_alive(RUN)]
                watch = Inbox(d1.liveliness().declare_subscriber(keys.world_alive(RUN), history=True))
                wait_for(lambda: (keys.world_alive(RUN), "PUT") in watch.events(), what="the world's token")
                d1.liveliness().declare_token(keys.drone_alive(RUN, 1))
                wait_for(lambda: (keys.drone_alive(RUN, 1), "PUT") in seen.events(), what="drone 1's token")
            # Drone 1's session closed: its token goes, although drone 2 still "declares" it.
            wait_for(lambda: (keys.drone_alive(RUN, 1), "DELETE") in seen.events(), what="drone 1 gone")
            fake.undeclare()
            seen.settle()
        wait_for(lambda: (keys.drone_alive(RUN, 2), "DELETE") in seen.events(), what="drone 2 gone")
        assert seen.events().count((keys.drone_alive(RUN, 1), "PUT")) == 1
    finally:
        token.undeclare()


def test_recorder_liveliness_token_only_its_own(net: Net) -> None:
    c = net.creds
    seen = Inbox(net.router.liveliness().declare_subscriber(keys.run_all(RUN), history=True))
    with net.client(c.recorder, "recorder") as rec, net.client(c.drones[1], "drone 1") as d1:
        rec.liveliness().declare_token(keys.world_alive(RUN))  # not its own: dropped
        rec.liveliness().declare_token(keys.recorder_alive(RUN))
        d1.liveliness().declare_token(keys.recorder_alive(RUN) + "/x")  # nor a drone's to make
        wait_for(lambda: (keys.recorder_alive(RUN), "PUT") in seen.events(), what="the recorder's token")
        seen.settle()
    assert [k for k, kind in seen.events() if kind == "PUT"] == [keys.recorder_alive(RUN)]


def test_dictionary_files_are_private_and_not_leaked_into_env() -> None:
    creds = RunCredentials.generate(RUN, [1])
    rc = router_config(free_tcp_endpoint(), creds)
    path = Path(json.loads(rc.get_json("transport/auth/usrpwd/dictionary_file")))
    assert path.exists() and stat.S_IMODE(path.stat().st_mode) == 0o600
    assert creds.world.password not in os.environ.values()
