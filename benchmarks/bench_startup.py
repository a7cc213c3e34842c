"""Start-up of a spawned agent or sweep worker: this tree against baselines, interleaved.

Run ``python -m benchmarks.bench_startup --baseline DIR [--baseline DIR2]``. Each repeat starts, for every
tree, a fresh interpreter (``PYTHONPATH`` at the tree's root, this venv) that imports what
``drone_agent.agent`` imports, builds drone 1's controller of ``paper-coverage-symmetric`` (with the
compiled kernels this loads them from the on-disk cache: ``kernels.warm_up`` in the controller's
constructor) and answers one detections message: the time from the interpreter's start to that first
command, which is what a spawned agent pays before its first tick, and what a sweep worker pays before
its first run. The process's wall time (``time.perf_counter`` around ``subprocess.run``) and its CPU
(``RUSAGE_CHILDREN``, the whole process: its exit too), and the CPU to the first command (the process's own
``RUSAGE_SELF`` then, printed by the worker). Medians [min, max] over ``--repeats``; the difference of wall and of CPU to each
baseline within each repeat (the trees run one after the other in every repeat, so a load spike hits all).
The kernels' cache must be warm (run the tests, or this benchmark once): a cold cache is a compile, see
``docs/explanation/compiled-kernels.md``.
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

_WORKER = r"""
import drone_agent.agent  # noqa: F401  everything the agent imports
from swarm_runtime.control.types import Detections
from swarm_runtime.scenario import load_scenario
sc = load_scenario("paper-coverage-symmetric")
ctl = sc.drone_controller(sc.drones[0].id)
ctl.step(Detections(0, 0.0, (2.0, 2.0, 0.0), ((2, 1.0, 0.5),)))
import resource
ru = resource.getrusage(resource.RUSAGE_SELF)
print(ru.ru_utime + ru.ru_stime)  # the CPU to the first command, without the interpreter's exit
"""


def once(tree: Path, no_jit: bool = False) -> tuple[float, float, float]:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    env.pop("SWARM_NO_JIT", None)
    if no_jit:  # the kernels as plain Python: numba never imported
        env["SWARM_NO_JIT"] = "1"
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-c", _WORKER],
        env=env,
        check=True,
        timeout=300,
        cwd="/",
        capture_output=True,
        text=True,
    )
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    ready_cpu = float(proc.stdout.strip().splitlines()[-1])
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime), ready_cpu


def fmt(values: list[float]) -> str:
    return f"{statistics.median(values):.3f} [{min(values):.3f}, {max(values):.3f}]"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", type=Path, action="append", default=[])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument(
        "--no-jit", action="store_true", help="also this tree with SWARM_NO_JIT=1 (numba's share of the cost)"
    )
    args = ap.parse_args()
    trees = {
        "this": (ROOT, False),
        **{b.resolve().name.removeprefix("base-"): (b.resolve(), False) for b in args.baseline},
    }
    if args.no_jit:
        trees["this-nojit"] = (ROOT, True)
    print(f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, load {os.getloadavg()}")
    for tree, no_jit in trees.values():  # every tree's kernel cache warm (each tree caches in its own
        once(tree, no_jit)  # __pycache__: a first run there compiles), the files in the page cache
    rows: dict[str, list[tuple[float, float, float]]] = {label: [] for label in trees}
    for rep in range(args.repeats):
        for label, (tree, no_jit) in trees.items():
            rows[label].append(once(tree, no_jit))
            wall, cpu, ready = rows[label][-1]
            print(
                f"[{rep + 1}/{args.repeats}] {label:10s} wall {wall:.3f} s cpu {cpu:.3f} s to ready {ready:.3f} s"
            )
    print(
        "\n| tree | process wall s | process CPU s | CPU to first command s "
        "| this - tree: wall s | process CPU s | CPU to first command s |"
    )
    print("|---|---|---|---|---|---|---|")
    for label, vals in rows.items():
        diffs = ["", "", ""]
        if label != "this":
            diffs = [fmt([a[i] - b[i] for a, b in zip(rows["this"], vals, strict=True)]) for i in range(3)]
        cells = [fmt([v[i] for v in vals]) for i in range(3)]
        print(f"| {label} | {' | '.join(cells)} | {' | '.join(diffs)} |")
    print(f"\nload average at the end: {os.getloadavg()}")


if __name__ == "__main__":
    main()
