"""The search behind the built-in ``paper-coverage``: Figs. 9-10 as the paper tells them.

Run ``python -m benchmarks.paper_coverage_search [--out DIR] [--seeds K] [--workers W] [--write]``.

It runs the built-in sweep ``paper-coverage-search`` (three drones close together, each facing the
group's centroid, complete detection graph; the paper's room, gains, no proximity sensor, uniform
relaxation, 120 s) through the sweep machinery in two stages: every start without the CBF at a coarse
step (dt = 0.1 s, five times fewer ticks) to screen, then the starts that came close at the scenario's
own dt = 0.02 s, with and without the CBF. It keeps the starts where

* without the CBF two drones come closer than D (the paper's Fig. 9 crash), and
* with the CBF every initial edge is kept over the whole run (Fig. 10),

and ranks them: first those whose formation turns counter-clockwise with every drone (each drone's signed
angle about the formation's centroid > 0, as the paper's drones circle), by the least of those angles,
then by the closest approach without the CBF. ``--write`` writes the best start as
``swarm_runtime/scenarios/paper-coverage.toml``. Everything is reproducible: the starts come from their
seeds (``swarm_runtime.starts``) and every run is a lockstep run.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import signal
import time
from pathlib import Path

from swarm_runtime.scenario import scenario_from_toml
from swarm_runtime.sweep import load_sweep
from swarm_runtime.sweep_runner import read_results, run_sweep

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


def write_scenario(sweep, seed: int, figures: dict, path: Path) -> None:
    """Write the start of ``seed`` as the built-in ``paper-coverage``, with its figures as comments."""
    sc = sweep.scenario("cbf", 3, seed)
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
        f"# Found by benchmarks/paper_coverage_search.py (sweep paper-coverage-search, seed {seed}), lockstep, 120 s:",
        f"#   with the CBF:    edges kept {figures['cbf_edges_kept']}, min distance {figures['cbf_min_distance']:.3f} m,",
        f"#                    formation rotation per drone {figures['rotation_min_deg']:.1f} .. "
        f"{figures['rotation_max_deg']:.1f} deg (mean {figures['rotation_mean_deg']:.1f}; > 0 = counter-clockwise)",
        f"#   with --no-cbf:   edges kept {figures['no_cbf_edges_kept']}, min distance "
        f"{figures['no_cbf_min_distance']:.3f} m < D = 0.5 m (Fig. 9's crash)",
        "# The symmetric start of earlier versions is paper-coverage-symmetric.",
    ]
    path.write_text("\n".join(header) + "\n" + sc.to_toml(), encoding="utf-8")


def _dot(row: dict, done: int, planned: int) -> None:
    print(f"\r{done}/{planned}", end="", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="sweeps/paper-coverage-search", help="sweep output directory")
    ap.add_argument("--seeds", type=int, help="override the number of seeds")
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--screen-dt", type=float, default=0.1, help="world step of the screening stage, s")
    ap.add_argument("--reuse", action="store_true", help="rank an existing results.csv, do not run")
    ap.add_argument("--write", action="store_true", help=f"write the best start to {TARGET.name}")
    args = ap.parse_args()
    sweep = load_sweep("paper-coverage-search")
    if args.seeds:
        sweep = dataclasses.replace(sweep, seeds=tuple(range(args.seeds)))
    out = Path(args.out)
    signal.signal(signal.SIGTERM, lambda *_: (_ for _ in ()).throw(KeyboardInterrupt()))
    if not args.reuse:
        t0 = time.perf_counter()
        # Stage 1, screening: every start without the CBF at a coarse step (the same starts: they depend
        # on the seed only); the starts that come within SCREEN_MARGIN of D go on.
        coarse = dataclasses.replace(sweep, dt=args.screen_dt)
        plan = [s for s in coarse.runs() if s.variant == "no-cbf"]
        screen = run_sweep(coarse, out / "screen", workers=args.workers, specs=plan, on_row=_dot)
        near = sorted(
            int(r["seed"])
            for r in screen.rows
            if _f(r, "min_distance_all") < sweep.safe_distance + SCREEN_MARGIN
        )
        print(
            f"\nstage 1: {len(screen.rows)} starts screened at dt = {args.screen_dt} s, {len(near)} come close"
        )
        # Stage 2: those starts at the scenario's own dt, with and without the CBF.
        plan = [s for s in sweep.runs() if s.seed in set(near)]
        full = run_sweep(sweep, out / "full", workers=args.workers, specs=plan, on_row=_dot)
        runs = len(screen.rows) + len(full.rows)
        print(f"\n{runs} runs in {time.perf_counter() - t0:.0f} s (machine shared, under load)")
    rows = read_results(out / "full" / "results.csv")
    found = rank(rows, sweep.safe_distance)
    seeds = len(read_results(out / "screen" / "results.csv"))
    print(f"{seeds} starts; {len(found)} show both figures; {sum(r['ccw'] for r in found)} of them turn CCW")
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
        write_scenario(sweep, found[0]["seed"], found[0], TARGET)
        print(f"wrote {TARGET} (seed {found[0]['seed']})")


if __name__ == "__main__":
    main()
