"""Start-up of a spawned agent or sweep worker: this tree against baselines, interleaved.

Run ``python -m benchmarks.bench_startup --baseline DIR [--baseline DIR2]``. Each repeat starts, for every
tree, a fresh interpreter (``PYTHONPATH`` at the tree's root, this venv) that imports what
``drone_agent.agent`` imports, builds drone 1's controller of ``paper-coverage-symmetric`` (with the
compiled kernels this loads them from the on-disk cache: ``kernels.warm_up`` in the controller's
constructor) and answers one detections message: the time from the interpreter's start to that first
command, which is what a spawned agent pays before its first tick, and what a sweep worker pays before
its first run. The process's wall time (``time.perf_counter`` around ``subprocess.run``) and its CPU
(``RUSAGE_CHILDREN``). Medians [min, max] over ``--repeats``; the difference of wall and of CPU to each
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
"""


def once(tree: Path, no_jit: bool = False) -> tuple[float, float]:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    env.pop("SWARM_NO_JIT", None)
    if no_jit:  # the kernels as plain Python: numba never imported
        env["SWARM_NO_JIT"] = "1"
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", _WORKER], env=env, check=True, timeout=300, cwd="/")
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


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
    rows: dict[str, list[tuple[float, float]]] = {label: [] for label in trees}
    for rep in range(args.repeats):
        for label, (tree, no_jit) in trees.items():
            rows[label].append(once(tree, no_jit))
            print(
                f"[{rep + 1}/{args.repeats}] {label:8s} wall {rows[label][-1][0]:.3f} s cpu {rows[label][-1][1]:.3f} s"
            )
    print(
        "\n| tree | start to first command, wall s | CPU s "
        "| this - tree, wall s (same repeat) | this - tree, CPU s (same repeat) |"
    )
    print("|---|---|---|---|---|")
    for label, vals in rows.items():
        dwall = dcpu = ""
        if label != "this":
            dwall = fmt([a[0] - b[0] for a, b in zip(rows["this"], vals, strict=True)])
            dcpu = fmt([a[1] - b[1] for a, b in zip(rows["this"], vals, strict=True)])
        print(f"| {label} | {fmt([v[0] for v in vals])} | {fmt([v[1] for v in vals])} | {dwall} | {dcpu} |")
    print(f"\nload average at the end: {os.getloadavg()}")


if __name__ == "__main__":
    main()
