"""This tree against a baseline tree, in the same run: the sweep engine's drone-steps/s and lockstep ticks/s.

Run ``python -m benchmarks.bench_engine --baseline DIR`` where DIR is a checkout of the baseline, e.g.
``git worktree add /tmp/base 51492ba``. Both trees run with this venv's packages, each in fresh
interpreters with ``PYTHONPATH`` set to its root (the baseline needs no file of this one). Repeats are
interleaved, this tree then the baseline (A B A B ...), so that a machine loaded by other work loads both
alike; the figures are medians [min, max] over ``--repeats``, and the ratios are taken repeat by repeat.

``--baseline`` may be given more than once (e.g. 51492ba and the last main): every tree is measured in each
repeat, and each baseline's ratio is taken against this tree's figure of the same repeat.

* **engine**: the standard sweep's ``paper`` and ``safe`` variants, one run per count (N = 3, 4, 6, 8, 10,
  12; seed ``--seed``; ``--duration`` s of sim each), and the sensing sweep's ``tracked`` variant at N = 12
  under the ``good`` and ``poor`` levels (trees without that sweep skip it), in-process
  (:func:`swarm_runtime.sweep.engine.run_lockstep`), after one untimed tick (a worker loads the compiled
  kernels once). Drone-steps per CPU-second of the process (``time.process_time``: per core, and less
  sensitive to other work than wall time) and per wall-second.
* **lockstep**: ``swarm run ring-12 --duration D`` with the recording (world, 12 agents), ``swarm run
  paper-coverage`` (N = 3, recording on), and the runtime benchmark's 12-drone grid (:mod:`benchmarks.runtime_scenario`); ticks/s = ticks / the summary's
  ``wall_time``, and the CPU per tick of all the run's processes (start-up taken out with a 1 s run).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
COUNTS = (3, 4, 6, 8, 10, 12)

# The engine workload, run in a fresh interpreter of either tree (only APIs both trees have). A tree
# without the sweep, the variant or the level prints {"skip": ...} (51492ba has no sensing sweep).
_ENGINE_WORKER = r"""
import dataclasses, json, sys, time
import osqp, scipy.sparse  # imported before timing: a sweep worker pays this once
from swarm_runtime.scenario import scenario_from_toml
from swarm_runtime.sweep.engine import run_lockstep
from swarm_runtime.sweep.spec import load_sweep
sweep_name, variant, level = sys.argv[1], sys.argv[2], sys.argv[3]
seed, duration, counts = int(sys.argv[4]), float(sys.argv[5]), json.loads(sys.argv[6])
try:
    sweep = load_sweep(sweep_name)
except Exception as exc:
    print(json.dumps({"skip": f"no sweep {sweep_name}: {exc}"}))
    sys.exit(0)
specs = [
    r for r in sweep.runs()
    if r.variant == variant and r.seed == seed and r.n in counts and getattr(r, "level", "") == level
]
if not specs:
    print(json.dumps({"skip": f"no {variant}/{level} runs"}))
    sys.exit(0)
# One untimed tick first: the kernels' compiled code is loaded (or compiled) once per worker process.
run_lockstep(dataclasses.replace(scenario_from_toml(specs[0].scenario_toml, "<bench>"), duration=0.02))
steps = 0
cpu0, wall0 = time.process_time(), time.perf_counter()
for spec in specs:
    scenario = dataclasses.replace(scenario_from_toml(spec.scenario_toml, "<bench>"), duration=duration)
    run = run_lockstep(scenario)
    steps += len(run.states) * spec.n
