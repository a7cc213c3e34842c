"""End-to-end runtime benchmark: N drones in lockstep through `swarm run`, against a plain Zenoh ping-pong.

Run ``python -m benchmarks.bench_runtime [--quick] [--ns 3,12,30] [--ticks 2000] [--profile]``.

For each N a coverage scenario is made on the fly (a room scaled with N, the drones on a grid 1.5 m
apart facing random directions), written to a temporary TOML and run as
``python -m swarm_runtime.cli run FILE --duration ticks*dt --json --out tmp.mcap`` (world, recorder and N
agents, access control on, exactly as a user runs it). Measured:

* ticks/s from the recording: ``(ticks - 1) / (last - first world/state log_time)``; the JSON summary's
  ``wall_time`` and ``real_time_factor`` beside it;
* tick latency p50/p99: the world's ``wait_us`` of every tick (from sending tick k's detections to having
  every command of tick k), read back from the recording's world/state ``extra`` map;
* memory: peak RSS (``VmHWM``) of every child of the ``swarm run`` process, from ``/proc`` while it runs;
* CPU: utime+stime of every child over the ticking window (interpolated from 0.1 s samples), per tick;
* a plain two-process Zenoh ping-pong RTT (``benchmarks.pingpong``: router echo, client timing, 200 B,
  BLOCK, 2000 round trips after 200 of warm-up), measured right before each N under the same load.

``--profile`` then runs N = 3 and 12 by hand (``swarm world`` as an open router with ``--wait-recorder``,
``swarm record``, ``swarm agent`` x N) and samples the world, agent 0 and the recorder with py-spy
(``--idle --threads``, wall clock), then splits each one's time per tick into phases. py-spy comes from
PyPI (``pip install py-spy``); without it the profile step says so and is skipped.

The machine may be busy with other work: the load average is printed before every run, and the CPU the
rest of the machine used during the run is reported beside it.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import linecache
import math
import os
import platform
import random
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter, defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from benchmarks.pingpong import measure as pingpong_measure
from benchmarks.pingpong import percentile

DT = 0.02
DEFAULT_NS = (3, 12, 30)
QUICK_NS = (3, 12)
DEFAULT_TICKS = 2000
QUICK_TICKS = 500
#: Minimum ticks/s per N.
TARGETS = {3: 700.0, 12: 150.0, 30: 50.0}
#: At N = 3 the tick p50 should be at most this many ping-pong RTT p50.
RTT_FACTOR = 3.0
GRID_SPACING = 1.5  # m between grid neighbours (>= 1 m, > safe_distance)
REPO = Path(__file__).resolve().parent.parent
CLK_TCK = os.sysconf("SC_CLK_TCK")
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


# ------------------------------------------------------------------------------------------ machine


def machine_info() -> dict[str, str]:
    """Platform, CPU model, cores, memory, load, library versions."""
    cpu = platform.processor() or "unknown"
    with contextlib.suppress(OSError), open("/proc/cpuinfo", encoding="utf-8") as fh:
        for line in fh:
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    mem = "?"
    with contextlib.suppress(OSError, ValueError, IndexError), open("/proc/meminfo", encoding="utf-8") as fh:
        for line in fh:
            if line.startswith("MemTotal"):
                mem = f"{int(line.split()[1]) / 1024 / 1024:.1f} GiB"
                break
    versions = {}
    for mod in ("zenoh", "osqp", "numpy", "msgpack", "mcap"):
        try:
            from importlib.metadata import version

            dist = {"zenoh": "eclipse-zenoh"}.get(mod, mod)
            versions[mod] = version(dist)
        except Exception:
            versions[mod] = "?"
    affinity = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return {
        "platform": platform.platform(),
        "cpu": cpu,
        "cores": f"{os.cpu_count()} (usable: {affinity})",
        "memory": mem,
        "python": sys.version.split()[0],
        "load avg at start (1/5/15 min)": loadavg(),
        **{f"{k}": v for k, v in versions.items()},
    }


# ------------------------------------------------------------------------------------------ scenarios


def make_scenario(n: int, ticks: int, dt: float = DT, seed: int = 0, spacing: float = GRID_SPACING):
    """A coverage scenario of ``n`` drones on a centred grid, random headings, in a room scaled with ``n``.

    The room is a square of side ``max(6, 2 * spacing * cols)`` m (``cols = ceil(sqrt(n))``): the grid takes
    its middle half, so coverage has room to spread. Returns a validated ``Scenario``.
    """
    from swarm_runtime.scenario import scenario_from_map

    rng = random.Random(1000 * seed + n)
    cols = math.ceil(math.sqrt(n))
    rows = math.ceil(n / cols)
    side = max(6.0, 2.0 * spacing * cols)
    x0 = side / 2 - spacing * (cols - 1) / 2
    y0 = side / 2 - spacing * (rows - 1) / 2
    drones = []
    for k in range(n):
        r, c = divmod(k, cols)
        theta = rng.uniform(-math.pi, math.pi)
        drones.append(
            {"id": k, "pose": [round(x0 + c * spacing, 6), round(y0 + r * spacing, 6), round(theta, 6)]}
        )
    data = {
        "name": f"bench-n{n}",
        "description": f"benchmark: {n} drones on a {cols}x{rows} grid ({spacing} m), random headings, coverage",
        "dt": dt,
        "duration": round(ticks * dt, 9),
        "seed": seed,
        "mode": "lockstep",
        "world": {
            "bounds": [[0.0, 0.0], [side, 0.0], [side, side], [0.0, side]],
            "detection_range": 6.0,
            "stale_after": 0.2,
            "agent_timeout": 2.0,
        },
        "task": {"kind": "coverage", "k_prop": 0.5, "sensing_radius": 3.0, "density": {"kind": "uniform"}},
        "drones": drones,
    }
    return scenario_from_map(data, source="<bench>")


# ------------------------------------------------------------------------------------------ /proc sampling


def _children(pid: int) -> set[int]:
    out: set[int] = set()
    try:
        for task in os.listdir(f"/proc/{pid}/task"):
            with contextlib.suppress(OSError), open(f"/proc/{pid}/task/{task}/children") as fh:
                out.update(int(x) for x in fh.read().split())
        return out
    except OSError:
        pass
    # No /proc/<pid>/task/<tid>/children: scan every process's PPID.
    for name in os.listdir("/proc"):
        if name.isdigit():
            with contextlib.suppress(OSError, IndexError, ValueError), open(f"/proc/{name}/stat") as fh:
                if int(fh.read().rsplit(")", 1)[1].split()[1]) == pid:
                    out.add(int(name))
    return out


def _cpu_ticks(pid: int) -> int | None:
    try:
        with open(f"/proc/{pid}/stat") as fh:
            rest = fh.read().rsplit(")", 1)[1].split()
        return int(rest[11]) + int(rest[12])  # utime + stime (fields 14, 15)
    except (OSError, IndexError, ValueError):
        return None


def _mem_kib(pid: int) -> dict[str, int]:
    out = {}
    try:
        with open(f"/proc/{pid}/status") as fh:
            for line in fh:
                if line.startswith(("VmRSS:", "VmHWM:")):
                    out[line.split(":")[0]] = int(line.split()[1])
    except (OSError, ValueError, IndexError):
        pass
    return out


def _system_cpu() -> tuple[int, int]:
    """(busy, total) jiffies of the whole machine."""
    with open("/proc/stat") as fh:
        vals = [int(v) for v in fh.readline().split()[1:]]
    idle = vals[3] + (vals[4] if len(vals) > 4 else 0)
    return sum(vals) - idle, sum(vals)


def _role(pid: int) -> str:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as fh:
            argv = fh.read().decode(errors="replace").split("\0")
    except OSError:
        return "?"
    joined = " ".join(argv)
    if "drone_agent" in joined or " agent " in f" {joined} ":
        with contextlib.suppress(ValueError, IndexError):
            return f"agent-{argv[argv.index('--id') + 1]}"
        return "agent"
    if "world_server" in joined or " world " in f" {joined} ":
        return "world"
    if "recorder" in joined or " record " in f" {joined} ":
        return "recorder"
    return argv[0] if argv else "?"


KNOWN_ROLES = ("agent", "world", "recorder")


@dataclass
class ProcTrack:
    role: str
    cpu: list[tuple[float, int]] = field(default_factory=list)  # (time.time(), jiffies)
    rss_kib: int = 0
    hwm_kib: int = 0
    threads: dict[str, list[tuple[float, int]]] = field(default_factory=dict)  # thread group -> cpu series


def _thread_cpu(pid: int) -> dict[str, int]:
    """CPU jiffies per thread group (the thread name without its trailing number) of one process."""
    out: Counter = Counter()
    try:
        tids = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return {}
    for tid in tids:
        try:
            with open(f"/proc/{pid}/task/{tid}/stat") as fh:
                text = fh.read()
        except OSError:
            continue
        name = text[text.index("(") + 1 : text.rindex(")")]
        rest = text.rsplit(")", 1)[1].split()
        group = "main (Python)" if tid == str(pid) else re.sub(r"[-_:]?\d+$", "", name) or name
        if group.startswith("python"):
            group = "pyo3 callback threads"
        out[group] += int(rest[11]) + int(rest[12])
    return dict(out)


class ProcSampler(threading.Thread):
    """Samples CPU (every ``interval`` s) and memory (every ``mem_every`` samples) of a process's children."""

    def __init__(
        self,
        root_pid: int | None = None,
        pids: dict[int, str] | None = None,
        interval: float = 0.1,
        mem_every: int = 5,
        per_thread: bool = False,
    ) -> None:
        super().__init__(daemon=True)
        self.per_thread = per_thread
        self.root_pid = root_pid
        self.interval = interval
        self.mem_every = mem_every
        self.tracks: dict[int, ProcTrack] = {p: ProcTrack(r) for p, r in (pids or {}).items()}
        self.system: list[tuple[float, int, int]] = []
        self._halt = threading.Event()

    def stop(self) -> None:
        self._halt.set()
        self.join(timeout=5.0)

    def run(self) -> None:
        k = 0
        while not self._halt.is_set():
            now = time.time()
            if self.root_pid is not None and k % 5 == 0:
                for pid in _children(self.root_pid):
                    if pid not in self.tracks:
                        self.tracks[pid] = ProcTrack(_role(pid))
            with contextlib.suppress(OSError, ValueError, IndexError):
                self.system.append((now, *_system_cpu()))
            for pid, tr in self.tracks.items():
                if not tr.role.startswith(KNOWN_ROLES):  # read before its exec, or not ours
                    tr.role = _role(pid)
                c = _cpu_ticks(pid)
                if c is None:
                    continue
                tr.cpu.append((now, c))
                if self.per_thread:
                    for group, jiffies in _thread_cpu(pid).items():
                        tr.threads.setdefault(group, []).append((now, jiffies))
                if k % self.mem_every == 0:
                    mem = _mem_kib(pid)
                    tr.rss_kib = mem.get("VmRSS", tr.rss_kib)
                    tr.hwm_kib = max(tr.hwm_kib, mem.get("VmHWM", 0), tr.rss_kib)
            k += 1
            self._halt.wait(self.interval)


