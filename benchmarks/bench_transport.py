"""What a message costs on the wire: declared publisher vs ``session.put``, shared memory, batching.

Run ``python -m benchmarks.bench_transport`` (about a minute). The publishing side is a router session,
as the world's is (:func:`swarm_runtime.wire.transport.router_config`, open, on loopback); the receiving
side is a client session in another process (:func:`~swarm_runtime.wire.transport.client_config`), as an
agent's is. Publishers are :func:`~swarm_runtime.wire.transport.block_publisher`'s QoS (BLOCK, RELIABLE,
express) and ``session.put`` is given the same (less ``reliability``, which it does not take). Each case runs ``--repeats`` times, the cases interleaved;
medians [min, max].

* **put**: ``--messages`` messages of 200 B (a detections message's size), one key: the publisher's CPU
  per message (``time.process_time``) and the rate at which the receiver got them all.
* **shm**: the same through Zenoh's shared memory (``zenoh.shm.ShmProvider``: the payload written into
  a shared buffer, put as ``ZShm``) against plain bytes, at 200 B, 4 KiB and 64 KiB. Zenoh 1.10's
  config has ``transport/shared_memory`` enabled with ``transport_optimization.message_size_threshold``
  3072: plain payloads below 3 KiB never go through shared memory.
* **batch**: a tick of N = 12 detections: 12 puts of 200 B on the 12 per-drone keys against one put of
  the 12 concatenated on one key; the receiver answers the tick's last message with an ack (ping-pong),
  so the figure is the round trip per tick and both sides' work. Measured only: the per-drone keys and
  their access rules stay (each drone may read only its own detections).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import threading
import time

import zenoh

from swarm_runtime.wire import transport

_RECEIVER = r"""
import sys, threading, time, zenoh
from swarm_runtime.wire import transport
endpoint, mode, count = sys.argv[1], sys.argv[2], int(sys.argv[3])
done = threading.Event()
with transport.open_session(transport.client_config(endpoint), what="receiver") as s:
    ack = transport.block_publisher(s, "bench/ack")
    got = [0]
    if mode == "count":
        def on(sample):
            got[0] += 1
            if got[0] == count:
                ack.put(b"done")
                got[0] = 0
    else:  # per tick: ack after `count` messages (12 per-drone, or 1 batched)
        def on(sample):
            got[0] += 1
            if got[0] == count:
                got[0] = 0
                ack.put(b"t")
    sub = s.declare_subscriber("bench/data/**", zenoh.handlers.Callback(on))
    ready = transport.block_publisher(s, "bench/ready")
    time.sleep(0.3)
    ready.put(b"up")
    sys.stdin.read()  # until the parent closes it
