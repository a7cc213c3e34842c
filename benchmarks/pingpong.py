"""A plain two-process Zenoh ping-pong: the floor under any tick latency of the runtime.

The same topology as a run: a router process (as the world server is) and a client process (as an agent
is), on 127.0.0.1, publishers with congestion control BLOCK, reliability RELIABLE, express. The router
echoes every sample of ``bench/ping`` on ``bench/pong`` from its subscriber callback (as an agent answers
from its callback); the client puts a payload on ``bench/ping`` and times until the echo is back.

Two ways for the client to wait are measured in turn, on the same sessions:

* ``callback``: a subscriber callback sets a ``threading.Event`` the main thread waits on: the world
  server's pattern (its cmd callback notifies a ``Condition``);
* ``recv``: the default FIFO channel handler, read with ``recv()`` on the main thread: no Python callback
  thread, no GIL hand-over.

Run ``python -m benchmarks.pingpong`` (spawns a router and a client as fresh interpreters, prints JSON), or
the halves by hand: ``python -m benchmarks.pingpong router --listen tcp/127.0.0.1:7447`` and
``python -m benchmarks.pingpong client --connect tcp/127.0.0.1:7447``.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time

PING_KEY = "bench/ping"
PONG_KEY = "bench/pong"
READY = "@pingpong ready"
#: A ping with this payload is answered with the router process's CPU time (s, all threads) as text.
CPU_QUERY = b"?cpu"


# ------------------------------------------------------------------------------------------ helpers


def free_endpoint(host: str = "127.0.0.1") -> str:
    """``tcp/<host>:<port>`` on a port free right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return f"tcp/{host}:{s.getsockname()[1]}"


def _config(mode: str, endpoint: str):
    import zenoh

    config = zenoh.Config()
    config.insert_json5("mode", json.dumps(mode))
    if mode == "router":
        config.insert_json5("listen/endpoints", json.dumps([endpoint]))
        config.insert_json5("connect/endpoints", "[]")
    else:
        config.insert_json5("connect/endpoints", json.dumps([endpoint]))
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("scouting/gossip/enabled", "false")
    return config


def _publisher(session, key: str, express: bool = True):
    import zenoh

    return session.declare_publisher(
        key,
        congestion_control=zenoh.CongestionControl.BLOCK,
        reliability=zenoh.Reliability.RELIABLE,
        express=express,
    )


def percentile(values: list[float], q: float) -> float:
    """Linear-interpolated percentile ``q`` in [0, 100] of ``values`` (not empty)."""
    xs = sorted(values)
    if len(xs) == 1:
        return xs[0]
    pos = (len(xs) - 1) * q / 100.0
    lo = int(pos)
    hi = min(lo + 1, len(xs) - 1)
    return xs[lo] + (xs[hi] - xs[lo]) * (pos - lo)


def _stats(rtts_us: list[float], lost: int) -> dict:
    return {
        "count": len(rtts_us),
        "lost": lost,
        "p50_us": percentile(rtts_us, 50),
        "p90_us": percentile(rtts_us, 90),
        "p99_us": percentile(rtts_us, 99),
        "min_us": min(rtts_us),
        "max_us": max(rtts_us),
        "mean_us": sum(rtts_us) / len(rtts_us),
    }


# ------------------------------------------------------------------------------------------ router


def run_router(listen: str, express: bool = True) -> int:
    """Echo ``bench/ping`` on ``bench/pong`` until stdin closes or SIGTERM/SIGINT."""
    import zenoh

    stop = threading.Event()

    def on_signal(*_):
        stop.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    with zenoh.open(_config("router", listen)) as session:
        pong = _publisher(session, PONG_KEY, express)

        def echo(sample) -> None:
            data = sample.payload.to_bytes()
            pong.put(repr(time.process_time()).encode() if data == CPU_QUERY else data)

        with session.declare_subscriber(PING_KEY, echo):
            print(READY, flush=True)

            # The parent closing our stdin is the other way to stop (no orphan router if it dies).
            def watch_stdin() -> None:
                with contextlib.suppress(Exception):
                    sys.stdin.read()
                stop.set()

            threading.Thread(target=watch_stdin, daemon=True).start()
            while not stop.wait(0.2):
                pass
        pong.undeclare()
    return 0


# ------------------------------------------------------------------------------------------ client


def _ping_loop(put, wait, payload: bytes, count: int, timeout: float) -> tuple[list[float], int]:
    rtts: list[float] = []
    lost = 0
    for _ in range(count):
        t0 = time.perf_counter_ns()
        put(payload)
        if wait(timeout):
            rtts.append((time.perf_counter_ns() - t0) / 1000.0)
        else:
            lost += 1
    return rtts, lost