def _interp(series: list[tuple[float, int]], t: float, slack: float = 0.5) -> float | None:
    """The series at time ``t``, linear between samples; held at its ends for up to ``slack`` s (a process
    that exits right after the last tick is sampled a little before it), else None."""
    if not series or t < series[0][0] - slack or t > series[-1][0] + slack:
        return None
    if t <= series[0][0]:
        return float(series[0][1])
    if t >= series[-1][0]:
        return float(series[-1][1])
    for (t0, v0), (t1, v1) in zip(series, series[1:], strict=False):
        if t0 <= t <= t1:
            return v0 + (v1 - v0) * ((t - t0) / (t1 - t0) if t1 > t0 else 0.0)
    return float(series[-1][1])


def cpu_seconds(series: list[tuple[float, int]], t0: float, t1: float) -> float | None:
    """CPU seconds a process used in [t0, t1] (wall, s), from its samples; None if not covered."""
    a, b = _interp(series, t0), _interp(series, t1)
    if a is None or b is None:
        return None
    return (b - a) / CLK_TCK


def system_busy(samples: list[tuple[float, int, int]], t0: float, t1: float) -> float | None:
    """Busy fraction of all cores in [t0, t1], from /proc/stat samples."""
    busy = _interp([(t, b) for t, b, _ in samples], t0), _interp([(t, b) for t, b, _ in samples], t1)
    total = _interp([(t, s) for t, _, s in samples], t0), _interp([(t, s) for t, _, s in samples], t1)
    if None in busy or None in total or total[1] == total[0]:
        return None
    return (busy[1] - busy[0]) / (total[1] - total[0])


