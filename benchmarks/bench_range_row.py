"""The cost per QP of the range row (issue 16): ``FovCbf.solve`` with ``range_row`` off (the baseline, the
paper's rows), on (safety-first), and on with the fewest-edges relaxation, on the same problems, same run.

Run ``python -m benchmarks.bench_range_row`` (3 repeats of 1500 solves per setting and size) or ``--quick``.

Problems are closed-loop sequences as on a drone at 50 Hz: neighbours inside the FOV, 1-5.8 m away (the
camera's range is 6 m), drifting at up to v_max while the drone applies the answer, u* a saturated heading
that turns slowly. Each setting gets its own persistent FovCbf per sequence (warm starts and hot starts as
in a run); the repeats are interleaved across the settings so that the machine's load falls on all alike.
Figures: per setting and size, p50 and p99 of the wall time of ``solve`` (microseconds) as the median over
the repeats with their spread (min-max), and the share of relaxed answers.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import time

import numpy as np

from benchmarks.bench_control import machine_info
from swarm_runtime.control.cbf import CbfParams, FovCbf

SETTINGS = {
    "off": CbfParams(),
    "range_row": CbfParams(range_row=True, detection_range=6.0),
    "range_row+fewest-edges": CbfParams(range_row=True, detection_range=6.0, relaxation="fewest-edges"),
}
NEIGHBOR_COUNTS = (1, 3, 5, 8)


def sequence(n: int, ticks: int, seed: int, p: CbfParams):
    """A closed-loop sequence's initial state: neighbour positions and headings, the goal and speed."""
    rng = np.random.default_rng(seed)
    half = math.radians(p.beta_deg) / 2.0
    pos = [
        (d * math.cos(b), d * math.sin(b))
        for b, d in zip(rng.uniform(-0.8 * half, 0.8 * half, n), rng.uniform(1.0, 5.8, n), strict=True)
    ]
    return rng, pos


def run_setting(params: CbfParams, n: int, ticks: int, seed: int) -> tuple[list[float], int]:
    """One closed-loop sequence under ``params``: the solve times (us) and the number of relaxed answers.
    The neighbours' motion is drawn from ``seed`` alone, so every setting sees the same neighbour paths
    (the drone's own answers differ, and with them the relative positions)."""
    rng, pos = sequence(n, ticks, seed, params)
    heads = rng.uniform(-math.pi, math.pi, n)
    goal, speed = rng.uniform(-math.pi, math.pi), rng.uniform(1.0, 3.0) * params.v_max
    noise = rng.normal(0.0, 0.1, (ticks, n))
    turns = rng.normal(0.0, 0.05, ticks)
    solver = FovCbf(params)
    dt, v = 0.02, params.v_max
    times, relaxed = [], 0
    for k in range(ticks):
        nb = [(j + 1, x, y) for j, (x, y) in enumerate(pos)]
        u_des = (speed * math.cos(goal), speed * math.sin(goal), 0.0)
        t0 = time.perf_counter_ns()
        res = solver.solve(nb, u_des)
        times.append((time.perf_counter_ns() - t0) / 1000.0)
        relaxed += res.status == "relaxed"
        vx, vy, om = res.u
        c, s = math.cos(-om * dt), math.sin(-om * dt)
        heads = heads + noise[k]
        moved = []
        for (x, y), a in zip(pos, heads, strict=True):
            x, y = x + (v * math.cos(a) - vx) * dt, y + (v * math.sin(a) - vy) * dt
            moved.append((c * x - s * y, s * x + c * y))
        pos = moved
        goal += turns[k]
    return times, relaxed


def run_independent(params: CbfParams, n: int, count: int, seed: int) -> tuple[list[float], int]:
    """Unrelated problems through one persistent instance, many infeasible (neighbours anywhere within
    +-55 deg and 0.45-5.9 m, u* up to 3 times the limits): what the relaxation costs."""
    rng = np.random.default_rng(seed)
    problems = []
    for _ in range(count):
        nb = []
        for j in range(n):
            b, d = math.radians(rng.uniform(-55, 55)), rng.uniform(0.45, 5.9)
            nb.append((j + 1, d * math.cos(b), d * math.sin(b)))
        problems.append((nb, tuple(rng.normal(size=3) * np.array([0.3, 0.3, 2.0]))))
    solver = FovCbf(params)
    times, relaxed = [], 0
    for nb, u_des in problems:
        t0 = time.perf_counter_ns()
        res = solver.solve(nb, u_des)
        times.append((time.perf_counter_ns() - t0) / 1000.0)
        relaxed += res.status == "relaxed"
    return times, relaxed


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="3 repeats of 300 solves")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    ticks = 300 if args.quick else 1500
    info = machine_info()
    print("machine:", "; ".join(f"{k}: {v}" for k, v in info.items()))
    print(f"{ticks} solves per setting, size and repeat; {args.repeats} repeats, interleaved\n")
    print(f"{'setting':<24} {'N':>2}  {'p50 us (spread)':>22}  {'p99 us (spread)':>24}  relaxed")
    for family, runner in (("closed-loop sequences", run_setting), ("independent problems", run_independent)):
        print(f"-- {family}")
        for n in NEIGHBOR_COUNTS:
            figures: dict[str, list[tuple[float, float, float]]] = {name: [] for name in SETTINGS}
            for r in range(args.repeats):
                for name, params in SETTINGS.items():
                    p = dataclasses.replace(params, max_neighbors=max(params.max_neighbors, 5))
                    times, relaxed = runner(p, n, ticks, 1000 * n + r)
                    figures[name].append(
                        (float(np.percentile(times, 50)), float(np.percentile(times, 99)), relaxed / ticks)
                    )
            for name, rows in figures.items():
                p50s, p99s = [f[0] for f in rows], [f[1] for f in rows]
                share = float(np.mean([f[2] for f in rows]))
                print(
                    f"{name:<24} {n:>2}  {np.median(p50s):7.1f} ({min(p50s):6.1f}-{max(p50s):6.1f})"
                    f"  {np.median(p99s):8.1f} ({min(p99s):7.1f}-{max(p99s):7.1f})  {100 * share:5.1f} %"
                )
            print()


if __name__ == "__main__":
    main()
