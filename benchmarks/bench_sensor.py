"""The sensor model's cost: a tick's detections with ``[sensor]`` against perfect sensing, and the sensing
metrics of one run.

Run ``python -m benchmarks.bench_sensor`` (N = 3 and 12, 1000 ticks, 5 repeats) or ``--quick`` (300 ticks,
3 repeats). Each repeat builds the sensing sweep's scenario of one start at each level (``perfect`` is the
baseline, measured in the same run) and times :func:`world_server.sensor.tick_detections` per tick, the
world's integration excluded; the drones fly a fixed arc so that neighbours come and go. Then
:func:`swarm_runtime.sweep.sensing.sensing_errors` is timed on a ``poor`` in-process run of N = 12.
Figures: median and p99 of the per-tick time over all repeats, and the spread of the repeats' medians.
"""

from __future__ import annotations

import argparse
import statistics
import time
import tomllib
from importlib import resources

import numpy as np

from swarm_runtime.sweep.sensing import sensing_errors
from swarm_runtime.sweep.spec import Sweep, sweep_from_map
from world_server.model import WorldModel
from world_server.sensor import SensorModel, tick_detections

LEVELS = ("perfect", "good", "poor")


def _sweep(counts: list[int], duration: float) -> Sweep:
    text = resources.files("swarm_runtime").joinpath("sweeps/sensing.toml").read_text(encoding="utf-8")
    data = tomllib.loads(text)
    data.update(variants={"safe": data["variants"]["safe"]}, seeds=1, counts=counts, duration=duration)
    return sweep_from_map(data)


def _tick_times(sweep: Sweep, n: int, level: str, ticks: int) -> list[float]:
    sc = sweep.scenario("safe", n, 0, level)
    model, sensor = WorldModel(sc), SensorModel.of(sc)
    arc = {i: (0.05, 0.0, 0.3 if i % 2 else -0.3) for i in model.ids}
    out = []
    for tick in range(ticks):
        t0 = time.perf_counter()
        tick_detections(model, sensor, tick, tick * sc.dt)
        out.append((time.perf_counter() - t0) * 1e6)
        model.step(arc)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args()
    ticks, repeats = (300, 3) if args.quick else (1000, 5)
    sweep = _sweep([3, 12], ticks * 0.02)
    print(f"tick_detections per tick, us ({ticks} ticks x {repeats} repeats; perfect = the baseline)")
    print(f"{'N':>3} {'level':8} {'p50':>8} {'p99':>8} {'repeat medians':>20} {'vs perfect':>11}")
    for n in (3, 12):
        base = None
        for level in LEVELS:
            runs = [_tick_times(sweep, n, level, ticks) for _ in range(repeats)]
            every = np.concatenate(runs)
            medians = sorted(statistics.median(r) for r in runs)
            p50 = float(np.median(every))
            base = p50 if base is None else base
            print(
                f"{n:>3} {level:8} {p50:8.1f} {np.percentile(every, 99):8.1f} "
                f"{medians[0]:9.1f}-{medians[-1]:<9.1f} {p50 - base:+10.1f}"
            )
    from swarm_runtime.sweep.engine import run_lockstep

    run = run_lockstep(_sweep([12], ticks * 0.02).scenario("safe", 12, 0, "poor"))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        sensing_errors(run, run.scenario)
        times.append(time.perf_counter() - t0)
    print(
        f"sensing_errors, N = 12, {ticks} ticks: median {statistics.median(times) * 1e3:.0f} ms "
        f"(spread {min(times) * 1e3:.0f}-{max(times) * 1e3:.0f} ms; the run itself took {run.wall_time:.1f} s)"
    )


if __name__ == "__main__":
    main()