# ------------------------------------------------------------------------------------------ one run


@dataclass
class RunResult:
    n: int
    ticks_asked: int
    rep: int = 0
    ok: bool = False
    error: str = ""
    load_before: str = ""
    ticks: int = 0
    ticks_per_s: float | None = None
    wall_time: float | None = None
    rtf: float | None = None
    wait_p50_us: float | None = None
    wait_p90_us: float | None = None
    wait_p99_us: float | None = None
    wait_max_us: float | None = None
    json_wait_p50_us: float | None = None
    qp_solve_p50_us: float | None = None
    qp_status: dict = field(default_factory=dict)
    hover_ticks: int = 0
    elapsed_s: float = 0.0  # the whole `swarm run`, start-up and shutdown included
    agent_hwm_mib: list[float] = field(default_factory=list)
    world_hwm_mib: float | None = None
    recorder_hwm_mib: float | None = None
    cpu_us_per_tick: dict[str, float] = field(
        default_factory=dict
    )  # world, recorder, agent (mean), agents (sum)
    machine_busy: float | None = None
    ours_busy: float | None = None  # of the machine's capacity, our children's share
    pingpong: dict = field(default_factory=dict)
    phases: dict = field(default_factory=dict)


def run_one(n: int, ticks: int, workdir: Path, keep: bool = False, rep: int = 0) -> RunResult:
    """One `swarm run` of an N-drone scenario, sampled from /proc, read back from its recording."""
    from swarm_runtime.recording import Recording

    res = RunResult(n, ticks, rep)
    sc = make_scenario(n, ticks)
    stem = f"bench-n{n}" + (f"-{rep + 1}" if rep else "")
    toml = workdir / f"{stem}.toml"
    toml.write_text(sc.to_toml(), encoding="utf-8")
    mcap = workdir / f"{stem}.mcap"
    err_path = workdir / f"{stem}.stderr"
    res.load_before = loadavg()
    log(
        f"[N={n}] load average before the run: {res.load_before}  (1/5/15 min; the machine may be busy with other work)"
    )
    argv = [
        sys.executable,
        "-m",
        "swarm_runtime.cli",
        "run",
        str(toml),
        "--duration",
        repr(ticks * DT),
        "--json",
        "--out",
        str(mcap),
    ]
    t_start = time.monotonic()
    with open(err_path, "wb") as err:
        proc = subprocess.Popen(
            argv, stdout=subprocess.PIPE, stderr=err, stdin=subprocess.DEVNULL, cwd=workdir
        )
        sampler = ProcSampler(proc.pid)
        sampler.start()
        try:
            out, _ = proc.communicate(timeout=max(300.0, ticks / 10.0))
        except subprocess.TimeoutExpired:
            proc.send_signal(signal.SIGINT)
            out, _ = proc.communicate(timeout=60.0)
            res.error = "timed out"
        finally:
            sampler.stop()
    res.elapsed_s = time.monotonic() - t_start
    summary: dict[str, Any] = {}
    for line in reversed(out.decode(errors="replace").splitlines()):
        if line.startswith("{"):
            with contextlib.suppress(ValueError):
                summary = json.loads(line)
                break
    if proc.returncode != 0 or not summary:
        tail = err_path.read_text(errors="replace")[-3000:]
        res.error = res.error or f"swarm run exited {proc.returncode}: {tail}"
        if not mcap.exists():
            return res
    res.wall_time = summary.get("wall_time")
    res.rtf = summary.get("real_time_factor")
    res.json_wait_p50_us = summary.get("tick_wait_us_p50")
    res.qp_solve_p50_us = summary.get("solve_us_p50")
    res.qp_status = summary.get("qp_status", {})
    res.hover_ticks = sum((summary.get("hover_ticks") or {}).values())

    rec = Recording.open(mcap)
    times = [m.log_time_ns for m in rec.messages(kinds=["world_state"])]
    states = rec.world_states()
    res.ticks = len(states)
    waits = [float(ws.extra["wait_us"]) for ws in states if "wait_us" in ws.extra]
    if waits:
        res.wait_p50_us = percentile(waits, 50)
        res.wait_p90_us = percentile(waits, 90)
        res.wait_p99_us = percentile(waits, 99)
        res.wait_max_us = max(waits)
    if len(times) >= 2:
        t0, t1 = min(times) / 1e9, max(times) / 1e9
        res.ticks_per_s = (len(times) - 1) / (t1 - t0) if t1 > t0 else None
        agents_cpu = []
        for tr in sampler.tracks.values():
            cs = cpu_seconds(tr.cpu, t0, t1)
            if cs is None:
                continue
            per_tick = cs / max(res.ticks - 1, 1) * 1e6
            if tr.role.startswith("agent"):
                agents_cpu.append(per_tick)
            elif tr.role in KNOWN_ROLES:
                res.cpu_us_per_tick[tr.role] = per_tick
            else:
                res.cpu_us_per_tick[f"other child ({tr.role or '?'})"] = per_tick
        if agents_cpu:
            res.cpu_us_per_tick["agent (mean)"] = sum(agents_cpu) / len(agents_cpu)
            res.cpu_us_per_tick["agents (sum)"] = sum(agents_cpu)
        res.machine_busy = system_busy(sampler.system, t0, t1)
        total_cpu = sum(v for k, v in res.cpu_us_per_tick.items() if k != "agent (mean)")
        if res.ticks_per_s:
            res.ours_busy = total_cpu * res.ticks_per_s / 1e6 / (os.cpu_count() or 1)
    for tr in sampler.tracks.values():
        mib = tr.hwm_kib / 1024.0
        if tr.role.startswith("agent"):
            res.agent_hwm_mib.append(mib)
        elif tr.role == "world":
            res.world_hwm_mib = mib
        elif tr.role == "recorder":
            res.recorder_hwm_mib = mib
    try:
        res.phases = phase_costs(mcap)
    except Exception as exc:  # noqa: BLE001 - a diagnostic; the run's figures stand without it
        log(f"[N={n}] phase costs failed: {exc!r}")
    res.ok = proc.returncode == 0 and res.ticks == ticks and not res.error
    if res.ticks != ticks and not res.error:
        res.error = f"recorded {res.ticks} world states, expected {ticks}"
    if not keep:
        with contextlib.suppress(OSError):
            mcap.unlink()
    return res


