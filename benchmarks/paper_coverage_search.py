"""The search behind the built-in ``paper-coverage``: Figs. 9-10 as the paper tells them.

Run ``python -m benchmarks.paper_coverage_search [--out DIR] [--seeds K] [--workers W] [--write]``.

Starts like the paper's (sweep ``paper-coverage-search``): three drones in the 10 x 6 m room, each facing
the group's centroid, every drone seeing the other two; the paper's gains, no proximity sensor, uniform
relaxation, 120 s. A start is wanted when

* without the CBF two drones come closer than D (the paper's Fig. 9 crash), and
* with the CBF every initial edge is kept over the whole run (Fig. 10), and the formation turns
  counter-clockwise (every drone's signed angle about the formation's centroid > 0).

Three stages, all seeded (the same command gives the same figures):

1. **screen**: the sweep's starts without the CBF at a coarse step (dt = 0.1 s: five times fewer ticks,
   1 cm of flight a step), through the sweep machinery;
2. **refine**: random starts alone almost never crash (their drones spread apart), so from the
   ``--refine`` screened starts that lost the most edges a seeded hill climb perturbs the start
   (0.3 m, 0.15 rad; kept only if still feasible: ``starts.is_feasible``) to lower a cost that is zero
   exactly when both figures hold at the coarse step;
3. **verify**: every start the climb ended on, at the scenario's own dt = 0.02 s, with and without the CBF.

``--write`` writes the best verified start as ``swarm_runtime/scenarios/paper-coverage.toml``.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import dataclasses
import json
import math
import multiprocessing
import os
import signal
import time
from pathlib import Path

import numpy as np

from swarm_runtime.scenario import scenario_from_map, scenario_from_toml
from swarm_runtime.sweep.engine import run_lockstep
from swarm_runtime.sweep.metrics import formation_rotation
from swarm_runtime.sweep.runner import _worker_init, read_results, run_sweep
from swarm_runtime.sweep.spec import RunSpec, load_sweep
from swarm_runtime.sweep.starts import is_feasible

REPO = Path(__file__).resolve().parents[1]
TARGET = REPO / "swarm_runtime" / "scenarios" / "paper-coverage.toml"
#: Screening keeps the starts whose coarse no-CBF run comes within this of D, m (the coarse step is
#: 1 cm of flight at v_max; the margin covers the difference to the fine step).
SCREEN_MARGIN = 0.15


def _f(row: dict, key: str) -> float:
    return float(row[key]) if row.get(key) not in (None, "") else math.nan


def rank(rows: list[dict], safe_distance: float) -> list[dict]:
    """The starts that show both figures, best first (one merged dict per seed)."""
    by_seed: dict[int, dict[str, dict]] = {}
    for row in rows:
        if row["status"] == "ok":
            by_seed.setdefault(int(row["seed"]), {})[row["variant"]] = row
    found = []
    for seed, pair in by_seed.items():
        cbf, free = pair.get("cbf"), pair.get("no-cbf")
        if cbf is None or free is None:
            continue
        crash = _f(free, "min_distance_all") < safe_distance
        kept = int(cbf["edges_kept_run"]) == int(cbf["initial_edges"])
        if crash and kept:
            found.append(
                {
                    "seed": seed,
                    "ccw": _f(cbf, "rotation_min_deg") > 0.0,
                    "rotation_min_deg": _f(cbf, "rotation_min_deg"),
                    "rotation_mean_deg": _f(cbf, "rotation_deg"),
                    "rotation_max_deg": _f(cbf, "rotation_max_deg"),
                    "cbf_min_distance": _f(cbf, "min_distance_all"),
                    "no_cbf_min_distance": _f(free, "min_distance_all"),
                    "no_cbf_edges_kept": f"{free['edges_kept_run']}/{free['initial_edges']}",
                    "cbf_edges_kept": f"{cbf['edges_kept_run']}/{cbf['initial_edges']}",
                    "no_cbf_rotation_mean_deg": _f(free, "rotation_deg"),
                }
            )
    found.sort(key=lambda r: (not r["ccw"], -r["rotation_min_deg"], r["no_cbf_min_distance"]))
    return found


def write_scenario(source: Path, seed: int, figures: dict, path: Path) -> None:
    """Write the start verified in ``source`` as the built-in ``paper-coverage``, its figures as comments."""
    sc = scenario_from_toml(source.read_text(encoding="utf-8"), str(source))
    sc = dataclasses.replace(
        sc,
        name="paper-coverage",
        seed=0,
        description="Figs. 9-10: three drones facing each other cover the 10 x 6 m room; without the CBF two collide",
    )
    sc = scenario_from_toml(sc.to_toml(), "<paper-coverage>")
    header = [
        "# Paper Figs. 9-10, as the paper tells them: three drones that start facing each other, each seeing the",
        "# other two, run range-limited Voronoi coverage (eqs. 12-14) of the 10 x 6 m room with the paper's gains.",
        f"# Found by benchmarks/paper_coverage_search.py (sweep paper-coverage-search, start {seed} refined), 120 s:",
        f"#   with the CBF:    edges kept {figures['cbf_edges_kept']}, min distance {figures['cbf_min_distance']:.3f} m,",
        f"#                    formation rotation per drone {figures['rotation_min_deg']:.1f} .. "
        f"{figures['rotation_max_deg']:.1f} deg (mean {figures['rotation_mean_deg']:.1f}; > 0 = counter-clockwise)",
        f"#   with --no-cbf:   edges kept {figures['no_cbf_edges_kept']}, min distance "
        f"{figures['no_cbf_min_distance']:.3f} m < D = 0.5 m (Fig. 9's crash)",
        "# The symmetric start of earlier versions is paper-coverage-symmetric.",
    ]
    path.write_text("\n".join(header) + "\n" + sc.to_toml(), encoding="utf-8")


#: Perturbation scale of the hill climb: x, y (m), theta (rad).
STEP = np.array([0.3, 0.3, 0.15])
#: The closest approach without the CBF is counted from this sim time on (s): the start's own distance
#: (>= 1.5 D) must not hide an approach that comes later.
LATE_S = 30.0


def _scenario(sweep, variant: str, poses, dt: float):
    data = sweep._base_map(variant)
    data.update(
        name="candidate",
        seed=0,
        dt=dt,
        drones=[{"id": i, "pose": [float(v) for v in p]} for i, p in enumerate(poses)],
    )
    return scenario_from_map(data)


def _late_min_distance(run, since: float) -> float:
    best = math.inf
    for st in run.states:
        if st.t < since:
            continue
        p = [r[1:3] for r in st.poses]
        best = min(best, min(math.dist(p[a], p[b]) for a, b in ((0, 1), (0, 2), (1, 2))))
    return best


def cost(sweep, poses, dt: float) -> float:
    """Zero exactly when the start shows both figures at step ``dt``; lower is closer to that.

    Without the CBF: how far the closest approach after LATE_S stays above 0.9 D (a margin, so the fine
    step crashes too); then, only for a start that crashes, with the CBF: 1 per initial edge lost over
    the run, and 0.5 unless every drone turns counter-clockwise about the formation's centroid.
    """
    D = sweep.safe_distance
    free = run_lockstep(_scenario(sweep, "no-cbf", poses, dt))
    gap = max(0.0, _late_min_distance(free, LATE_S) - 0.9 * D)
    if gap > 0.0:
        return 10.0 + gap
    safe = run_lockstep(_scenario(sweep, "cbf", poses, dt))
    e0 = {tuple(e) for e in safe.states[0].edges}
    lost = {e for st in safe.states for e in e0 if tuple(e) not in {tuple(x) for x in st.edges}}
    ccw = all(a > 0.0 for a in formation_rotation(safe.states).values())
    return len(lost) + (0.0 if ccw else 0.5)


def refine(sweep, seed: int, poses, iterations: int, dt: float) -> tuple[np.ndarray, float, int]:
    """Seeded hill climb of :func:`cost` from ``poses``, at most ``iterations`` runs of feasible starts;
    stops at cost 0. Returns (poses, cost, runs)."""
    rng = np.random.default_rng([3, seed])
    x = np.array(poses, dtype=float)
    f = cost(sweep, x, dt)
    evals = 1
    attempts = 0
    while evals < iterations and attempts < 50 * iterations and f > 0.0:
        attempts += 1
        y = x + rng.normal(0.0, 1.0, x.shape) * STEP
        y[:, 2] = np.remainder(y[:, 2] + np.pi, 2 * np.pi) - np.pi
        if not is_feasible(y, sweep.starts):
            continue  # not a start like the paper's any more: not counted
        g = cost(sweep, y, dt)
        evals += 1
        if g < f:
            x, f = y, g
            print(f"  seed {seed}: cost {f:.3f} (run {evals})", flush=True)
    return x, f, evals


def _dot(row: dict, done: int, planned: int) -> None:
    print(f"\r{done}/{planned}", end="", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="sweeps/paper-coverage-search", help="sweep output directory")
    ap.add_argument("--seeds", type=int, help="override the number of seeds")
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--screen-dt", type=float, default=0.1, help="world step of screening and refining, s")
    ap.add_argument("--refine", type=int, default=4, help="screened starts to refine (in parallel)")
    ap.add_argument("--iterations", type=int, default=300, help="hill-climb runs per refined start")
    ap.add_argument("--reuse", action="store_true", help="rank an existing results.csv, do not run")
    ap.add_argument(
        "--reuse-screen", action="store_true", help="take stage 1 from an existing screen/results.csv"
    )
    ap.add_argument("--start", help="refine this start, JSON [[x, y, theta], ...], instead of screened ones")
    ap.add_argument("--write", action="store_true", help=f"write the best start to {TARGET.name}")
    args = ap.parse_args()
    sweep = load_sweep("paper-coverage-search")
    if args.seeds:
        sweep = dataclasses.replace(sweep, seeds=tuple(range(args.seeds)))
    out = Path(args.out)
    signal.signal(signal.SIGTERM, lambda *_: (_ for _ in ()).throw(KeyboardInterrupt()))
    if not args.reuse:
        t0 = time.perf_counter()
        coarse = dataclasses.replace(sweep, dt=args.screen_dt)
        if args.reuse_screen:
            screen_rows = read_results(out / "screen" / "results.csv")
        else:
            plan = [s for s in coarse.runs() if s.variant == "no-cbf"]
            screen_rows = run_sweep(
                coarse, out / "screen", workers=args.workers, specs=plan, on_row=_dot
            ).rows
        crashed = sum(1 for r in screen_rows if _f(r, "min_distance_all") < sweep.safe_distance)
        print(f"\nstage 1: {len(screen_rows)} starts screened at dt = {args.screen_dt} s, {crashed} crash")
        # The most blind starts (fewest initial edges kept without the CBF) are the ones to refine.
        order = sorted(screen_rows, key=lambda r: (int(r["edges_kept_run"]), _f(r, "min_distance_all")))
        picked = [int(r["seed"]) for r in order[: args.refine]]
        starts = {seed: [d.pose for d in sweep.scenario("cbf", 3, seed).drones] for seed in picked}
        if args.start:  # refine a given start instead, in --refine chains (chain k climbs with seed k)
            picked = list(range(args.refine))
            starts = dict.fromkeys(picked, json.loads(args.start))
        ctx = multiprocessing.get_context("spawn")
        with cf.ProcessPoolExecutor(
            max_workers=args.workers or os.cpu_count(), mp_context=ctx, initializer=_worker_init
        ) as pool:
            jobs = {
                seed: pool.submit(refine, coarse, seed, starts[seed], args.iterations, args.screen_dt)
                for seed in picked
            }
        specs = []
        for seed, job in jobs.items():
            poses, f, evals = job.result()
            print(f"stage 2: seed {seed}: cost {f:.3f} after {evals} runs")
            for variant in ("cbf", "no-cbf"):
                sc = _scenario(sweep, variant, poses, sweep.dt)
                specs.append(RunSpec(variant, 3, seed, sc.to_toml()))
        full = run_sweep(
            sweep,
            out / "full",
            workers=args.workers,
            specs=specs,
            on_row=_dot,
            scenarios_dir=out / "full" / "scenarios",
        )
        print(
            f"\nstage 3: {len(full.rows)} runs; {time.perf_counter() - t0:.0f} s in all (machine shared, under load)"
        )
    rows = read_results(out / "full" / "results.csv")
    found = rank(rows, sweep.safe_distance)
    seeds = len({r["seed"] for r in rows})
    print(
        f"{seeds} refined starts verified; {len(found)} show both figures; {sum(r['ccw'] for r in found)} turn CCW"
    )
    cols = (
        "seed",
        "ccw",
        "rotation_min_deg",
        "rotation_mean_deg",
        "rotation_max_deg",
        "cbf_edges_kept",
        "cbf_min_distance",
        "no_cbf_edges_kept",
        "no_cbf_min_distance",
    )
    print(" | ".join(cols))
    for r in found[:10]:
        print(" | ".join(f"{r[c]:.3f}" if isinstance(r[c], float) else str(r[c]) for c in cols))
    if args.write and found:
        seed = found[0]["seed"]
        write_scenario(out / "full" / "scenarios" / f"cbf-n3-s{seed}.toml", seed, found[0], TARGET)
        print(f"wrote {TARGET} (seed {found[0]['seed']})")


if __name__ == "__main__":
    main()
