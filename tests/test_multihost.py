"""Two "hosts": the world server and the recorder in one Linux network namespace, the agents in another,
joined by a veth pair (10.77.0.1/24 <-> 10.77.0.2/24). ``paper-coverage-symmetric`` runs in realtime mode over TCP
across the link, with per-host credential files (``swarm credentials``), once plain and once with 20 ms of
delay on the agents' side of the link (``tc netem``; where the kernel has no netem, a userspace TCP relay
in the agents' namespace delays the agents' traffic by the same 20 ms instead, and says so).

Tick latency is measured from the recording, made in the world's namespace: for each tick, the log time
of the last command of that tick minus the log time of the first detections of that tick (world ->
agent over the link, the agent's control step, agent -> world over the link, router -> recorder).

Everything the test creates is its own: namespaces and veth named after this process, removed in
``finally`` (``ip netns del``); processes are started with ``ip netns exec NS python -m ...`` (which
execs: the PID is python's) through :class:`helpers.ProcessSet`, stopped by PID. Skips, saying why,
when not root, without ``ip``, when a namespace cannot be made, or (the netem test) without netem.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from helpers import CLI, PY, ProcessSet, clean_env

from swarm_runtime.bag.metrics import compute
from swarm_runtime.bag.recording import Recording
from swarm_runtime.scenario import load_scenario, with_overrides
from swarm_runtime.wire import keys
from swarm_runtime.wire.transport import AGENT_RUNTIME_ENV

pytestmark = pytest.mark.slow

WORLD_IP, AGENTS_IP = "10.77.0.1", "10.77.0.2"
DURATION = 8.0
DELAY_MS = 20
PART_TIMEOUT = 90.0
START_TIMEOUT = "40"

#: Latency figures of this module's runs, printed together at the end.
RESULTS: dict[str, dict[str, Any]] = {}


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess[str]:
    proc = subprocess.run(["ip", *args], capture_output=True, text=True, timeout=30)
    if check and proc.returncode != 0:
        raise RuntimeError(f"ip {' '.join(args)}: {proc.stderr.strip() or proc.returncode}")
    return proc


@dataclass
class Link:
    """Two namespaces joined by a veth pair, and whether netem can delay the link."""

    ns_world: str
    ns_agents: str
    veth_world: str
    veth_agents: str
    netem: str | None  # None: netem works; else why not

    def tc(self, *args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(["tc", "-n", self.ns_agents, *args], capture_output=True, text=True, timeout=30)

    def rx_bytes_world(self) -> int:
        out = _ip("-n", self.ns_world, "-j", "-s", "link", "show", "dev", self.veth_world).stdout
        return int(json.loads(out)[0]["stats64"]["rx"]["bytes"])


@pytest.fixture(scope="module")
def link() -> Iterator[Link]:
    if os.geteuid() != 0:
        pytest.skip("not root: creating network namespaces needs root")
    if shutil.which("ip") is None:
        pytest.skip("no `ip` (iproute2): apt-get install -y iproute2")
    tag = f"{os.getpid() % 100000}"
    ns_w, ns_a = f"swarm-w{tag}", f"swarm-a{tag}"
    veth_w, veth_a = f"swv{tag}w", f"swv{tag}a"  # at most 15 characters
    made: list[str] = []
    try:
        for ns in (ns_w, ns_a):
            proc = _ip("netns", "add", ns, check=False)
            if proc.returncode != 0:
                pytest.skip(f"cannot create a network namespace: ip netns add: {proc.stderr.strip()}")
            made.append(ns)
        try:
            _ip("link", "add", veth_w, "type", "veth", "peer", "name", veth_a)
            _ip("link", "set", veth_w, "netns", ns_w)
            _ip("link", "set", veth_a, "netns", ns_a)
            for ns, dev, addr in ((ns_w, veth_w, WORLD_IP), (ns_a, veth_a, AGENTS_IP)):
                _ip("-n", ns, "addr", "add", f"{addr}/24", "dev", dev)
                _ip("-n", ns, "link", "set", "lo", "up")
                _ip("-n", ns, "link", "set", dev, "up")
        except RuntimeError as exc:
            pytest.skip(f"cannot set up the veth link between the namespaces: {exc}")
        netem: str | None
        if shutil.which("tc") is None:
            netem = "no `tc` (iproute2)"
        else:
            probe = subprocess.run(
                ["tc", "-n", ns_a, "qdisc", "add", "dev", veth_a, "root", "netem", "delay", f"{DELAY_MS}ms"],
                capture_output=True,
                text=True,
                timeout=30,
            )
            netem = None if probe.returncode == 0 else f"tc netem unsupported here: {probe.stderr.strip()}"
            if probe.returncode == 0:
                subprocess.run(
                    ["tc", "-n", ns_a, "qdisc", "del", "dev", veth_a, "root"], timeout=30, check=False
                )
        yield Link(ns_w, ns_a, veth_w, veth_a, netem)
    finally:
        for ns in made:  # deleting a namespace deletes its end of the veth, and so the pair
            _ip("netns", "del", ns, check=False)
        if RESULTS:
            print("\nmulti-host tick latency (first detections -> last cmd of a tick, at the recorder):")
            for name, r in RESULTS.items():
                print(
                    f"  {name:<36} p50 {r['p50']:6.2f} ms  p99 {r['p99']:6.2f} ms  max {r['max']:7.2f} ms  "
                    f"({r['n']} complete ticks; late ticks {r['late']}; edges lost {r['lost']})"
                )


#: A TCP relay that delays one direction (client -> upstream) by a fixed time, preserving order:
#: what ``netem delay`` on the agents' egress does, for kernels without netem. Run in the agents' namespace.
RELAY = r"""
import asyncio, sys, time
host, port, up_host, up_port, delay = sys.argv[1], int(sys.argv[2]), sys.argv[3], int(sys.argv[4]), float(sys.argv[5])