# ------------------------------------------------------------------------------------------ output


def _f(v: float | None, fmt: str = "{:.0f}") -> str:
    return "-" if v is None else fmt.format(v)


def verdicts(r: RunResult) -> list[str]:
    out = []
    target = TARGETS.get(r.n)
    if target is not None:
        ok = r.ticks_per_s is not None and r.ticks_per_s >= target
        out.append(f">= {target:.0f} ticks/s: {'MET' if ok else 'NOT MET'}")
    if r.n == 3:
        rtt = r.pingpong.get("callback", {}).get("p50_us")
        if rtt and r.wait_p50_us is not None:
            ok = r.wait_p50_us <= RTT_FACTOR * rtt
            out.append(
                f"p50 <= {RTT_FACTOR:.0f}x RTT ({RTT_FACTOR * rtt:.0f} us): {'MET' if ok else 'NOT MET'}"
            )
    return out


def print_report(info: dict[str, str], results: list[RunResult], args) -> None:
    try:
        from rich.console import Console
        from rich.table import Table
    except ImportError:  # pragma: no cover
        Console = None  # noqa: N806
    lines = [f"{k:32s} {v}" for k, v in info.items()]
    print("\n".join(["Machine:"] + ["  " + s for s in lines]))
    print(
        f"Runs: lockstep, dt = {DT}, {args.ticks} ticks per N; the machine may be loaded by other work "
        "(load average before each run, machine busy % during it)."
    )

    def label(r: RunResult) -> str:
        return f"{r.n} #{r.rep + 1}" if args.repeat > 1 else str(r.n)

    headers = [
        "N",
        "load before",
        "ticks",
        "ticks/s",
        "target",
        "RTF",
        "tick p50/p99 us",
        "ping RTT p50/p99 us",
        "p50/RTT",
        "met",
    ]
    rows = []
    for r in results:
        rtt = r.pingpong.get("callback", {})
        ratio = r.wait_p50_us / rtt["p50_us"] if rtt.get("p50_us") and r.wait_p50_us else None
        rows.append(
            [
                label(r),
                r.load_before,
                str(r.ticks),
                _f(r.ticks_per_s),
                _f(TARGETS.get(r.n)),
                _f(r.rtf, "{:.1f}x"),
                f"{_f(r.wait_p50_us)} / {_f(r.wait_p99_us)}",
                f"{_f(rtt.get('p50_us'))} / {_f(rtt.get('p99_us'))}",
                _f(ratio, "{:.1f}x"),
                "; ".join(verdicts(r)) + (f"  [error: {r.error[:200]}]" if r.error else ""),
            ]
        )
    headers2 = [
        "N",
        "machine busy",
        "ours",
        "agent RSS MiB mean/max",
        "world RSS",
        "recorder RSS",
        "CPU us/tick world",
        "recorder",
        "per agent",
        "all agents",
        "run+startup s",
        "QP p50 us",
        "QP relaxed",
        "hover",
    ]
    rows2 = []
    for r in results:
        c = r.cpu_us_per_tick
        a = r.agent_hwm_mib
        rows2.append(
            [
                label(r),
                _f(r.machine_busy and 100 * r.machine_busy, "{:.0f}%"),
                _f(r.ours_busy and 100 * r.ours_busy, "{:.0f}%"),
                f"{_f(sum(a) / len(a), '{:.1f}')} / {_f(max(a), '{:.1f}')}" if a else "-",
                _f(r.world_hwm_mib, "{:.1f}"),
                _f(r.recorder_hwm_mib, "{:.1f}"),
                _f(c.get("world")),
                _f(c.get("recorder")),
                _f(c.get("agent (mean)")),
                _f(c.get("agents (sum)")),
                f"{_f(r.wall_time, '{:.1f}')} / {r.elapsed_s:.1f}",
                _f(r.qp_solve_p50_us),
                _f(100 * r.qp_status.get("relaxed", 0) / max(1, sum(r.qp_status.values())), "{:.1f}%"),
                str(r.hover_ticks),
            ]
        )
    if Console is not None:
        con = Console(highlight=False, width=max(190, shutil.get_terminal_size((190, 40)).columns))
        for title, h, rr in (
            ("Lockstep throughput and latency", headers, rows),
            ("Resources (peak RSS = VmHWM; CPU over the ticking window)", headers2, rows2),
        ):
            t = Table(*h, title=title, title_justify="left")
            for row in rr:
                t.add_row(*row)
            con.print(t)
    else:  # pragma: no cover
        for h, rr in ((headers, rows), (headers2, rows2)):
            print(" | ".join(h))
            for row in rr:
                print(" | ".join(row))
    for r in results:
        if r.phases and r.rep == 0:
            print_phase_costs(r.phases)
    if args.repeat > 1:
        for n in dict.fromkeys(r.n for r in results):
            best = max((r for r in results if r.n == n), key=lambda r: r.ticks_per_s or 0.0)
            print(
                f"  best of {args.repeat} at N={n}: {_f(best.ticks_per_s)} ticks/s, tick p50 {_f(best.wait_p50_us)} us"
                f" ({'; '.join(verdicts(best))})"
            )
    for r in results:
        pp = r.pingpong
        if pp.get("recv"):
            print(
                f"  N={label(r)}: ping-pong before it: callback+Event p50 {pp['callback']['p50_us']:.0f} / p99 "
                f"{pp['callback']['p99_us']:.0f} us; recv() p50 {pp['recv']['p50_us']:.0f} / p99 "
                f"{pp['recv']['p99_us']:.0f} us; tick wait p90 {_f(r.wait_p90_us)} max {_f(r.wait_max_us)} us"
            )


