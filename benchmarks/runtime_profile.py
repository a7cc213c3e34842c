"""Where a tick's time goes: a py-spy profile of a by-hand run (``profile_run``), for
``benchmarks.bench_runtime --profile``. The stacks are labelled by :mod:`benchmarks.runtime_stacks`; the phase
CPU re-run on a recording is :mod:`benchmarks.runtime_phases`."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

from benchmarks.runtime_procs import ProcSampler, cpu_seconds
from benchmarks.runtime_scenario import make_scenario
from benchmarks.runtime_stacks import busy, summarise_profile

# The agents' Zenoh runtime, as `swarm run` sets it (transport.AGENT_RUNTIME_ENV); read from there if present.
_AGENT_ENV_FALLBACK = {
    "ZENOH_RUNTIME": "(rx: (handover: app), tx: (handover: app), acc: (handover: app), net: (handover: app), "
    "app: (worker_threads: 1))"
}


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def loadavg() -> str:
    try:
        return " ".join(f"{v:.2f}" for v in os.getloadavg())
    except OSError:
        return "n/a"


def _f(v: float | None, fmt: str = "{:.0f}") -> str:
    return "-" if v is None else fmt.format(v)


def _agent_env() -> dict[str, str]:
    try:
        from swarm_runtime.wire.transport import AGENT_RUNTIME_ENV

        return dict(AGENT_RUNTIME_ENV)
    except ImportError:  # pragma: no cover
        return dict(_AGENT_ENV_FALLBACK)


def _spawn(argv: list[str], log_path: Path, env_extra: dict[str, str] | None = None, stdout=None):
    env = {**os.environ, "PYTHONUNBUFFERED": "1", **(env_extra or {})}
    err = open(log_path, "wb")  # noqa: SIM115 - closed by the caller through proc.stderr_file
    proc = subprocess.Popen(
        argv,
        stdout=stdout if stdout is not None else subprocess.DEVNULL,
        stderr=err,
        stdin=subprocess.DEVNULL,
        env=env,
        start_new_session=True,
    )
    proc.stderr_file = err  # type: ignore[attr-defined]
    return proc


def profile_run(n: int, seconds: float, rate: int, outdir: Path, pyspy: str, native: bool = False) -> dict:
    """A by-hand run of N drones (open router recording the run, N agents) sampled with py-spy; returns
    the summary."""
    from swarm_runtime.wire.transport import free_tcp_endpoint

    sc = make_scenario(n, ticks=200_000)  # long enough: stopped by SIGTERM after the profile
    toml = outdir / f"prof-n{n}.toml"
    toml.write_text(sc.to_toml(), encoding="utf-8")
    endpoint = free_tcp_endpoint()
    run = f"prof-n{n}-{os.urandom(2).hex()}"
    py = sys.executable
    log(f"[profile N={n}] load average: {loadavg()}; world {endpoint} run {run}")
    events: list[tuple[float, dict]] = []
    started = threading.Event()
    world = _spawn(
        [
            py,
            "-m",
            "swarm_runtime.cli",
            "world",
            str(toml),
            "--listen",
            endpoint,
            "--run",
            run,
            "--record",
            str(outdir / f"prof-n{n}.mcap"),
        ],
        outdir / f"prof-n{n}-world.log",
        stdout=subprocess.PIPE,
    )

    def read_world() -> None:
        assert world.stdout is not None
        for raw in world.stdout:
            line = raw.decode(errors="replace")
            if line.startswith("@swarm "):
                with contextlib.suppress(ValueError):
                    ev = json.loads(line[7:])
                    events.append((time.monotonic(), ev))
                    if ev.get("event") == "started":
                        started.set()

    threading.Thread(target=read_world, daemon=True).start()
    procs = [world]
    result: dict[str, Any] = {"n": n, "endpoint": endpoint, "run": run}
    try:
        deadline = time.monotonic() + 30
        while not any(e.get("event") == "listening" for _, e in events):
            if time.monotonic() > deadline or world.poll() is not None:
                raise RuntimeError("the world did not start listening")
            time.sleep(0.05)
        agents = [
            _spawn(
                [py, "-m", "swarm_runtime.cli", "agent", "--id", str(i), "--connect", endpoint, "--run", run],
                outdir / f"prof-n{n}-agent-{i}.log",
                _agent_env(),
            )
            for i in sc.drone_ids
        ]
        procs += agents
        if not started.wait(90):
            raise RuntimeError("the world did not start ticking within 90 s")
        time.sleep(1.0)  # past the first ticks (imports, first solves, route setup)
        targets = {"world": world.pid, "agent-0": agents[0].pid}
        sampler = ProcSampler(pids={p: r for r, p in targets.items()}, interval=0.1, per_thread=True)
        sampler.start()
        spies = {}
        spy_logs = {}
        for role, pid in targets.items():
            spy_logs[role] = open(outdir / f"prof-n{n}-pyspy-{role}.log", "wb")  # noqa: SIM115
            spies[role] = subprocess.Popen(
                [
                    pyspy,
                    "record",
                    "--format",
                    "raw",
                    "--idle",
                    "--threads",
                    "--rate",
                    str(rate),
                    "--duration",
                    str(int(seconds)),
                    "-o",
                    str(outdir / f"prof-n{n}-{role}.txt"),
                    "--pid",
                    str(pid),
                    *(["--native"] if native else []),
                ],
                stdout=subprocess.DEVNULL,
                stderr=spy_logs[role],
            )
        t_w0, m0 = time.time(), time.monotonic()
        for sp in spies.values():
            sp.wait(timeout=seconds + 60)
        for fh in spy_logs.values():
            fh.close()
        t_w1, m1 = time.time(), time.monotonic()
        sampler.stop()
        ticks = [(t, e["tick"]) for t, e in events if e.get("event") == "tick"]
        inside = [(t, k) for t, k in ticks if m0 <= t <= m1]
        tick_rate = (
            (inside[-1][1] - inside[0][1]) / (inside[-1][0] - inside[0][0]) if len(inside) >= 2 else None
        )
        result.update(tick_rate=tick_rate, seconds=seconds, rate=rate, load=loadavg())
        cpu = {}
        for tr in sampler.tracks.values():
            cs = cpu_seconds(tr.cpu, t_w0 + 0.3, t_w1 - 0.3)
            if cs is not None and tick_rate:
                ticks_in = (t_w1 - t_w0 - 0.6) * tick_rate
                cpu[tr.role] = {"all": cs / ticks_in * 1e6}
                for group, series in tr.threads.items():
                    g = cpu_seconds(series, t_w0 + 0.3, t_w1 - 0.3)
                    if g:
                        cpu[tr.role][group] = g / ticks_in * 1e6
        result["cpu_us_per_tick"] = cpu
        result["profiles"] = {}
        for role in targets:
            raw = outdir / f"prof-n{n}-{role}.txt"
            if raw.exists():
                result["profiles"][role] = summarise_profile(raw, role.split("-")[0])
            else:
                result["profiles"][role] = []
                log(
                    f"[profile N={n}] py-spy wrote nothing for {role}: "
                    f"{(outdir / f'prof-n{n}-pyspy-{role}.log').read_text(errors='replace')[-500:]}"
                )
    finally:
        with contextlib.suppress(ProcessLookupError):
            world.send_signal(signal.SIGTERM)
        end = time.monotonic() + 15
        for p in procs:
            with contextlib.suppress(subprocess.TimeoutExpired):
                p.wait(timeout=max(0.1, end - time.monotonic()))
        for p in procs:
            if p.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    p.terminate()
                with contextlib.suppress(subprocess.TimeoutExpired):
                    p.wait(timeout=5)
            if p.poll() is None:
                p.kill()
                p.wait()
            p.stderr_file.close()
    return result


def print_profile(res: dict) -> None:
    rate, tick_rate = res["rate"], res.get("tick_rate")
    period = 1e6 / tick_rate if tick_rate else None
    print(
        f"\nProfile N={res['n']}: by-hand run (open router with --record, {res['n']} agents), py-spy {rate} Hz wall "
        f"clock for {res['seconds']:.0f} s, {_f(tick_rate)} ticks/s under the profiler "
        f"(tick period {_f(period)} us); load after {res['load']}"
    )
    cpu = res.get("cpu_us_per_tick", {})
    print("  CPU per tick from /proc (every thread, Zenoh's Rust threads included):")
    for role, groups in cpu.items():
        parts = sorted(((v, k) for k, v in groups.items() if k != "all"), reverse=True)
        print(
            f"    {role:9s} {groups['all']:6.0f} us = "
            + ", ".join(f"{k} {v:.0f}" for v, k in parts if v >= 1)
        )
    for role, threads in res["profiles"].items():
        for tp in sorted(threads, key=lambda t: -sum(c for k, c in t.cats.items() if busy(k))):
            active = sum(c for k, c in tp.cats.items() if busy(k))
            if all(k.startswith("idle") for k in tp.cats):
                continue
            print(
                f"  {role} / {tp.label}: busy {100 * active / tp.total:.0f}% of wall"
                + (f" = {active / tp.total * period:.0f} us per tick" if period else "")
            )
            small = 0
            for cat, cnt in tp.cats.most_common():
                if cnt / tp.total < 0.005:
                    small += cnt
                    continue
                us = f"{cnt / tp.total * period:7.0f} us/tick" if period else ""
                print(f"      {100 * cnt / tp.total:5.1f}%  {us}  {cat}")
            if small:
                us = f"{small / tp.total * period:7.0f} us/tick" if period else ""
                print(f"      {100 * small / tp.total:5.1f}%  {us}  (categories under 0.5% each)")
