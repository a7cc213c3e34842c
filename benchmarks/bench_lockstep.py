"""The lockstep's floor: a tick of ``swarm run``'s messages between real processes, with no work in them.

A world process (the run's router, with the run's credentials and access rules: :mod:`swarm_runtime.wire`)
and N agent processes (clients, one drone each, one session each) exchange what a lockstep tick of
``paper-coverage`` exchanges: the world puts N detections (115 B, one per drone key), each agent answers
from its subscriber callback with a command (239 B on its own key), the world waits for all N and puts a
``world/state`` (173 B). Nothing is computed (``--agent-work-us`` spins the agent's callback that long, a
controller's stand-in), nothing is recorded: the figure is what the processes, Zenoh and the machine cost
a tick, under which no change of the world's or agents' Python can go.

Variants (``--variants``, comma-separated; each run ``--repeats`` times, interleaved):

* ``fifo``: the world blocks in ``recv()`` on a ``FifoChannel`` (``swarm world``'s way);
* ``callback``: the world's subscriber callback (on Zenoh's thread, ``indirect=False``) counts the
  answers and sets a ``threading.Event`` the main thread waits on;
* ``fifo-handover`` / ``callback-handover``: the same with the agents' single-worker runtime
  (:data:`swarm_runtime.wire.transport.AGENT_RUNTIME_ENV`) in the agents' environment;
* ``fifo-worldhandover``: that runtime in the world's environment too.

Printed: ticks/s (medians [min, max]) and the CPU per tick of the world and of all agents together
(each process's ``/proc`` CPU over its tick loop, start-up excluded). Run
``python -m benchmarks.bench_lockstep [--drones 3] [--ticks 4000]``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

DET_BYTES, CMD_BYTES, STATE_BYTES = 115, 239, 173

_AGENT = r"""
import json, os, sys, threading, time, zenoh
from swarm_runtime.wire import credentials, keys, transport
endpoint, run, drone, work_us = sys.argv[1], sys.argv[2], int(sys.argv[3]), float(sys.argv[4])
extra = json.loads(sys.argv[5])
creds = credentials.Credentials.from_env()
payload = bytes(CMD_BYTES)
done = threading.Event()
config = transport.client_config(endpoint, creds)
for k, v in extra.items():
    config.insert_json5(k, json.dumps(v))
with transport.open_session(config, what="agent") as s:
    pub = transport.block_publisher(s, keys.cmd(run, drone))
    spin = work_us * 1e-6
    def on(sample):
        b = sample.payload.to_bytes()
        if len(b) == 1:
            done.set()
            return
        if spin:
            end = time.perf_counter() + spin
            while time.perf_counter() < end:
                pass
        pub.put(payload)
    sub = s.declare_subscriber(keys.detections(run, drone), zenoh.handlers.Callback(on, indirect=False))
    token = s.liveliness().declare_token(keys.drone_alive(run, drone))
    cpu0 = time.process_time()
    done.wait(600)
    print(time.process_time() - cpu0, flush=True)
    token.undeclare()
    sub.undeclare()
""".replace("CMD_BYTES", str(CMD_BYTES))

_WORLD = r"""
import json, sys, threading, time, zenoh
from swarm_runtime.wire import credentials, keys, transport
endpoint, run, n, ticks, wait, cred_file = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4]), sys.argv[5], sys.argv[6]
extra = json.loads(sys.argv[7])
creds = credentials.RunCredentials.from_file(cred_file) if cred_file != "-" else None
det, state = bytes(DET_BYTES), bytes(STATE_BYTES)
alive = set()
cond = threading.Condition()
def on_alive(sample):
    with cond:
        alive.add(str(sample.key_expr))
        cond.notify_all()
config = transport.router_config(endpoint, creds)
for k, v in extra.items():
    config.insert_json5(k, json.dumps(v))
with transport.open_session(config, what="world") as s:
    pubs = [transport.block_publisher(s, keys.detections(run, i)) for i in range(n)]
    state_pub = transport.block_publisher(s, keys.world_state(run))
    got = [0]
    ev = threading.Event()
    if wait == "fifo":
        sub = s.declare_subscriber(keys.cmd_all(run), zenoh.handlers.FifoChannel(1 << 14))
        rx = sub.handler
    else:
        def on_cmd(sample):
            sample.payload.to_bytes()
            got[0] += 1
            if got[0] == n:
                ev.set()
        sub = s.declare_subscriber(keys.cmd_all(run), zenoh.handlers.Callback(on_cmd, indirect=False))
    live = s.liveliness().declare_subscriber(keys.drone_alive_all(run), on_alive, history=True)
    print("@ready", flush=True)
    with cond:
        cond.wait_for(lambda: len(alive) == n, timeout=120)
    time.sleep(0.2)
    for warm in (True, False):
        cpu0, wall0 = time.process_time(), time.perf_counter()
        for tick in range(200 if warm else ticks):
            for p in pubs:
                p.put(det)
            if wait == "fifo":
                for _ in range(n):
                    rx.recv().payload.to_bytes()
            else:
                ev.wait()
                ev.clear()
                got[0] = 0
            state_pub.put(state)
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    for p in pubs:
        p.put(b"x")
    time.sleep(0.3)
    print(json.dumps({"wall": wall, "cpu": cpu, "ticks": ticks}), flush=True)
    live.undeclare()
    sub.undeclare()