# ------------------------------------------------------------------------------------------ phase costs


def _cpu_ns() -> int:
    return time.thread_time_ns()


def phase_costs(mcap: Path, max_agents: int = 3, max_ticks: int = 1000) -> dict[str, Any]:
    """CPU time of each phase of a tick, re-run in this process on a recording's own messages.

    Agent (for up to ``max_agents`` drones, their recorded detections in tick order, a fresh controller
    each, so the warm starts follow the run's): decode, task (coverage), CBF QP, encode. World (every
    recorded tick): detections geometry from the recorded poses, encode N detections, decode N cmds,
    encode world/state, integrate. ``thread_time_ns`` is this thread's CPU clock, so the figures do not
    count time the machine gave to other processes (cache and frequency effects of a loaded machine do
    remain). Zenoh's share (put, routing, receive threads) is not here: see the /proc thread CPU of
    ``--profile``. Returns ``{"agent": {phase: (p50_us, mean_us)}, "world": {...}, "n": N, "ticks": k}``.
    """
    from swarm_runtime import keys, messages
    from swarm_runtime.controller import DroneController
    from swarm_runtime.messages import Command, QpReport, WorldState
    from swarm_runtime.recording import Recording
    from swarm_runtime.scenario import scenario_from_toml
    from swarm_runtime.tasks import desired_input

    rec = Recording.open(mcap)
    scenario = scenario_from_toml(rec.scenario_toml or "", "<recording>")
    det_payloads: dict[int, list[bytes]] = defaultdict(list)
    cmd_payloads: dict[int, list[bytes]] = defaultdict(list)
    for m in rec.messages(kinds=["detections", "cmd"]):
        _, kind, i = keys.parse(m.topic)
        (det_payloads if kind == "detections" else cmd_payloads)[i].append(m.payload)

    def stats(xs: list[int]) -> tuple[float, float]:
        us = [x / 1000.0 for x in xs]
        return (percentile(us, 50), sum(us) / len(us)) if us else (float("nan"), float("nan"))

    agent: dict[str, list[int]] = defaultdict(list)
    for i in list(det_payloads)[:max_agents]:
        ctl = DroneController(scenario, i)
        dets = sorted(((messages.decode_detections(b).tick, b) for b in det_payloads[i]), key=lambda x: x[0])[
            :max_ticks
        ]
        for _, payload in dets:
            t0 = _cpu_ns()
            det = messages.decode_detections(payload)
            t1 = _cpu_ns()
            u_des = desired_input(ctl.task, det.pose, det.neighbors, ctl.bounds)
            t2 = _cpu_ns()
            res = ctl.cbf.solve(det.neighbors if ctl.cbf_enabled else (), u_des)
            t3 = _cpu_ns()
            out = messages.encode_cmd(
                Command(det.tick, det.t, res.u, u_des, QpReport(res.status, res.solve_us, res.used, res.h))
            )
            t4 = _cpu_ns()
            assert out
            agent["decode detections"].append(t1 - t0)
            agent["task: coverage"].append(t2 - t1)
            agent["CBF QP (FovCbf.solve)"].append(t3 - t2)
            agent["encode cmd"].append(t4 - t3)
            agent["total (Python, no Zenoh)"].append(t4 - t0)

    world: dict[str, list[int]] = defaultdict(list)
    try:
        from world_server.model import WorldModel
    except ImportError:  # pragma: no cover
        WorldModel = None  # noqa: N806
    states = rec.world_states()[:max_ticks]
    cmds_by_tick: dict[int, dict[int, tuple[float, float, float]]] = defaultdict(dict)
    cmd_bytes_by_tick: dict[int, list[bytes]] = defaultdict(list)
    for i, payloads in cmd_payloads.items():
        for b in payloads[:max_ticks]:
            c = messages.decode_cmd(b)
            cmds_by_tick[c.tick][i] = c.u
            cmd_bytes_by_tick[c.tick].append(b)
    if WorldModel is not None:
        model = WorldModel(scenario)
        for ws in states:
            for row in ws.poses:
                model.poses[int(row[0])] = (float(row[1]), float(row[2]), float(row[3]))
            t0 = _cpu_ns()
            seen = model.all_detections()
            t1 = _cpu_ns()
            for i in model.ids:
                messages.encode_detections(messages.Detections(ws.tick, ws.t, model.poses[i], tuple(seen[i])))
            t2 = _cpu_ns()
            for b in cmd_bytes_by_tick.get(ws.tick, ()):
                messages.decode_cmd(b)
            t3 = _cpu_ns()
            messages.encode_world_state(
                WorldState(
                    ws.tick, ws.t, tuple(model.pose_rows()), tuple(WorldModel.edges(seen)), dict(ws.extra)
                )
            )
            t4 = _cpu_ns()
            model.step(cmds_by_tick.get(ws.tick, {}))
            t5 = _cpu_ns()
            world["detections geometry"].append(t1 - t0)
            world["encode N detections"].append(t2 - t1)
            world["decode N cmds"].append(t3 - t2)
            world["build + encode world/state"].append(t4 - t3)
            world["integrate"].append(t5 - t4)
            world["total (Python, no Zenoh)"].append(t5 - t0)
    neigh = [
        len(messages.decode_detections(b).neighbors)
        for i in list(det_payloads)[:max_agents]
        for b in det_payloads[i][:max_ticks]
    ]
    return {
        "n": len(scenario.drones),
        "ticks": len(states),
        "mean_neighbors": sum(neigh) / len(neigh) if neigh else 0.0,
        "agent": {k: stats(v) for k, v in agent.items()},
        "world": {k: stats(v) for k, v in world.items()},
    }


