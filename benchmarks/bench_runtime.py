"""End-to-end runtime benchmark: `swarm run` of N drones, the new defaults beside the previous code, in one run.

Run ``python -m benchmarks.bench_runtime [--quick] [--repeat 3] [--ns 3,12,30] [--ticks 1500]``
(from the repository root; a full run takes ~8-10 minutes on a quiet 2-core machine, ``--quick`` ~3).

Every repeat measures, for each N, one ping-pong (``benchmarks.pingpong``: a router and a client, 200 B,
BLOCK) and then, back to back under the same load:

* ``old``: the code of ``--baseline`` (a git ref, default the commit before the in-world recording and
  grouped agents; extracted with ``git archive``, run with ``PYTHONPATH`` on it): its own ``swarm run``
  (separate recorder, one agent process per drone, callback agents);
* ``new``: this tree's ``swarm run`` with its defaults (the world records, one agent process per drone);
* ``new K=10`` at N >= 30: ``--drones-per-process 10``.

Then once: a realtime run of N=30 (``--realtime-seconds``, default 60 s) with the new defaults; or, with
``--realtime-ns 10,20,30,40 --realtime-configs new,grouped --realtime-repeat 3``, each of those (one
process per drone; 10 drones a process), to find which N each configuration holds in realtime.
``--no-lockstep`` runs only the realtime part. A realtime run's hovers are counted by cause
(``world_server.hover``): ``stall`` at the ticks at which the world itself was late by more than
``stale_after`` (the machine stalled: no agent could have flown), ``agent`` at the others (a slow agent).

Each run is a coverage scenario made on the fly (``benchmarks.runtime_scenario``), access control on, exactly as
a user runs it. Measured per run, from its recording and from /proc (``benchmarks.runtime_procs``):

* ticks/s: ``(ticks - 1) / (last - first world/state log_time)``;
* tick p50/p99 (lockstep): the world's ``wait_us`` (detections out to every command in), in ping-pong RTTs
  of the same repeat;
* CPU per tick of each process (world, recorder, agent processes: mean and sum) over the ticking window;
* lossless: one world/state per tick and exactly one detections and one cmd per drone per tick (realtime:
  detections and states; late ticks = a drone's cmd of tick k not in before state k; hover ticks).

Ratios new/old are taken per repeat (same load) and reported as median [min, max]. ``--profile`` samples a
by-hand run with py-spy (``benchmarks.runtime_profile``).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from collections import Counter, defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from benchmarks.pingpong import measure as pingpong_measure
from benchmarks.pingpong import percentile
from benchmarks.runtime_procs import KNOWN_ROLES, ProcSampler, cpu_seconds, system_busy
from benchmarks.runtime_profile import loadavg, log, print_profile, profile_run
from benchmarks.runtime_scenario import DT, scenario_toml

REPO = Path(__file__).resolve().parent.parent
#: The previous configuration: main before issue 10 (process recorder, callback-thread world and agents).
DEFAULT_BASELINE = "3e147bf"
DEFAULT_NS = (3, 12, 30)
QUICK_NS = (3, 12)
DEFAULT_TICKS = 2000
QUICK_TICKS = 1000
#: Lockstep targets, ticks/s (issue 10), by (N, configuration).
TARGETS = {(3, "new"): 800.0, (12, "new"): 220.0, (30, "new"): 70.0, (30, "new K=10"): 110.0}


@dataclass(frozen=True)
class Config:
    """One way of running: whose code, which extra `swarm run` arguments."""

    name: str
    baseline: bool = False
    args: tuple[str, ...] = ()


OLD = Config("old", baseline=True)
NEW = Config("new")
GROUPED = Config("new K=10", args=("--drones-per-process", "10"))


@dataclass
class RunResult:
    n: int
    config: str
    mode: str
    rep: int
    ticks_asked: int
    ok: bool = False
    error: str = ""
    load_before: str = ""
    ticks: int = 0
    ticks_per_s: float | None = None
    wait_p50_us: float | None = None
    wait_p99_us: float | None = None
    rtt_p50_us: float | None = None
    lossless: bool = False
    loss: str = ""
    late_frac: float | None = None
    hover_ticks: int = 0
    stall_hover_ticks: int = 0
    agent_hover_ticks: int = 0
    stalled_ticks: int = 0
    cpu_us_per_tick: dict[str, float] = field(default_factory=dict)
    machine_busy: float | None = None
    elapsed_s: float = 0.0


# ------------------------------------------------------------------------------------------ the code


def extract_baseline(ref: str, dest: Path) -> Path:
    """``git archive REF`` of this repository into ``dest`` (the previous code, run from there)."""
    dest.mkdir(parents=True, exist_ok=True)
    archive = subprocess.run(["git", "-C", str(REPO), "archive", ref], check=True, capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(dest)], input=archive, check=True)
    return dest


def env_for(config: Config, baseline: Path | None) -> dict[str, str]:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    env.pop("PYTHONPATH", None)
    # PYTHONPATH comes before the editable install's finder: the baseline's packages shadow this tree's.
    env["PYTHONPATH"] = str(baseline if config.baseline else REPO)
    return env


# ------------------------------------------------------------------------------------------ one run


def check_recording(rec, ticks: int, n: int, mode: str) -> tuple[bool, str, float | None]:
    """(lossless, what is missing, late fraction) from a recording."""
    states = rec.world_states()
    problems = []
    if [s.tick for s in states] != list(range(ticks)):
        problems.append(f"{len(states)} world states for {ticks} ticks")
    det = defaultdict(Counter)
    for i, rows in rec.detections().items():
        det[i].update(t for t, _ in rows)
    cmds = defaultdict(Counter)
    cmd_log: dict[tuple[int, int], int] = {}
    for m in rec.messages(kinds=["cmd"]):
        c = m.decode()
        i = int(m.topic.split("/")[-2])
        cmds[i][c.tick] += 1
        cmd_log.setdefault((i, c.tick), m.log_time_ns)
    every = {k: 1 for k in range(ticks)}
    bad_det = [i for i in range(n) if det.get(i) != every]
    if bad_det:
        problems.append(f"detections not one per tick for drones {bad_det[:5]}")
    late = None
    if mode == "lockstep":
        bad_cmd = [i for i in range(n) if cmds.get(i) != every]
        if bad_cmd:
            problems.append(f"cmds not one per tick for drones {bad_cmd[:5]}")
    else:
        state_log = {
            s.tick: m.log_time_ns for s, m in zip(states, rec.messages(kinds=["world_state"]), strict=False)
        }
        late_n = sum(1 for k, t in state_log.items() for i in range(n) if cmd_log.get((i, k), t + 1) > t)
        late = late_n / max(1, len(state_log) * n)
    rec_errors = rec.decode_errors
    if rec_errors:
        problems.append(f"{rec_errors} undecodable messages")
    return not problems, "; ".join(problems), late


def run_one(
    n: int, config: Config, ticks: int, mode: str, rep: int, workdir: Path, baseline: Path | None
) -> RunResult:
    """One `swarm run` of an N-drone scenario, sampled from /proc, read back from its recording."""
    from swarm_runtime.bag.recording import Recording

    res = RunResult(n, config.name, mode, rep, ticks)
    stem = f"n{n}-{config.name.replace(' ', '').replace('=', '')}-{mode}-{rep + 1}"
    toml = workdir / f"{stem}.toml"
    toml.write_text(scenario_toml(n, ticks, mode=mode), encoding="utf-8")
    mcap = workdir / f"{stem}.mcap"
    err_path = workdir / f"{stem}.stderr"
    res.load_before = loadavg()
    argv = [sys.executable, "-m", "swarm_runtime.cli", "run", str(toml), "--json", "--out", str(mcap)]
    t_start = time.monotonic()
    with open(err_path, "wb") as err:
        proc = subprocess.Popen(
            [*argv, *config.args],
            stdout=subprocess.PIPE,
            stderr=err,
            stdin=subprocess.DEVNULL,
            cwd=workdir,
            env=env_for(config, baseline),
        )
        sampler = ProcSampler(proc.pid)
        sampler.start()
        try:
            out, _ = proc.communicate(timeout=max(300.0, ticks / 10.0))
        except (subprocess.TimeoutExpired, KeyboardInterrupt) as exc:
            proc.send_signal(signal.SIGINT)  # swarm run stops its children in order
            out, _ = proc.communicate(timeout=60.0)
            if isinstance(exc, KeyboardInterrupt):
                raise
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
        res.error = (
            res.error or f"swarm run exited {proc.returncode}: {err_path.read_text(errors='replace')[-2000:]}"
        )
        if not mcap.exists():
            return res
    res.hover_ticks = sum((summary.get("hover_ticks") or {}).values())
    res.stall_hover_ticks = sum((summary.get("stall_hover_ticks") or {}).values())
    res.agent_hover_ticks = sum((summary.get("agent_hover_ticks") or {}).values())
    res.stalled_ticks = int(summary.get("stalled_ticks") or 0)
    rec = Recording.open(mcap)
    times = [m.log_time_ns for m in rec.messages(kinds=["world_state"])]
    states = rec.world_states()
    res.ticks = len(states)
    waits = [float(ws.extra["wait_us"]) for ws in states if "wait_us" in ws.extra]
    if waits and mode == "lockstep":
        res.wait_p50_us, res.wait_p99_us = percentile(waits, 50), percentile(waits, 99)
    res.lossless, res.loss, res.late_frac = check_recording(rec, ticks, n, mode)
    if len(times) >= 2:
        t0, t1 = min(times) / 1e9, max(times) / 1e9
        res.ticks_per_s = (len(times) - 1) / (t1 - t0) if t1 > t0 else None
        agents = []
        for tr in sampler.tracks.values():
            cs = cpu_seconds(tr.cpu, t0, t1)
            if cs is None:
                continue
            per_tick = cs / max(res.ticks - 1, 1) * 1e6
            if tr.role.startswith("agent"):
                agents.append(per_tick)
            elif tr.role in KNOWN_ROLES:
                res.cpu_us_per_tick[tr.role] = per_tick
        if agents:
            res.cpu_us_per_tick["agent process (mean)"] = sum(agents) / len(agents)
            res.cpu_us_per_tick["agents (sum)"] = sum(agents)
        res.machine_busy = system_busy(sampler.system, t0, t1)
    res.ok = proc.returncode == 0 and res.ticks == ticks and not res.error
    mcap.unlink(missing_ok=True)
    return res


# ------------------------------------------------------------------------------------------ report


def _f(v: float | None, fmt: str = "{:.0f}") -> str:
    return "-" if v is None else fmt.format(v)


def spread(values: list[float], fmt: str = "{:.0f}") -> str:
    """``median [min, max]`` of the values (``-`` when none)."""
    vs = [v for v in values if v is not None]
    if not vs:
        return "-"
    med = statistics.median(vs)
    return (
        f"{fmt.format(med)} [{fmt.format(min(vs))}, {fmt.format(max(vs))}]"
        if len(vs) > 1
        else fmt.format(med)
    )


def print_report(results: list[RunResult], args: argparse.Namespace) -> None:
    from rich.console import Console
    from rich.table import Table

    con = Console(highlight=False, width=200)
    lock = [r for r in results if r.mode == "lockstep"]
    groups: dict[tuple[int, str], list[RunResult]] = defaultdict(list)
    for r in lock:
        groups[(r.n, r.config)].append(r)
    t = Table(
        "N",
        "config",
        "ticks/s median [min, max]",
        "target",
        "tick p50 RTTs",
        "tick p99 RTTs",
        "CPU us/tick world",
        "recorder",
        "agent proc",
        "all agents",
        "lossless",
        "hover",
        title=f"Lockstep, {args.ticks} ticks, {args.repeat} repeat(s); RTT = ping-pong p50 of the same repeat",
        title_justify="left",
    )
    for (n, cfg), rs in groups.items():

        def c(k: str, rs: list[RunResult] = rs) -> str:
            return spread([r.cpu_us_per_tick.get(k) for r in rs])

        p50 = [r.wait_p50_us / r.rtt_p50_us for r in rs if r.wait_p50_us and r.rtt_p50_us]
        p99 = [r.wait_p99_us / r.rtt_p50_us for r in rs if r.wait_p99_us and r.rtt_p50_us]
        target = TARGETS.get((n, cfg))
        t.add_row(
            str(n),
            cfg,
            spread([r.ticks_per_s for r in rs]),
            _f(target),
            spread(p50, "{:.1f}"),
            spread(p99, "{:.1f}"),
            c("world"),
            c("recorder"),
            c("agent process (mean)"),
            c("agents (sum)"),
            "yes"
            if all(r.lossless for r in rs)
            else "NO: " + "; ".join(r.loss or r.error[:80] for r in rs if not r.lossless),
            str(sum(r.hover_ticks for r in rs)),
        )
    con.print(t)
    # Ratios against the same repeat's old run.
    by = {(r.n, r.config, r.rep): r for r in lock}
    print("Ratios against the same repeat's old run (median [min, max] over repeats):")
    for (n, cfg), rs in groups.items():
        if cfg == OLD.name:
            continue
        ratios, cpu = [], []
        for r in rs:
            old = by.get((n, OLD.name, r.rep))
            if old and old.ticks_per_s and r.ticks_per_s:
                ratios.append(r.ticks_per_s / old.ticks_per_s)
                a = sum(v for k, v in r.cpu_us_per_tick.items() if k != "agent process (mean)")
                b = sum(v for k, v in old.cpu_us_per_tick.items() if k != "agent process (mean)")
                if a and b:
                    cpu.append(a / b)
        print(
            f"  N={n:<3d} {cfg:9s} ticks/s new/old {spread(ratios, '{:.2f}')};"
            f"  CPU per tick, all processes, new/old {spread(cpu, '{:.2f}')}"
        )
    realtime: dict[tuple[int, str], list[RunResult]] = defaultdict(list)
    for r in results:
        if r.mode == "realtime":
            realtime[(r.n, r.config)].append(r)
    if realtime:
        rt = Table(
            "N",
            "config",
            "runs",
            "ticks/s",
            "late % of drone-ticks",
            "hover: slow agent",
            "hover: world stalled",
            "stalled ticks",
            "machine busy %",
            "load before",
            "holds",
            title=f"Realtime (target {1 / DT:.0f} ticks/s, late <= 1 %, no hover from a slow agent); "
            "per run, median [min, max]",
            title_justify="left",
        )
        for (n, cfg), rs in sorted(realtime.items()):
            holds = all(
                r.ok and r.agent_hover_ticks == 0 and r.late_frac is not None and r.late_frac <= 0.01
                for r in rs
            )
            rt.add_row(
                str(n),
                cfg,
                str(len(rs)),
                spread([r.ticks_per_s for r in rs], "{:.1f}"),
                spread([100 * r.late_frac for r in rs if r.late_frac is not None], "{:.2f}"),
                spread([r.agent_hover_ticks for r in rs]),
                spread([r.stall_hover_ticks for r in rs]),
                spread([r.stalled_ticks for r in rs]),
                spread([100 * r.machine_busy for r in rs if r.machine_busy is not None]),
                "; ".join(r.load_before for r in rs),
                "yes" if holds else "no",
            )
        con.print(rt)
    for r in results:
        if r.mode == "realtime":
            print(
                f"Realtime N={r.n} {r.config} #{r.rep + 1}: {r.ticks}/{r.ticks_asked} ticks, "
                f"{_f(r.ticks_per_s, '{:.1f}')} ticks/s (target {1 / DT:.0f}), late "
                f"{_f(r.late_frac and 100 * r.late_frac, '{:.2f}')} % of drone-ticks (target <= 1 %), hover ticks "
                f"{r.hover_ticks} ({r.agent_hover_ticks} slow agent, target 0; {r.stall_hover_ticks} world stalled "
                f"on {r.stalled_ticks} ticks), recording {'lossless' if r.lossless else 'LOST: ' + r.loss}; "
                "CPU us/tick " + ", ".join(f"{k} {v:.0f}" for k, v in r.cpu_us_per_tick.items())
            )
    bad = [r for r in results if not r.ok]
    for r in bad:
        print(f"  run N={r.n} {r.config} {r.mode} #{r.rep + 1} failed: {r.error[:300] or r.loss}")


# ------------------------------------------------------------------------------------------ main


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m benchmarks.bench_runtime", description=__doc__.split("\n\n")[0]
    )
    p.add_argument("--quick", action="store_true", help=f"{QUICK_TICKS} ticks, N = 3, 12, realtime N=12 10 s")
    p.add_argument("--ns", help="comma-separated drone counts (default 3,12,30)")
    p.add_argument("--ticks", type=int, help=f"lockstep ticks per run (default {DEFAULT_TICKS})")
    p.add_argument("--repeat", type=int, default=3, help="repeats (medians and spreads over them; default 3)")
    p.add_argument(
        "--baseline", default=DEFAULT_BASELINE, help="git ref of the previous code (default %(default)s)"
    )
    p.add_argument(
        "--realtime-seconds", type=float, help="realtime run length (default 60; --quick 10; 0: none)"
    )
    p.add_argument("--realtime-n", type=int, help="realtime drones (default 30; --quick 12)")
    p.add_argument("--realtime-ns", help="comma-separated realtime drone counts (default: --realtime-n)")
    p.add_argument(
        "--realtime-configs",
        default="new",
        help="comma-separated realtime configurations: new (one process per drone), grouped (10 a process)",
    )
    p.add_argument("--realtime-repeat", type=int, default=1, help="repeats of each realtime run (default 1)")
    p.add_argument("--no-lockstep", action="store_true", help="only the realtime runs")
    p.add_argument("--pingpong-count", type=int, default=2000, help="timed round trips of each ping-pong")
    p.add_argument("--profile", action="store_true", help="also profile the world and one agent with py-spy")
    p.add_argument("--profile-ns", default="3,12", help="drone counts to profile (default 3,12)")
    p.add_argument("--profile-seconds", type=float, default=6.0, help="py-spy sampling time per process")
    p.add_argument("--keep", metavar="DIR", help="keep scenarios and logs in DIR")
    p.add_argument("--json", metavar="FILE", help="also write every result as JSON")
    args = p.parse_args(argv)
    ns = tuple(int(x) for x in args.ns.split(",")) if args.ns else (QUICK_NS if args.quick else DEFAULT_NS)
    args.ticks = args.ticks or (QUICK_TICKS if args.quick else DEFAULT_TICKS)
    rt_s = args.realtime_seconds if args.realtime_seconds is not None else (10.0 if args.quick else 60.0)
    rt_n = args.realtime_n or (12 if args.quick else 30)
    rt_ns = tuple(int(x) for x in args.realtime_ns.split(",")) if args.realtime_ns else (rt_n,)
    by_name = {"new": NEW, "grouped": GROUPED}
    try:
        rt_configs = [by_name[c.strip()] for c in args.realtime_configs.split(",")]
    except KeyError as exc:
        p.error(f"--realtime-configs: unknown configuration {exc} (new, grouped)")
    tmp = tempfile.TemporaryDirectory(prefix="bench-runtime-")
    workdir = Path(args.keep) if args.keep else Path(tmp.name)
    workdir.mkdir(parents=True, exist_ok=True)
    baseline = extract_baseline(args.baseline, Path(tmp.name) / "baseline")
    log(f"baseline {args.baseline} extracted to {baseline}; load average {loadavg()}")
    results: list[RunResult] = []
    t_all = time.monotonic()
    for rep in range(0 if args.no_lockstep else args.repeat):
        for n in ns:
            pp = pingpong_measure(count=args.pingpong_count).get("recv", {})
            for cfg in (OLD, NEW, *((GROUPED,) if n >= 30 else ())):
                r = run_one(n, cfg, args.ticks, "lockstep", rep, workdir, baseline)
                r.rtt_p50_us = pp.get("p50_us")
                results.append(r)
                log(
                    f"[#{rep + 1} N={n} {cfg.name}] {_f(r.ticks_per_s)} ticks/s, p50 {_f(r.wait_p50_us)} us "
                    f"(RTT {_f(r.rtt_p50_us)} us), lossless {r.lossless}{'  ERROR ' + r.error[:200] if r.error else ''}"
                )
    for rep in range(args.realtime_repeat if rt_s > 0 else 0):
        for n in rt_ns:
            for cfg in rt_configs:
                r = run_one(n, cfg, round(rt_s / DT), "realtime", rep, workdir, baseline)
                results.append(r)
                log(
                    f"[#{rep + 1} realtime N={n} {cfg.name}] {_f(r.ticks_per_s, '{:.1f}')} ticks/s, late "
                    f"{_f(r.late_frac, '{:.4f}')}, hover {r.hover_ticks} ({r.agent_hover_ticks} agent, "
                    f"{r.stall_hover_ticks} stall on {r.stalled_ticks} ticks), lossless {r.lossless}, "
                    f"load {r.load_before}"
                )
    log(f"benchmark took {time.monotonic() - t_all:.0f} s")
    print_report(results, args)
    if args.profile:
        import shutil

        pyspy = shutil.which("py-spy") or str(Path(sys.executable).parent / "py-spy")
        if not Path(pyspy).exists():
            print("\nProfile skipped: py-spy is not installed (pip install py-spy).")
        else:
            pdir = workdir / "profiles"
            pdir.mkdir(exist_ok=True)
            for n in (int(x) for x in args.profile_ns.split(",")):
                print_profile(profile_run(n, args.profile_seconds, 250, pdir, pyspy))
    if args.json:
        Path(args.json).write_text(json.dumps([r.__dict__ for r in results], indent=2))
    tmp.cleanup()
    return 0 if all(r.ok and r.lossless for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
