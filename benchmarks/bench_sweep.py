"""Sweep throughput: the in-process engine against ``swarm run`` (distributed), and runs/s per worker.

Run ``python -m benchmarks.bench_sweep [--repeats 3] [--duration 5] [--seeds 2]``.

The workload is a small sweep made on the fly (N = 3 and 4, ``--seeds`` random starts each, the paper's
gains, ``--duration`` s of sim time, variant ``paper``). Measured in the same run, each over
``--repeats`` repeats (median and min-max spread printed):

* in-process vs distributed, one worker: runs/s of the whole sweep and the per-run wall p50 (a
  distributed run's wall includes starting N + 2 processes and reading the recording back);
* in-process with 1 and 2 workers: runs/s and runs/s per worker (twice the runs, ``--worker-duration``
  s each, so both workers stay busy and a worker's start-up is not what is measured). One worker runs
  in the sweep's own process; two are a ``spawn`` process pool.

The machine may be shared: the load average is printed before each measurement; compare the ratios.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

from swarm_runtime.sweep.runner import run_sweep
from swarm_runtime.sweep.spec import sweep_from_map


def _sweep(seeds: int, duration: float):
    return sweep_from_map(
        {
            "name": "bench",
            "base": "paper-coverage-symmetric",
            "counts": [3, 4],
            "seeds": seeds,
            "duration": duration,
            "variants": {"paper": {"world": {"proximity_range": 0.0}, "cbf": {"relaxation": "uniform"}}},
        }
    )


def _measure(sweep, *, workers: int, distributed: bool, repeats: int) -> dict:
    rates, walls = [], []
    for _ in range(repeats):
        with tempfile.TemporaryDirectory(prefix="bench-sweep-") as tmp:
            t0 = time.perf_counter()
            result = run_sweep(sweep, Path(tmp), workers=workers, distributed=distributed)
            elapsed = time.perf_counter() - t0
        assert result.failed == 0, [r["error"] for r in result.rows if r["status"] != "ok"]
        rates.append(len(result.rows) / elapsed)
        walls.append(statistics.median(float(r["wall_time"]) for r in result.rows))
    return {"rate": rates, "wall": walls}


def _fmt(values: list[float], unit: str = "") -> str:
    return f"{statistics.median(values):.3g}{unit} ({min(values):.3g}-{max(values):.3g})"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--duration", type=float, default=5.0)
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--worker-duration", type=float, default=20.0, help="sim time of the workers' runs, s")
    args = ap.parse_args()
    small = _sweep(args.seeds, args.duration)
    print(
        f"workload: {small.size} runs of {args.duration:g} s sim (N = 3, 4); {args.repeats} repeats; cores {os.cpu_count()}"
    )
    print(f"load average {os.getloadavg()[0]:.2f}")
    inproc = _measure(small, workers=1, distributed=False, repeats=args.repeats)
    print(f"load average {os.getloadavg()[0]:.2f}")
    dist = _measure(small, workers=1, distributed=True, repeats=args.repeats)
    print("\n| engine (1 worker) | runs/s | per-run wall p50 |")
    print("|---|---|---|")
    print(f"| in-process | {_fmt(inproc['rate'])} | {_fmt(inproc['wall'], ' s')} |")
    print(f"| distributed (`swarm run`) | {_fmt(dist['rate'])} | {_fmt(dist['wall'], ' s')} |")
    ratio = statistics.median(inproc["rate"]) / statistics.median(dist["rate"])
    print(f"in-process / distributed runs/s: {ratio:.1f}x")

    # Longer runs here: each worker is a fresh interpreter (spawn), whose start-up (numpy, scipy, osqp
    # imports) must not be what is measured.
    bigger = _sweep(2 * args.seeds, args.worker_duration)
    print(f"\nworkers: {bigger.size} runs of {args.worker_duration:g} s sim, in-process")
    rows = []
    for workers in (1, 2):
        print(f"load average {os.getloadavg()[0]:.2f}")
        m = _measure(bigger, workers=workers, distributed=False, repeats=args.repeats)
        rows.append((workers, m))
    print("\n| workers | runs/s | runs/s per worker | per-run wall p50 |")
    print("|---|---|---|---|")
    for workers, m in rows:
        per = [r / workers for r in m["rate"]]
        print(f"| {workers} | {_fmt(m['rate'])} | {_fmt(per)} | {_fmt(m['wall'], ' s')} |")
    speedup = statistics.median(rows[1][1]["rate"]) / statistics.median(rows[0][1]["rate"])
    print(f"2 workers / 1 worker: {speedup:.2f}x")


if __name__ == "__main__":
    main()