def print_phase_costs(pc: dict[str, Any]) -> None:
    print(
        f"\nPhase CPU per tick, N={pc['n']} (re-run in-process on the recording, {pc['ticks']} ticks, "
        f"{pc['mean_neighbors']:.1f} detected neighbours per drone on average): p50 / mean us"
    )
    for who in ("agent", "world"):
        items = pc[who]
        if items:
            print(f"  {who:6s} " + "; ".join(f"{k} {a:.0f} / {b:.0f}" for k, (a, b) in items.items()))


# ------------------------------------------------------------------------------------------ profiling


def _agent_env() -> dict[str, str]:
    try:
        from swarm_runtime.transport import AGENT_RUNTIME_ENV

        return dict(AGENT_RUNTIME_ENV)
    except ImportError:  # pragma: no cover
        return dict(_AGENT_ENV_FALLBACK)


_FRAME = re.compile(r"^(?P<func>.*) \((?P<file>[^():]*):(?P<line>\d+)\)$")


def _parse_frame(frame: str) -> tuple[str, str, int]:
    m = _FRAME.match(frame)
    if not m:
        return frame, "", 0
    return m["func"], m["file"], int(m["line"])


def _source(file: str, line: int) -> str:
    for base in (REPO, *map(Path, sys.path)):
        p = Path(base) / file
        if p.is_file():
            return linecache.getline(str(p), line).strip()
    return ""


def load_raw(path: Path) -> dict[str, Counter]:
    """py-spy raw (collapsed) output -> {thread label: Counter(stack tuple -> samples)}."""
    threads: dict[str, Counter] = defaultdict(Counter)
    for line in path.read_text(errors="replace").splitlines():
        stack, _, count = line.rpartition(" ")
        if not stack or not count.isdigit():
            continue
        frames = stack.split(";")
        threads[frames[0]][tuple(frames[1:])] += int(count)
    return threads