""".replace("DET_BYTES", str(DET_BYTES)).replace("STATE_BYTES", str(STATE_BYTES))

#: Zenoh's low-latency unicast transport (no tx pipeline: a put writes the link on the caller's thread);
#: it needs QoS off, on both ends.
LOWLATENCY = {"transport/unicast/lowlatency": True, "transport/unicast/qos/enabled": False}

VARIANTS = {
    # name: (world wait, agents' handover runtime, world's handover runtime[, extra config of all])
    "fifo": ("fifo", False, False),
    "fifo-open": ("fifo", False, False),
    "fifo-lowlatency": ("fifo", False, False, LOWLATENCY),
    "fifo-lowlatency-handover": ("fifo", True, False, LOWLATENCY),
    "callback-lowlatency-handover": ("callback", True, False, LOWLATENCY),
    "fifo-unix": ("fifo", False, False, {}, "unix"),
    "fifo-unix-handover": ("fifo", True, False, {}, "unix"),
    "callback": ("callback", False, False),
    "fifo-handover": ("fifo", True, False),
    "callback-handover": ("callback", True, False),
    "fifo-worldhandover": ("fifo", True, True),
}


def once(variant: str, n: int, ticks: int, work_us: float) -> dict:
    """One world and ``n`` agents for ``ticks`` ticks: ticks/s, CPU per tick (world, agents)."""
    from swarm_runtime.wire import credentials, transport

    wait, agent_handover, world_handover, *rest = VARIANTS[variant]
    extra = json.dumps(rest[0] if rest else {})
    run = f"floor-{os.getpid()}-{time.monotonic_ns() % 100000}"
    endpoint = transport.free_tcp_endpoint()
    if len(rest) > 1 and rest[1] == "unix":
        endpoint = f"unixsock-stream/{tempfile.gettempdir()}/{run}.sock"
    base_env = {**os.environ, "PYTHONPATH": str(ROOT)}
    base_env.pop("ZENOH_RUNTIME", None)
    with tempfile.TemporaryDirectory(prefix="bench-lockstep-") as tmp:
        creds = credentials.RunCredentials.generate(run, range(n))
        cred_file = creds.to_file(Path(tmp) / "credentials.json")
        if variant.endswith("-open"):  # no credentials, no access rules: what the ACL costs
            cred_file = "-"
        world_env = {**base_env, **(transport.AGENT_RUNTIME_ENV if world_handover else {})}
        world = subprocess.Popen(
            [sys.executable, "-c", _WORLD, endpoint, run, str(n), str(ticks), wait, str(cred_file), extra],
            env=world_env,
            stdout=subprocess.PIPE,
            text=True,
        )
        assert world.stdout is not None
        world.stdout.readline()  # @ready
        agent_env = {**base_env, **(transport.AGENT_RUNTIME_ENV if agent_handover else {})}
        agents = [
            subprocess.Popen(
                [sys.executable, "-c", _AGENT, endpoint, run, str(i), str(work_us), extra],
                env={**agent_env, **(creds.drone(i).to_env() if cred_file != "-" else {})},
                stdout=subprocess.PIPE,
                text=True,
            )
            for i in range(n)
        ]
        try:
            out, _ = world.communicate(timeout=600)
            res = json.loads(out.strip().splitlines()[-1])
            agent_cpu = [float(a.communicate(timeout=60)[0].strip().splitlines()[-1]) for a in agents]
        finally:
            for p in (world, *agents):
                if p.poll() is None:
                    p.kill()
                    p.wait()
    # The agents' CPU runs from their token to the end (their idle start is negligible; warm-up ticks
    # included): scaled by the timed ticks' share.
    share = ticks / (ticks + 200)
    return {
        "ticks_s": ticks / res["wall"],
        "world_us": 1e6 * res["cpu"] / ticks,
        "agents_us": 1e6 * share * sum(agent_cpu) / ticks,
    }


def fmt(xs: list[float], digits: str = ".0f") -> str:
    return f"{statistics.median(xs):{digits}} [{min(xs):{digits}}, {max(xs):{digits}}]"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--drones", type=int, default=3)
    ap.add_argument("--ticks", type=int, default=4000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--agent-work-us", type=float, default=0.0, help="spin this long in each answer")
    ap.add_argument("--variants", default="fifo,callback,fifo-handover,callback-handover")
    args = ap.parse_args()
    variants = [v for v in args.variants.split(",") if v]
    print(
        f"lockstep floor: N={args.drones}, {args.ticks} ticks, work {args.agent_work_us} us, "
        f"{args.repeats} repeats interleaved; {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; "
        f"load {os.getloadavg()[0]:.1f}",
        flush=True,
    )
    results: dict[str, list[dict]] = {v: [] for v in variants}
    for rep in range(args.repeats):
        for v in variants:
            r = once(v, args.drones, args.ticks, args.agent_work_us)
            results[v].append(r)
            print(
                f"[{rep + 1}] {v:20s} {r['ticks_s']:7.0f} ticks/s  world {r['world_us']:5.0f} us  "
                f"agents {r['agents_us']:5.0f} us CPU/tick  (load {os.getloadavg()[0]:.1f})",
                flush=True,
            )
    print("\n| variant | ticks/s | world CPU us/tick | agents' CPU us/tick (all) |\n|---|---|---|---|")
    for v, rows in results.items():
        print(
            f"| {v} | {fmt([r['ticks_s'] for r in rows])} | {fmt([r['world_us'] for r in rows])} "
            f"| {fmt([r['agents_us'] for r in rows])} |"
        )


if __name__ == "__main__":
    main()