async def pump(reader, writer, delay):
    q = asyncio.Queue()
    async def feed():
        try:
            while data := await reader.read(1 << 16):
                q.put_nowait((time.monotonic() + delay, data))
        finally:
            q.put_nowait((0.0, b""))
    async def drain():
        try:
            while True:
                due, data = await q.get()
                if not data:
                    break
                if (wait := due - time.monotonic()) > 0:
                    await asyncio.sleep(wait)
                writer.write(data)
                await writer.drain()
        finally:
            writer.close()
    await asyncio.gather(feed(), drain(), return_exceptions=True)

async def handle(reader, writer):
    up_reader, up_writer = await asyncio.open_connection(up_host, up_port)
    await asyncio.gather(pump(reader, up_writer, delay), pump(up_reader, writer, 0.0), return_exceptions=True)

async def main():
    server = await asyncio.start_server(handle, host, port)
    print("relaying", flush=True)
    async with server:
        await server.serve_forever()

asyncio.run(main())
"""


def tick_latencies_ms(rec: Recording, ids: tuple[int, ...]) -> list[float]:
    """Per tick with every drone's command recorded: last cmd log time - first detections log time, ms."""
    det: dict[int, int] = {}
    cmd: dict[int, dict[int, int]] = {}
    for m in rec.messages(kinds=["detections", "cmd"]):
        _, kind, drone = keys.parse(m.topic)
        tick = m.decode().tick
        if kind == "detections":
            det[tick] = min(det.get(tick, m.log_time_ns), m.log_time_ns)
        else:
            cmd.setdefault(tick, {}).setdefault(drone, m.log_time_ns)
    return [
        (max(c.values()) - det[k]) / 1e6 for k, c in sorted(cmd.items()) if k in det and set(c) == set(ids)
    ]