def _classify(
    frames: tuple[str, ...],
    anchors: list[tuple[str, str, list[tuple[str, str]]]],
    put_label: str = "put (Zenoh call, GIL re-acquire included)",
) -> str | None:
    """Category of one stack, or None if none of the ``anchors`` is on it.

    ``anchors`` are ``(function suffix, category prefix, rules)``; the first of them (in list order) on the
    stack is used. ``rules`` map a function-name substring to a category; the first rule (in list order) that
    matches a frame under the anchor decides. A stack that ends in one of our own frames (a C/Rust call in
    progress) is named by that frame's source line: a ``.put(`` is Zenoh's put, a ``wait(`` a wait.
    A category that starts with ``idle`` or ``wait`` is not counted as busy.
    """
    parsed = [_parse_frame(f) for f in frames]
    names = [fn for fn, _, _ in parsed]
    found = next(  # the anchors in the order given: the most specific first
        ((k, a) for a in anchors for k, fn in enumerate(names) if fn.endswith(a[0])), None
    )
    if found is None:
        return None
    idx, (_, prefix, rules) = found
    below = names[idx + 1 :]
    for needle, cat in rules:  # in the order given: the most specific first
        if not needle or any(needle in fn for fn in below):
            return cat if cat.startswith(("idle", "wait")) else prefix + cat
    fn, file, line = parsed[-1]
    src = _source(file, line)
    if ".put(" in src:
        return prefix + put_label
    if "wait(" in src:
        return "wait: " + prefix + f"{fn.rsplit('.', 1)[-1]}"
    return prefix + f"other ({fn.rsplit('.', 1)[-1]} {Path(file).name}:{line})"


def _busy(cat: str) -> bool:
    return not cat.startswith(("idle", "wait"))


AGENT_RULES = [
    ("decode_detections", "decode detections (msgpack + checks)"),
    ("desired_input", "task: coverage (Voronoi cell, centroid)"),
    ("_PersistentQp.solve", "QP: OSQP update + ADMM solve"),
    ("certify_prepared", "QP: certified polish / hot start (exact KKT)"),
    ("solve_lp_prepared", "QP: relaxation LP (dual active set)"),
    ("solve_prepared", "QP: exact dual active-set fallback"),
    ("FovCbf.solve", "QP: rows, updates, Python glue"),
    ("encode_cmd", "encode cmd (msgpack)"),
    ("QpReport", "controller glue"),
    ("DroneController.step", "controller glue"),
]
WORLD_MAIN_RULES = [
    ("all_detections", "detections geometry (world_to_body, in_fov)"),
    ("encode_detections", "encode detections (msgpack)"),
    ("Condition.wait", "wait: for every cmd of the tick (agents + transport)"),
    ("_pending", "bookkeeping (_pending, hover lists)"),
    ("encode_world_state", "encode world/state (msgpack)"),
    ("pose_rows", "world/state build (poses, edges)"),
    ("edges", "world/state build (poses, edges)"),
    ("WorldModel.step", "integrate (frames.integrate_body_velocity)"),
    ("_progress", "progress status line"),
    ("emit_status", "progress status line"),
    ("__enter__", "lock acquire"),
]
WORLD_CB_RULES = [
    ("decode_cmd", "decode cmd (msgpack + checks)"),
    ("keys.parse", "key parse"),
    ("parse", "key parse"),
    ("notify", "notify the world thread"),
    ("__enter__", "lock acquire"),
]
RECORDER_RULES = [
    ("sample_publish_time_ns", "sample timestamp"),
    ("RecordingWriter.write", "MCAP write (mcap writer, zstd)"),
    ("write", "MCAP write (mcap writer, zstd)"),
    ("__enter__", "lock acquire"),
]


@dataclass
class ThreadProfile:
    label: str
    total: int
    cats: Counter


AGENT_ANCHORS = [
    ("Agent.take", "", [("", "idle: waiting for detections (Agent.take)")]),
    ("Agent.on_detections", "cb: ", AGENT_RULES),
    ("Agent.answer", "", AGENT_RULES),
    ("Agent.serve", "serve loop: ", []),
]
WORLD_ANCHORS = [
    ("WorldServer._run_lockstep", "", WORLD_MAIN_RULES),
    ("WorldServer._on_cmd", "cmd callback: ", WORLD_CB_RULES),
]
RECORDER_ANCHORS = [("Recorder.on_sample", "", RECORDER_RULES)]