def run_client(
    connect: str, count: int, warmup: int, size: int, modes: list[str], express: bool = True
) -> dict:
    """Time ``count`` round trips per wait mode after ``warmup`` untimed ones; return the stats."""
    import zenoh

    payload = os.urandom(size)
    out: dict = {
        "payload_bytes": size,
        "round_trips": count,
        "warmup": warmup,
        "congestion_control": "BLOCK",
        "express": express,
    }
    with zenoh.open(_config("client", connect)) as session:
        ping = _publisher(session, PING_KEY, express)
        for mode in modes:
            last: list[bytes] = [b""]
            if mode == "callback":
                got = threading.Event()

                def on_pong(sample, got=got, last=last) -> None:
                    last[0] = sample.payload.to_bytes()
                    got.set()

                sub = session.declare_subscriber(PONG_KEY, on_pong)

                def wait(timeout: float, got=got) -> bool:
                    ok = got.wait(timeout)
                    got.clear()
                    return ok
            elif mode == "recv":
                sub = session.declare_subscriber(PONG_KEY)  # default FIFO channel

                def wait(timeout: float, sub=sub, last=last) -> bool:
                    # recv() has no timeout: poll try_recv for the (rare) first samples of the route
                    # setup, then block in recv() once the echo is known to flow.
                    if wait.primed:
                        last[0] = sub.recv().payload.to_bytes()
                        return True
                    deadline = time.monotonic() + timeout
                    while time.monotonic() < deadline:
                        sample = sub.try_recv()
                        if sample is not None:
                            last[0] = sample.payload.to_bytes()
                            return True
                        time.sleep(0.0005)
                    return False

                wait.primed = False
            else:
                raise ValueError(f"unknown wait mode {mode!r}")
            # Route setup: the first echoes may be lost while the subscription propagates.
            deadline = time.monotonic() + 10.0
            while True:
                ping.put(payload)
                if wait(0.5):
                    break
                if time.monotonic() > deadline:
                    raise RuntimeError("no echo from the router within 10 s")
            # Drain a possibly late echo of a lost route-setup ping.
            time.sleep(0.05)
            if mode == "callback":
                got.clear()
            else:
                while sub.try_recv() is not None:
                    pass
                wait.primed = True
            _ping_loop(ping.put, wait, payload, warmup, 2.0)

            def router_cpu(wait=wait, last=last) -> float | None:
                ping.put(CPU_QUERY)
                if not wait(2.0):
                    return None
                try:
                    return float(last[0].decode())
                except ValueError:
                    return None

            r0, c0, w0 = router_cpu(), time.process_time(), time.perf_counter()
            rtts, lost = _ping_loop(ping.put, wait, payload, count, 2.0)
            c1, w1, r1 = time.process_time(), time.perf_counter(), router_cpu()
            sub.undeclare()
            out[mode] = _stats(rtts, lost)
            # CPU of each whole process (every thread, Zenoh's included) per round trip.
            out[mode]["client_cpu_us"] = (c1 - c0) / count * 1e6
            out[mode]["router_cpu_us"] = (
                (r1 - r0) / count * 1e6 if r0 is not None and r1 is not None else None
            )
            out[mode]["wall_s"] = w1 - w0
        ping.undeclare()
    return out


# ------------------------------------------------------------------------------------------ both


def measure(
    count: int = 2000,
    warmup: int = 200,
    size: int = 200,
    modes: tuple[str, ...] = ("callback", "recv"),
    timeout: float = 120.0,
    express: bool = True,
) -> dict:
    """Spawn a router and a client as fresh interpreters on a free 127.0.0.1 port; return the client's stats."""
    endpoint = free_endpoint()
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    router = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "benchmarks.pingpong",
            "router",
            "--listen",
            endpoint,
            *([] if express else ["--no-express"]),
        ],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env=env,
    )
    try:
        assert router.stdout is not None
        line = router.stdout.readline().decode(errors="replace").strip()
        if line != READY:
            err = router.stderr.read().decode(errors="replace") if router.stderr else ""
            raise RuntimeError(f"ping-pong router did not start: {line!r} {err[-2000:]}")
        client = subprocess.run(
            [
                sys.executable,
                "-m",
                "benchmarks.pingpong",
                "client",
                "--connect",
                endpoint,
                "--count",
                str(count),
                "--warmup",
                str(warmup),
                "--size",
                str(size),
                "--modes",
                ",".join(modes),
                *([] if express else ["--no-express"]),
            ],
            capture_output=True,
            env=env,
            timeout=timeout,
        )
        if client.returncode != 0:
            raise RuntimeError(
                f"ping-pong client failed ({client.returncode}): {client.stderr.decode()[-2000:]}"
            )
        result = json.loads(client.stdout.decode().strip().splitlines()[-1])
        result["endpoint"] = endpoint
        return result
    finally:
        with contextlib.suppress(Exception):
            assert router.stdin is not None
            router.stdin.close()
        try:
            router.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            router.terminate()
            try:
                router.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                router.kill()
                router.wait()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.pingpong", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="role")
    r = sub.add_parser("router", help="echo bench/ping on bench/pong")
    r.add_argument("--listen", required=True)
    r.add_argument("--no-express", dest="express", action="store_false", help="publish with express=False")
    c = sub.add_parser("client", help="time round trips through a router")
    c.add_argument("--connect", required=True)
    for q in (p, c):
        q.add_argument("--count", type=int, default=2000, help="timed round trips per mode")
        q.add_argument("--warmup", type=int, default=200, help="untimed round trips first")
        q.add_argument("--size", type=int, default=200, help="payload bytes")
        q.add_argument("--modes", default="callback,recv", help="client wait modes: callback, recv")
        q.add_argument(
            "--no-express", dest="express", action="store_false", help="publish with express=False"
        )
    args = p.parse_args(argv)
    if args.role == "router":
        return run_router(args.listen, args.express)
    modes = [m for m in args.modes.split(",") if m]
    if args.role == "client":
        print(
            json.dumps(run_client(args.connect, args.count, args.warmup, args.size, modes, args.express)),
            flush=True,
        )
        return 0
    print(
        json.dumps(measure(args.count, args.warmup, args.size, tuple(modes), express=args.express), indent=2)
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