def run_across(
    link: Link, tmp: Path, name: str, port: int, relay_delay_ms: float | None = None
) -> dict[str, Any]:
    """paper-coverage-symmetric in realtime (the start its no-loss figure was measured on): world +
    recorder in the world's namespace, agents in the other one."""
    scenario = with_overrides(load_scenario("paper-coverage-symmetric"), duration=DURATION, mode="realtime")
    run = f"multihost-{name}-{os.getpid()}"
    world_ep = f"tcp/{WORLD_IP}:{port}"
    agents_ep = world_ep
    out = tmp / f"{name}.mcap"
    creds = tmp / "creds"
    in_w = ("ip", "netns", "exec", link.ns_world, PY, "-m", "swarm_runtime.cli")
    in_a = ("ip", "netns", "exec", link.ns_agents, PY, "-m", "swarm_runtime.cli")
    rx0 = link.rx_bytes_world()
    with ProcessSet(tmp / "logs") as ps:
        made = ps.run(
            "credentials",
            [*CLI, "credentials", "paper-coverage-symmetric", "--run", run, "--out", str(creds)],
            60,
        )
        assert made.returncode == 0, made.describe()
        world = ps.spawn(
            "world",
            [
                *in_w,
                "world",
                "paper-coverage-symmetric",
                "--listen",
                world_ep,
                "--run",
                run,
                "--wait-recorder",
                "--mode",
                "realtime",
                "--duration",
                str(DURATION),
                "--credentials",
                str(creds / "run.json"),
                "--start-timeout",
                START_TIMEOUT,
            ],
        )
        world.wait_event("listening", PART_TIMEOUT)
        if relay_delay_ms is not None:
            relay_port = port + 1000
            relay = ps.spawn(
                "relay",
                [
                    "ip",
                    "netns",
                    "exec",
                    link.ns_agents,
                    PY,
                    "-c",
                    RELAY,
                    AGENTS_IP,
                    str(relay_port),
                    WORLD_IP,
                    str(port),
                    str(relay_delay_ms / 1e3),
                ],
            )
            deadline = time.monotonic() + 30
            while "relaying" not in relay.stdout():
                assert relay.poll() is None and time.monotonic() < deadline, relay.describe()
                time.sleep(0.05)
            agents_ep = f"tcp/{AGENTS_IP}:{relay_port}"
        recorder = ps.spawn(
            "recorder",
            [
                *in_w,
                "record",
                "--connect",
                world_ep,
                "--out",
                str(out),
                "--run",
                run,
                "--credentials",
                str(creds / "recorder.json"),
                "--start-timeout",
                START_TIMEOUT,
            ],
        )
        agents = [
            ps.spawn(
                f"agent-{i}",
                [
                    *in_a,
                    "agent",
                    "--id",
                    str(i),
                    "--connect",
                    agents_ep,
                    "--run",
                    run,
                    "--credentials",
                    str(creds / f"drone-{i}.json"),
                    "--start-timeout",
                    START_TIMEOUT,
                ],
                env=clean_env(AGENT_RUNTIME_ENV),
            )
            for i in scenario.drone_ids
        ]
        codes = ps.wait_all([world, recorder, *agents], PART_TIMEOUT)
        logs = "\n\n".join(p.describe() for p in (world, recorder, *agents))
    assert codes == dict.fromkeys(codes, 0), f"exit codes {codes}\n{logs}"
    crossed = link.rx_bytes_world() - rx0
    assert crossed > 60_000, f"only {crossed} bytes crossed the veth: the agents did not talk over the link"
    done = [e for e in world.status_events() if e.get("event") == "done"][-1]
    assert done["ticks"] == scenario.ticks, done
    rec = Recording.open(out)
    assert not rec.truncated
    m = compute(rec)
    lat = tick_latencies_ms(rec, scenario.drone_ids)
    # In realtime an agent answers the newest detections it has: a tick it was too late for is skipped
    # (counted as "superseded" in its log), so not every tick has every drone's command.
    superseded = {
        a.name: int(found[1]) if (found := re.search(r"(\d+) detections superseded", a.stderr())) else None
        for a in agents
    }
    assert len(lat) >= 0.5 * scenario.ticks, (
        f"commands of every drone for only {len(lat)} of {scenario.ticks} ticks (superseded {superseded})"
    )
    result = {
        "p50": float(np.percentile(lat, 50)),
        "p99": float(np.percentile(lat, 99)),
        "max": float(max(lat)),
        "n": len(lat),
        "late": sum(done["late_ticks"].values()),
        "lost": len(m.initial_edges_lost),
        "metrics": m,
        "crossed": crossed,
        "superseded": superseded,
    }
    print(
        f"\n{name}: {m.ticks} ticks realtime, rtf {m.real_time_factor:.2f}, {crossed / 1e6:.1f} MB over the veth; "
        f"tick latency p50 {result['p50']:.2f} ms, p99 {result['p99']:.2f} ms; late ticks {done['late_ticks']}; "
        f"superseded {superseded}; "
        f"initial edges {len(m.initial_edges)}, lost {m.initial_edges_lost}"
    )
    assert m.initial_edges, "paper-coverage starts with every drone seeing the other two"
    assert m.initial_edges_lost == [], f"initial edges lost across the link: {m.initial_edges_lost}"
    assert m.collisions_guarded == 0
    return result


@pytest.mark.timeout(120)
def test_realtime_across_namespaces(link: Link, tmp_path: Path) -> None:
    r = run_across(link, tmp_path, "plain", 7447)
    RESULTS["plain veth"] = r
    assert r["p50"] < DELAY_MS, f"a plain veth should answer within a tick: p50 {r['p50']:.1f} ms"


@pytest.mark.timeout(120)
def test_realtime_across_namespaces_with_netem_delay(link: Link, tmp_path: Path) -> None:
    if link.netem is not None:
        pytest.skip(link.netem)
    proc = link.tc("qdisc", "add", "dev", link.veth_agents, "root", "netem", "delay", f"{DELAY_MS}ms")
    assert proc.returncode == 0, proc.stderr
    try:
        r = run_across(link, tmp_path, "netem", 7457)
    finally:
        link.tc("qdisc", "del", "dev", link.veth_agents, "root")
    RESULTS[f"netem delay {DELAY_MS} ms (agents' egress)"] = r
    assert r["p50"] >= DELAY_MS, f"the delay did not show: p50 {r['p50']:.1f} ms"


@pytest.mark.timeout(120)
def test_realtime_across_namespaces_with_relay_delay(link: Link, tmp_path: Path) -> None:
    """Only where netem is missing: the same 20 ms on the agents' traffic, from a userspace relay."""
    if link.netem is None:
        pytest.skip("netem works here: the netem test measures the delayed link")
    r = run_across(link, tmp_path, "relay", 7467, relay_delay_ms=DELAY_MS)
    RESULTS[f"relay delay {DELAY_MS} ms (agents -> world)"] = r
    assert r["p50"] >= DELAY_MS, f"the delay did not show: p50 {r['p50']:.1f} ms"