def summarise_profile(raw: Path, role: str) -> list[ThreadProfile]:
    """Wall-clock samples per category for the threads of one process."""
    anchors = {"agent": AGENT_ANCHORS, "world": WORLD_ANCHORS, "recorder": RECORDER_ANCHORS}[role]
    threads = load_raw(raw)
    out = []
    for label, stacks in threads.items():
        total = sum(stacks.values())
        cats: Counter = Counter()
        for frames, cnt in stacks.items():
            cat = _classify(frames, anchors)
            if cat is None:
                fn = _parse_frame(frames[-1])[0] if frames else ""
                cat = "idle (no Python frame of ours: waiting in Zenoh/threading)"
                if fn.endswith(("Condition.wait", "Event.wait")):
                    cat = "idle (waiting for the end of the run)"
            cats[cat] += cnt
        out.append(ThreadProfile(label, total, cats))
    return out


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
    """A by-hand run of N drones (open router, recorder, N agents) sampled with py-spy; returns the summary."""
    from swarm_runtime.transport import free_tcp_endpoint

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
            "--wait-recorder",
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
        recorder = _spawn(
            [
                py,
                "-m",
                "swarm_runtime.cli",
                "record",
                "--connect",
                endpoint,
                "--run",
                run,
                "--out",
                str(outdir / f"prof-n{n}.mcap"),
            ],
            outdir / f"prof-n{n}-recorder.log",
        )
        procs.append(recorder)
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
        targets = {"world": world.pid, "agent-0": agents[0].pid, "recorder": recorder.pid}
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
        f"\nProfile N={res['n']}: by-hand run (open router, recorder, {res['n']} agents), py-spy {rate} Hz wall "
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
        for tp in sorted(threads, key=lambda t: -sum(c for k, c in t.cats.items() if _busy(k))):
            active = sum(c for k, c in tp.cats.items() if _busy(k))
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


# ------------------------------------------------------------------------------------------ main


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m benchmarks.bench_runtime", description=__doc__.split("\n\n")[0]
    )
    p.add_argument("--quick", action="store_true", help=f"{QUICK_TICKS} ticks, N = 3, 12 only")
    p.add_argument("--ns", help="comma-separated drone counts (default 3,12,30)")
    p.add_argument("--ticks", type=int, help=f"ticks per run (default {DEFAULT_TICKS})")
    p.add_argument(
        "--repeat", type=int, default=1, help="runs per N (the machine may be shared: compare the best)"
    )
    p.add_argument("--pingpong-count", type=int, default=2000, help="timed round trips of the ping-pong")
    p.add_argument("--profile", action="store_true", help="also profile the world and one agent with py-spy")
    p.add_argument("--profile-only", action="store_true", help="skip the benchmark, only profile")
    p.add_argument("--profile-ns", default="3,12", help="drone counts to profile (default 3,12)")
    p.add_argument("--profile-seconds", type=float, default=6.0, help="py-spy sampling time per process")
    p.add_argument("--profile-rate", type=int, default=250, help="py-spy samples per second")
    p.add_argument("--profile-native", action="store_true", help="py-spy --native (Rust/C frames too)")
    p.add_argument("--keep", metavar="DIR", help="keep scenarios, recordings, logs and profiles in DIR")
    p.add_argument("--json", metavar="FILE", help="also write every result as JSON")
    args = p.parse_args(argv)
    ns = tuple(int(x) for x in args.ns.split(",")) if args.ns else (QUICK_NS if args.quick else DEFAULT_NS)
    args.ticks = args.ticks or (QUICK_TICKS if args.quick else DEFAULT_TICKS)

    info = machine_info()
    tmp = tempfile.TemporaryDirectory(prefix="bench-runtime-")
    workdir = Path(args.keep) if args.keep else Path(tmp.name)
    workdir.mkdir(parents=True, exist_ok=True)
    results: list[RunResult] = []
    if not args.profile_only:
        for rep in range(args.repeat):
            for n in ns:
                log(f"[N={n}] ping-pong first (load {loadavg()})")
                try:
                    pp = pingpong_measure(count=args.pingpong_count)
                except Exception as exc:  # noqa: BLE001 - report and go on
                    log(f"[N={n}] ping-pong failed: {exc}")
                    pp = {}
                log(
                    f"[N={n}] {n} drones, {args.ticks} ticks"
                    + (f" (run {rep + 1}/{args.repeat})" if args.repeat > 1 else "")
                )
                r = run_one(n, args.ticks, workdir, keep=bool(args.keep), rep=rep)
                r.pingpong = pp
                results.append(r)
                log(
                    f"[N={n}] {_f(r.ticks_per_s)} ticks/s, tick p50 {_f(r.wait_p50_us)} us, "
                    f"p99 {_f(r.wait_p99_us)} us{'  ERROR: ' + r.error[:300] if r.error else ''}"
                )
        print_report(info, results, args)
    profiles = []
    if args.profile or args.profile_only:
        pyspy = shutil.which("py-spy") or str(Path(sys.executable).parent / "py-spy")
        if not Path(pyspy).exists():
            print("\nProfile skipped: py-spy is not installed (pip install py-spy).")
        else:
            pdir = workdir / "profiles"
            pdir.mkdir(exist_ok=True)
            for n in (int(x) for x in args.profile_ns.split(",")):
                try:
                    res = profile_run(
                        n, args.profile_seconds, args.profile_rate, pdir, pyspy, args.profile_native
                    )
                except Exception as exc:  # noqa: BLE001
                    print(f"\nProfile N={n} failed: {exc}")
                    continue
                profiles.append(res)
                print_profile(res)
            if args.keep:
                print(f"\npy-spy raw stacks (collapsed; speedscope or flamegraph.pl read them): {pdir}")
    if args.json:

        def plain(o):
            if isinstance(o, ThreadProfile):
                return {"thread": o.label, "total": o.total, "categories": dict(o.cats)}
            if hasattr(o, "__dataclass_fields__"):
                return {k: getattr(o, k) for k in o.__dataclass_fields__}
            return str(o)

        Path(args.json).write_text(
            json.dumps({"machine": info, "runs": results, "profiles": profiles}, default=plain, indent=2)
        )
    tmp.cleanup()
    return 0 if all(r.ok for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