"""


class Bench:
    """The router session, the receiver process and an ack channel."""

    def __init__(self, mode: str, count: int) -> None:
        self.endpoint = transport.free_tcp_endpoint()
        self.session = transport.open_session(transport.router_config(self.endpoint), what="bench router")
        self.acks = threading.Semaphore(0)
        self._ready = threading.Event()
        self._subs = [
            self.session.declare_subscriber("bench/ack", lambda s: self.acks.release()),
            self.session.declare_subscriber("bench/ready", lambda s: self._ready.set()),
        ]
        self.proc = subprocess.Popen(
            [sys.executable, "-c", _RECEIVER, self.endpoint, mode, str(count)], stdin=subprocess.PIPE
        )
        if not self._ready.wait(30):
            self.close()
            raise RuntimeError("receiver did not come up")
        time.sleep(0.2)  # its subscriber declared on the router

    def wait_ack(self, timeout: float = 30.0) -> None:
        if not self.acks.acquire(timeout=timeout):
            raise RuntimeError("no ack from the receiver")

    def close(self) -> None:
        try:
            self.proc.stdin.close()
            self.proc.wait(10)
        except Exception:
            self.proc.kill()
        for s in self._subs:
            s.undeclare()
        self.session.close()


def _qos() -> dict:
    # Session.put takes no reliability in zenoh 1.10 (the publisher's RELIABLE is the transport default).
    return dict(congestion_control=zenoh.CongestionControl.BLOCK, express=True)


def _timed_puts(bench: Bench, pub, put, payload: bytes, n: int) -> dict:
    """Warm the route (50 puts), then time ``n`` puts of ``payload``: CPU per put and the rate until the
    subscriber acknowledged the last; undeclares ``pub``."""
    for _ in range(50):  # warm: routes resolved
        put(payload)
    time.sleep(0.2)
    cpu0, wall0 = time.process_time(), time.perf_counter()
    for _ in range(n):
        put(payload)
    cpu = time.process_time() - cpu0
    bench.wait_ack()
    wall = time.perf_counter() - wall0
    pub.undeclare()
    return {"cpu_us": 1e6 * cpu / n, "rate": n / wall}


def put_case(how: str, n: int) -> dict:
    """n puts of 200 B on one key, by a declared publisher or by session.put."""
    bench = Bench("count", n)
    try:
        payload = b"x" * 200
        key = "bench/data/1"
        pub = transport.block_publisher(bench.session, key)
        put = pub.put if how == "publisher" else (lambda p: bench.session.put(key, p, **_qos()))
        return _timed_puts(bench, pub, put, payload, n)
    finally:
        bench.close()


def shm_case(how: str, size: int, n: int) -> dict:
    """n puts of ``size`` bytes, as bytes or written into a shared-memory buffer."""
    bench = Bench("count", n)
    try:
        payload = b"x" * size
        pub = transport.block_publisher(bench.session, "bench/data/1")
        if how == "shm":
            provider = zenoh.shm.ShmProvider.default_backend(max(1 << 24, 64 * size))

            def put(p: bytes) -> None:
                buf = provider.alloc(len(p), policy=zenoh.shm.BlockOn(zenoh.shm.GarbageCollect()))
                buf[:] = p
                pub.put(buf)
        else:
            put = pub.put
        return _timed_puts(bench, pub, put, payload, n)
    finally:
        bench.close()


def batch_case(how: str, drones: int, ticks: int) -> dict:
    """``ticks`` ping-pong ticks: ``drones`` puts on per-drone keys, or one put of all of them."""
    bench = Bench("tick", drones if how == "per-drone" else 1)
    try:
        payload = b"x" * 200
        if how == "per-drone":
            pubs = [transport.block_publisher(bench.session, f"bench/data/{i}") for i in range(drones)]
        else:
            pubs = [transport.block_publisher(bench.session, "bench/data/all")]
        batched = payload * drones

        def tick() -> None:
            if how == "per-drone":
                for pub in pubs:
                    pub.put(payload)
            else:
                pubs[0].put(batched)
            bench.wait_ack()

        for _ in range(50):
            tick()
        cpu0, wall0 = time.process_time(), time.perf_counter()
        for _ in range(ticks):
            tick()
        cpu, wall = time.process_time() - cpu0, time.perf_counter() - wall0
        for pub in pubs:
            pub.undeclare()
        return {"cpu_us": 1e6 * cpu / ticks, "rtt_us": 1e6 * wall / ticks}
    finally:
        bench.close()


def fmt(values: list[float], digits: str = ".1f") -> str:
    return f"{statistics.median(values):{digits}} [{min(values):{digits}}, {max(values):{digits}}]"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--messages", type=int, default=20000)
    ap.add_argument("--ticks", type=int, default=2000)
    ap.add_argument("--json", help="also write every measurement here")
    args = ap.parse_args()
    cases = [("put", how, lambda h=how: put_case(h, args.messages)) for how in ("publisher", "session.put")]
    for size in (200, 4096, 65536):
        n = args.messages if size < 65536 else args.messages // 4
        cases += [
            (f"shm {size} B", how, lambda h=how, s=size, n=n: shm_case(h, s, n)) for how in ("bytes", "shm")
        ]
    cases += [
        ("batch N=12", how, lambda h=how: batch_case(h, 12, args.ticks)) for how in ("per-drone", "one put")
    ]
    results: dict[str, dict[str, list[dict]]] = {}
    print(
        f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, cores {os.cpu_count()}, load {os.getloadavg()}"
    )
    for rep in range(args.repeats):
        for name, how, run in cases:
            res = run()
            results.setdefault(name, {}).setdefault(how, []).append(res)
            print(f"[{rep + 1}/{args.repeats}] {name:14s} {how:12s} {res}", flush=True)
    print(
        "\n| case | how | publisher CPU us / message (tick) | messages/s received or round trip us / tick |"
    )
    print("|---|---|---|---|")
    for name, per in results.items():
        for how, rows in per.items():
            last = (
                fmt([r["rate"] for r in rows], ".0f")
                if "rate" in rows[0]
                else fmt([r["rtt_us"] for r in rows])
            )
            print(f"| {name} | {how} | {fmt([r['cpu_us'] for r in rows])} | {last} |")
    print(f"\nload average at the end: {os.getloadavg()}")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(results, fh, indent=1)


if __name__ == "__main__":
    main()
