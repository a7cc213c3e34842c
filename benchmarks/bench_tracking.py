"""Cost per QP of neighbour tracks and of the estimated neighbour model, against the paper's worst case.

Run ``python -m benchmarks.bench_tracking [--drones 8] [--duration 20] [--repeats 3] [--dropout 0.3]``.

The workload: one closed-loop coverage run (``--drones`` drones from a random connected start in the
paper's room, a 1 m proximity sensor, safety-first) records every drone's detections and u* per tick.
The same detection streams (and the same streams with each camera detection dropped with probability
``--dropout``, so that tracks are really used) are then fed, drone by drone, through four pipelines, each
with fresh instances per repeat, interleaved within a repeat so that the machine's load falls on all alike:

* ``worst-case``: ``FovCbf.solve`` on the detections (the paper);
* ``tracked``: ``NeighborInputs`` (tracks, radius, measurement bound) + ``FovCbf.solve_robust``, worst case;
* ``estimated``: the same with the velocity estimator (``neighbor_model = "estimated"``);
* ``inputs only``: the tracker and the estimator alone (``NeighborInputs.step``), no QP.

Per pipeline and stream: p50 / p99 of the wall time per call (microseconds, ``perf_counter_ns``) and of
the thread's CPU time per call (``thread_time_ns``: on a loaded machine the wall p99 measures preemption,
the CPU p99 does not), per repeat; printed as the median over repeats with the min-max spread. The
machine may be shared: the load average is printed.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import statistics
import time

import numpy as np

from swarm_runtime.control.cbf import CbfParams, FovCbf
from swarm_runtime.control.neighbor_inputs import NeighborInputs
from swarm_runtime.control.tracking import TrackingParams
from swarm_runtime.control.types import Detections
from swarm_runtime.scenario import load_scenario, scenario_from_map
from swarm_runtime.sweep.starts import StartSpec, random_start

TRACKING = TrackingParams(enabled=True, timeout=1.0, epsilon0=0.01, epsilon1=0.01)


def record_streams(drones: int, duration: float, seed: int):
    """One closed-loop run of the paper's controller: per drone, [(Detections, u_des), ...] by tick."""
    from world_server.model import WorldModel

    base = load_scenario("paper-coverage-symmetric").to_map()
    base["duration"] = duration
    base["world"]["proximity_range"] = 1.0
    base["cbf"]["relaxation"] = "safety-first"
    base["drones"] = [
        {"id": i, "pose": list(pose)} for i, pose in enumerate(random_start(drones, seed, StartSpec()))
    ]
    s = scenario_from_map(base)
    world = WorldModel(s)
    ctl = {i: s.drone_controller(i) for i in world.ids}
    streams: dict[int, list] = {i: [] for i in world.ids}
    for tick in range(s.ticks):
        seen, near = world.all_detections(), world.all_proximity()
        cmds = {}
        for i in world.ids:
            det = Detections(tick, tick * s.dt, world.poses[i], tuple(seen[i]), tuple(near[i]))
            cmd = ctl[i].step(det)
            streams[i].append((det, cmd.u_des))
            cmds[i] = cmd.u
        world.step(cmds)
    return s, streams


def with_dropouts(streams, p: float, seed: int):
    rng = np.random.default_rng(seed)
    out = {}
    for i, stream in streams.items():
        out[i] = [
            (dataclasses.replace(det, neighbors=tuple(n for n in det.neighbors if rng.random() >= p)), u)
            for det, u in stream
        ]
    return out


def _time(pipeline, params: CbfParams, dt: float, streams) -> tuple[list[int], list[int]]:
    """Per call: wall time (perf_counter) and this thread's CPU time (thread_time: what preemption on a
    loaded machine does not inflate), ns."""
    wall: list[int] = []
    cpu: list[int] = []
    clock, cpu_clock = time.perf_counter_ns, time.thread_time_ns
    for stream in streams.values():
        step = pipeline(params, dt)
        for det, u_des in stream:
            c0 = cpu_clock()
            t0 = clock()
            step(det, u_des)
            t1 = clock()
            cpu.append(cpu_clock() - c0)
            wall.append(t1 - t0)
    return wall, cpu


def worst_case(params: CbfParams, dt: float):
    cbf = FovCbf(params)
    return lambda det, u: cbf.solve(det.neighbors, u, det.proximity)


def _robust(estimated: bool, qp: bool):
    def make(params: CbfParams, dt: float):
        cbf = FovCbf(params, robust=True)
        ni = NeighborInputs(TRACKING, params.v_max, params.omega_max, dt, estimated=estimated)
        if not qp:
            return lambda det, u: ni.step(det, lambda inputs: [n for _, n in cbf.select_robust(inputs)])

        def choose(inputs):
            return [n for _, n in cbf.select_robust(inputs)]

        def step(det, u):  # as DroneController.step: only the neighbours that enter are estimated
            nb, prox = ni.step(det, choose)
            return cbf.solve_robust(nb, u, prox)

        return step

    return make


PIPELINES = {
    "worst-case": worst_case,
    "tracked": _robust(False, True),
    "estimated": _robust(True, True),
    "inputs only (tracks + estimator)": _robust(True, False),
}


def _pct(samples: list[int]) -> tuple[float, float]:
    a = np.array(samples) / 1000.0
    return float(np.percentile(a, 50)), float(np.percentile(a, 99))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--drones", type=int, default=8)
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--dropout", type=float, default=0.3)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args(argv)
    print(f"load avg (1/5/15 min): {' '.join(f'{v:.2f}' for v in os.getloadavg())}, cores: {os.cpu_count()}")
    s, perfect = record_streams(args.drones, args.duration, args.seed)
    params = dataclasses.replace(s.cbf, max_proximity=s.cbf.max_proximity)
    streams = {
        "perfect": perfect,
        f"dropout {args.dropout:g}": with_dropouts(perfect, args.dropout, args.seed),
    }
    calls = sum(len(v) for v in perfect.values())
    print(
        f"{args.drones} drones, {args.duration:g} s: {calls} calls per pipeline and stream, {args.repeats} repeats"
    )
    results: dict[tuple[str, str, str], list[tuple[float, float]]] = {}
    for _ in range(args.repeats):
        for sname, stream in streams.items():
            for pname, pipeline in PIPELINES.items():
                wall, cpu = _time(pipeline, params, s.dt, stream)
                results.setdefault(("wall", sname, pname), []).append(_pct(wall))
                results.setdefault(("cpu", sname, pname), []).append(_pct(cpu))
    for clock in ("wall", "cpu"):
        print(f"\n{clock} time per call")
        print(
            f"{'stream':<14} {'pipeline':<34} {'p50 us (spread)':>22} {'p99 us (spread)':>22} {'p50 vs worst':>13}"
        )
        for sname in streams:
            base = statistics.median(v[0] for v in results[(clock, sname, "worst-case")])
            for pname in PIPELINES:
                rows = results[(clock, sname, pname)]
                p50 = [v[0] for v in rows]
                p99 = [v[1] for v in rows]
                print(
                    f"{sname:<14} {pname:<34} "
                    f"{statistics.median(p50):8.1f} ({min(p50):6.1f}-{max(p50):6.1f}) "
                    f"{statistics.median(p99):8.1f} ({min(p99):6.1f}-{max(p99):6.1f}) "
                    f"{statistics.median(p50) / base:12.2f}x"
                )
    print(f"load avg after: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
