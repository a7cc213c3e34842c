"""What watching a run live costs it: `swarm run paper-coverage` with and without `--view` and a client.

Run ``python -m benchmarks.bench_view [--repeats 3] [--duration 40]``.

Three configurations of the same lockstep run (``paper-coverage``, 3 drones), interleaved in each repeat
(the order rotates, so a slow patch of this shared machine does not fall on one configuration):

* ``baseline``: ``swarm run`` as is;
* ``view``: ``swarm run --view`` (the viewer subscribed to every sample of the run, no WebSocket client);
* ``view+client``: ``swarm run --view`` and one Foxglove WebSocket client (the ``websockets`` package,
  Foxglove's subprotocol) subscribed to every channel and reading everything.

Measured from each run's recording: ticks/s ``(ticks - 1) / (last - first world/state log time)``, and
the world's tick wait p50 / p99 (``wait_us``: from sending tick k's detections to having every command
of tick k); and the CPU time of every process of the run (``swarm run`` and all its children, from
``getrusage(RUSAGE_CHILDREN)``) per tick, which a busy machine disturbs far less than ticks/s. Printed: the median over the repeats, the spread (min-max), and the ratio of medians to the
baseline; the viewer's own counts (samples received, published, superseded by ``--rate``) and the
frames the client got.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parent.parent
CONFIGS = ("baseline", "view", "view+client")


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def read_everything(url: str, stop: threading.Event, out: dict[str, Any]) -> None:
    """A Foxglove client: subscribe to every advertised channel, read until the server goes."""
    from websockets.exceptions import ConnectionClosed
    from websockets.sync.client import connect

    deadline = time.monotonic() + 30
    while True:
        try:
            ws = connect(
                url,
                subprotocols=["foxglove.sdk.v1", "foxglove.websocket.v1"],
                compression=None,
                max_size=None,
                proxy=None,
                legacy=True,
            )
            break
        except OSError:
            if time.monotonic() > deadline:
                out["error"] = "could not connect"
                return
            time.sleep(0.05)
    channels: dict[int, str] = {}
    subscribed: set[int] = set()
    frames = 0
    try:
        while True:
            try:
                msg = ws.recv(timeout=0.5)
            except TimeoutError:
                if stop.is_set():
                    break
                continue
            if isinstance(msg, str):
                obj = json.loads(msg)
                if obj.get("op") == "advertise":
                    new = [c for c in obj["channels"] if c["id"] not in subscribed]
                    for c in new:
                        channels[c["id"]] = c["topic"]
                        subscribed.add(c["id"])
                    subs = [{"id": c["id"], "channelId": c["id"]} for c in new]
                    if subs:
                        ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
            elif msg[:1] == b"\x01":
                frames += 1
    except ConnectionClosed:
        pass
    finally:
        ws.close()
    out["frames"] = frames
    out["channels"] = len(channels)


def measure(recording: Path) -> dict[str, float]:
    from swarm_runtime.bag.recording import Recording

    rec = Recording.open(recording)
    times = [m.log_time_ns for m in rec.messages(kinds=["world_state"])]
    waits = [float(s.extra["wait_us"]) for s in rec.world_states() if s.extra.get("wait_us")]
    return {
        "ticks": len(times),
        "ticks_per_s": (len(times) - 1) / ((times[-1] - times[0]) / 1e9),
        "wait_p50_ms": float(np.percentile(waits, 50)) / 1e3,
        "wait_p99_ms": float(np.percentile(waits, 99)) / 1e3,
    }


def one_run(config: str, duration: float, tmp: Path, k: int) -> dict[str, Any]:
    out = tmp / f"{config}-{k}.mcap"
    argv = [sys.executable, "-m", "swarm_runtime.cli", "run", "paper-coverage", "--duration", str(duration)]
    argv += ["--json", "--out", str(out)]
    port = free_port()
    if config != "baseline":
        argv += ["--view", "--view-port", str(port)]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    env.pop("ZENOH_RUNTIME", None)
    err_path = tmp / f"{config}-{k}.err"
    client: dict[str, Any] = {}
    stop = threading.Event()
    thread = None
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    with open(err_path, "w") as err:
        proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=err, text=True, cwd=tmp, env=env)
        if config == "view+client":
            url = f"ws://127.0.0.1:{port}"
            deadline = time.monotonic() + 60
            while "swarm view: open" not in err_path.read_text() and proc.poll() is None:
                if time.monotonic() > deadline:
                    break
                time.sleep(0.02)
            thread = threading.Thread(target=read_everything, args=(url, stop, client), daemon=True)
            thread.start()
        stdout, _ = proc.communicate(timeout=600)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    stop.set()
    if thread is not None:
        thread.join(timeout=10)
    if proc.returncode != 0:
        raise SystemExit(f"{config} run failed ({proc.returncode}):\n{err_path.read_text()[-2000:]}")
    row: dict[str, Any] = {"config": config, **measure(out)}
    # every process of the run (swarm run and its children, all waited for): CPU per tick
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    row["cpu_ms_per_tick"] = cpu * 1e3 / row["ticks"]
    text = err_path.read_text()
    m = re.search(
        r"swarm view: received (\d+) samples, published (\d+) \((\d+) scenes\), superseded (\d+), "
        r"dropped (\d+); ([\d.]+) s of CPU",
        text,
    )
    if m:
        names = ("received", "published", "scenes", "superseded", "dropped")
        row["viewer"] = dict(zip(names, map(int, m.groups()[:5]), strict=True))
        row["viewer"]["cpu_s"] = float(m.group(6))
    if client:
        row["client"] = client
    summary = json.loads(stdout.strip().splitlines()[-1])
    row["completed"] = summary.get("completed")
    out.unlink()
    return row


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--duration", type=float, default=40.0, help="sim seconds per run (dt 0.02)")
    args = p.parse_args(argv)
    rows: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory(prefix="bench-view-") as d:
        tmp = Path(d)
        for k in range(args.repeats):
            order = CONFIGS[k % 3 :] + CONFIGS[: k % 3]
            for config in order:
                log(f"repeat {k + 1}/{args.repeats}: {config} (load {os.getloadavg()[0]:.2f})")
                row = one_run(config, args.duration, tmp, k)
                log(f"  {json.dumps(row)}")
                expected = round(args.duration / 0.02)
                if row["ticks"] != expected:
                    print(
                        f"WARNING: {config} repeat {k + 1}: the recording holds {row['ticks']} of {expected} ticks"
                    )
                rows.append(row)
    base = statistics.median(r["ticks_per_s"] for r in rows if r["config"] == "baseline")
    base_p99 = statistics.median(r["wait_p99_ms"] for r in rows if r["config"] == "baseline")
    base_cpu = statistics.median(r["cpu_ms_per_tick"] for r in rows if r["config"] == "baseline")
    print(f"paper-coverage, {args.duration:g} s sim ({rows[0]['ticks']} ticks) x {args.repeats} repeats")
    print(
        "| configuration | ticks/s median (min-max) | vs baseline | tick wait p50 / p99 ms | p99 vs baseline "
        "| CPU ms/tick, all processes (min-max) | vs baseline |"
    )
    print("|---|---|---|---|---|---|---|")
    for config in CONFIGS:
        mine = [r for r in rows if r["config"] == config]
        tps = [r["ticks_per_s"] for r in mine]
        cpu = [r["cpu_ms_per_tick"] for r in mine]
        p50 = statistics.median(r["wait_p50_ms"] for r in mine)
        p99 = statistics.median(r["wait_p99_ms"] for r in mine)
        print(
            f"| {config} | {statistics.median(tps):.0f} ({min(tps):.0f}-{max(tps):.0f}) | "
            f"{statistics.median(tps) / base:.2f} | {p50:.2f} / {p99:.2f} | {p99 / base_p99:.2f} | "
            f"{statistics.median(cpu):.2f} ({min(cpu):.2f}-{max(cpu):.2f}) | "
            f"{statistics.median(cpu) / base_cpu:.2f} |"
        )
    for r in rows:
        if "viewer" in r or "client" in r:
            print(f"  {r['config']}: viewer {r.get('viewer')}, client {r.get('client', '-')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
