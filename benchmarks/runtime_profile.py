"""Where a tick's time goes: phase CPU re-run on a recording (``phase_costs``) and a py-spy profile of a
by-hand run (``profile_run``), for ``benchmarks.bench_runtime --profile``."""

from __future__ import annotations

import contextlib
import json
import linecache
import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections import Counter, defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from benchmarks.pingpong import percentile
from benchmarks.runtime_procs import ProcSampler, cpu_seconds
from benchmarks.runtime_scenario import make_scenario

REPO = Path(__file__).resolve().parent.parent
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
    from swarm_runtime.bag.recording import Recording
    from swarm_runtime.control.tasks import desired_input
    from swarm_runtime.scenario import scenario_from_toml
    from swarm_runtime.wire import keys, messages
    from swarm_runtime.wire.messages import Command, QpReport, WorldState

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
        ctl = scenario.drone_controller(i)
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
        from swarm_runtime.wire.transport import AGENT_RUNTIME_ENV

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
    if "wait(" in src or ".recv()" in src:
        return "wait: " + prefix + f"{fn.rsplit('.', 1)[-1]} ({src.strip()[:40]})"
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
    ("decode_cmd", "decode cmd (msgpack + checks)"),
    ("keys.parse", "cmd key parse"),
    ("sample_publish_time_ns", "cmd sample timestamp"),
    ("QueuedWriter.put", "queue samples for the recording"),
    ("QueuedWriter.kick", "queue samples for the recording"),
    ("_handle_cmd", "apply cmd (bookkeeping)"),
    ("_pending", "bookkeeping (_pending, hover lists)"),
    ("encode_world_state", "encode world/state (msgpack)"),
    ("pose_rows", "world/state build (poses, edges)"),
    ("edges", "world/state build (poses, edges)"),
    ("WorldModel.step", "integrate (frames.integrate_body_velocity)"),
    ("_progress", "progress status line"),
    ("emit_status", "progress status line"),
    ("__enter__", "lock acquire"),
]
WORLD_LIVELINESS_RULES = [
    ("QueuedWriter.put", "queue liveliness sample"),
    ("_wake", "wake the main loop"),
]
WRITER_RULES = [
    ("RecordingWriter.write", "MCAP write (mcap writer, zstd)"),
    ("RecordingWriter.flush", "MCAP chunk flush"),
    ("Event.wait", "idle: writer waiting for samples"),
]
RECORDER_RULES = [
    ("sample_publish_time_ns", "sample timestamp"),
    ("QueuedWriter.put", "queue the sample"),
]


@dataclass
class ThreadProfile:
    label: str
    total: int
    cats: Counter


AGENT_ANCHORS = [
    # lockstep: the controller runs in the subscriber callback on Zenoh's own thread
    ("Agent.on_detections", "cb: ", AGENT_RULES),
    # realtime: a drone thread blocks in the RingChannel
    ("Agent.serve_ring", "ring: ", [("", "idle: waiting for detections (RingChannel.recv)")]),
]
WORLD_ANCHORS = [
    # The main thread: _collect_lockstep's FifoChannel.recv is where it waits for the agents.
    ("WorldServer._collect_lockstep", "main: ", WORLD_MAIN_RULES),
    ("WorldServer._run_ticks", "main: ", WORLD_MAIN_RULES),
    ("WorldServer._on_liveliness", "liveliness callback: ", WORLD_LIVELINESS_RULES),
    ("WorldServer._watchdog", "", [("", "idle: watchdog")]),
    ("QueuedWriter._write_loop", "recording writer: ", WRITER_RULES),
]
RECORDER_ANCHORS = [
    ("Recorder.on_sample", "cb: ", RECORDER_RULES),
    ("QueuedWriter._write_loop", "writer: ", WRITER_RULES),
]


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