print(json.dumps({"steps": steps, "cpu": time.process_time() - cpu0, "wall": time.perf_counter() - wall0}))
"""

#: The engine workloads: name -> (sweep, variant, level, counts).
ENGINE_WORKLOADS = {
    "engine paper": ("standard", "paper", "", COUNTS),
    "engine safe": ("standard", "safe", "", COUNTS),
    "engine tracked-good N12": ("sensing", "tracked", "good", (12,)),
    "engine tracked-poor N12": ("sensing", "tracked", "poor", (12,)),
}


def _env(tree: Path) -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(tree), "PYTHONHASHSEED": "0"}


def engine_once(
    tree: Path, workload: tuple[str, str, str, tuple[int, ...]], seed: int, duration: float
) -> dict | None:
    """One in-process engine measurement; None when the tree has no such runs."""
    sweep, variant, level, counts = workload
    out = subprocess.run(
        [
            sys.executable,
            "-c",
            _ENGINE_WORKER,
            sweep,
            variant,
            level,
            str(seed),
            str(duration),
            json.dumps(list(counts)),
        ],
        env=_env(tree),
        cwd=tempfile.gettempdir(),
        capture_output=True,
        text=True,
        check=True,
        timeout=3600,
    )
    res = json.loads(out.stdout.strip().splitlines()[-1])
    if "skip" in res:
        return None
    return {"per_cpu": res["steps"] / res["cpu"], "per_wall": res["steps"] / res["wall"], **res}


def lockstep_once(tree: Path, scenario: str, duration: float | None) -> dict:
    """One ``swarm run`` and, for the CPU per tick without the processes' start-up, a 1 s run of the
    same scenario: CPU per tick is the difference of the two runs' CPU over the difference of ticks."""
    long = _lockstep_run(tree, scenario, duration)
    short = _lockstep_run(tree, scenario, 1.0)
    long["cpu_ms_tick"] = 1e3 * (long["cpu"] - short["cpu"]) / (long["ticks"] - short["ticks"])
    return long


def _lockstep_run(tree: Path, scenario: str, duration: float | None) -> dict:
    with tempfile.TemporaryDirectory(prefix="bench-engine-") as tmp:
        argv = [
            sys.executable,
            "-m",
            "swarm_runtime.cli",
            "run",
            scenario,
            "--json",
            "--out",
            f"{tmp}/run.mcap",
        ]
        if duration is not None:
            argv += ["--duration", str(duration)]
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        out = subprocess.run(argv, env=_env(tree), cwd=tmp, capture_output=True, text=True, timeout=3600)
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        if out.returncode != 0:
            raise RuntimeError(f"swarm run {scenario} ({tree}) exited {out.returncode}: {out.stderr[-800:]}")
        summary = json.loads(out.stdout.strip().splitlines()[-1])
    # CPU of the whole run (the CLI, world, agents: every process it waited for), start-up included.
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return {"ticks_s": summary["ticks"] / summary["wall_time"], "cpu": cpu, **summary}


def fmt(values: list[float], digits: str = ".0f") -> str:
    return f"{statistics.median(values):{digits}} [{min(values):{digits}}, {max(values):{digits}}]"


def load() -> str:
    return " ".join(f"{v:.1f}" for v in os.getloadavg())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--baseline",
        required=True,
        type=Path,
        action="append",
        help="root of a baseline checkout (repeatable: each is measured in the same interleaved run)",
    )
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--duration", type=float, default=20.0, help="sim time of each engine run, s")
    ap.add_argument("--seed", type=int, default=1, help="sweep seed of the engine runs")
    ap.add_argument(
        "--ring-duration", type=float, default=None, help="ring-12's sim time, s (default its 60)"
    )
    ap.add_argument("--grid-ticks", type=int, default=2000, help="ticks of the 12-drone grid run")
    ap.add_argument(
        "--skip",
        default="",
        help="comma-separated parts to skip (a part whose name contains one is skipped): engine, tracked, "
        "tracked-poor, ring, grid, paper-coverage",
    )
    ap.add_argument("--json", type=Path, help="also write every measurement here")
    args = ap.parse_args()
    trees = {"this": ROOT}
    for base in args.baseline:
        trees[base.resolve().name.removeprefix("base-")] = base.resolve()
    skip = set(filter(None, args.skip.split(",")))
    results: dict[str, dict[str, list[dict]]] = {}
    print(
        f"this tree {ROOT}, baselines {[str(t) for t in list(trees.values())[1:]]}; {args.repeats} repeats, "
        f"interleaved; cores {os.cpu_count()}; {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}"
    )

    with tempfile.TemporaryDirectory(prefix="bench-engine-grid-") as gdir:
        grid = Path(gdir) / "grid-12.toml"
        sys.path.insert(0, str(ROOT))
        from benchmarks.runtime_scenario import scenario_toml

        grid.write_text(scenario_toml(12, args.grid_ticks), encoding="utf-8")
        parts = []
        for name, workload in ENGINE_WORKLOADS.items():
            if any(token in name for token in skip):
                continue
            parts.append((name, lambda t, w=workload: engine_once(t, w, args.seed, args.duration)))
        if "ring" not in skip:
            parts.append(("ring-12 lockstep", lambda t: lockstep_once(t, "ring-12", args.ring_duration)))
        if "grid" not in skip:
            parts.append(("grid-12 lockstep", lambda t: lockstep_once(t, str(grid), None)))
        if "paper-coverage" not in skip:
            parts.append(("paper-coverage lockstep", lambda t: lockstep_once(t, "paper-coverage", None)))
        for rep in range(args.repeats):
            for name, once in parts:
                for label, tree in trees.items():
                    t0 = time.perf_counter()
                    res = once(tree)
                    if res is None:
                        continue
                    res["load"] = os.getloadavg()[0]
                    results.setdefault(name, {}).setdefault(label, []).append(res)
                    key = "per_cpu" if name.startswith("engine") else "ticks_s"
                    extra = f" {res['cpu_ms_tick']:.2f} CPU ms/tick" if "cpu_ms_tick" in res else ""
                    print(
                        f"[{rep + 1}/{args.repeats}] {name:24s} {label:8s} {res[key]:8.1f}{extra} "
                        f"({time.perf_counter() - t0:.0f} s, load {load()})",
                        flush=True,
                    )

    print(
        "\n| workload | tree | drone-steps / CPU-s | drone-steps / wall-s | this / tree (per CPU-s, same repeat) |"
    )
    print("|---|---|---|---|---|")
    for name in [n for n in results if n.startswith("engine")]:
        this = results[name]["this"]
        for label, rows in results[name].items():
            ratio = ""
            if label != "this":
                ratios = [a["per_cpu"] / b["per_cpu"] for a, b in zip(this, rows, strict=True)]
                wall = [a["per_wall"] / b["per_wall"] for a, b in zip(this, rows, strict=True)]
                ratio = f"x{fmt(ratios, '.2f')} (wall x{fmt(wall, '.2f')})"
            print(
                f"| {name} | {label} | {fmt([r['per_cpu'] for r in rows])} | "
                f"{fmt([r['per_wall'] for r in rows])} | {ratio} |"
            )
    print(
        "\n| workload | tree | ticks/s | this / tree | CPU ms / tick, all processes | tree / this (CPU per tick) |"
    )
    print("|---|---|---|---|---|---|")
    for name in [n for n in results if not n.startswith("engine")]:
        this = results[name]["this"]
        for label, rows in results[name].items():
            ratio = cpu_ratio = ""
            if label != "this":
                ratio = "x" + fmt(
                    [a["ticks_s"] / b["ticks_s"] for a, b in zip(this, rows, strict=True)], ".2f"
                )
                cpu_ratio = "x" + fmt(
                    [b["cpu_ms_tick"] / a["cpu_ms_tick"] for a, b in zip(this, rows, strict=True)], ".2f"
                )
            print(
                f"| {name} | {label} | {fmt([r['ticks_s'] for r in rows], '.1f')} | {ratio} "
                f"| {fmt([r['cpu_ms_tick'] for r in rows], '.2f')} | {cpu_ratio} |"
            )
    loads = [r["load"] for per in results.values() for rows in per.values() for r in rows]
    if loads:
        print(
            f"\nload average (1 min) over the measurements: {min(loads):.1f}-{max(loads):.1f} on {os.cpu_count()} cores"
        )
    if args.json:
        args.json.write_text(json.dumps(results, indent=1, default=str), encoding="utf-8")


if __name__ == "__main__":
    main()
