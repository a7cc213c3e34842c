"""Control-loop micro-benchmarks: the FOV CBF QP against bare OSQP, and the coverage law.

Run ``python -m benchmarks.bench_control`` (3000 timed solves per size) or ``--quick`` (300).

For every neighbour count the same set of realistic problems (neighbours inside the FOV, 0.8-4 m away,
a saturated waypoint-like u*) is solved three ways:

* ``FovCbf.solve``: the library call (selection, rows, persistent OSQP, exact polish, result object);
* ``bare persistent``: one ``osqp.OSQP()`` set up once with FovCbf's sparsity pattern and
  ``OSQP_SETTINGS``; per problem only ``update(q=, Ax=, l=, u=)`` + ``solve()`` through the public API is
  timed (all vectors precomputed);
* ``setup per problem``: a fresh ``osqp.OSQP()``, ``setup`` + ``solve`` on the problem's own rows, as a
  qpsolvers-style one-shot call does (matrices precomputed).
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import sys
import time
from collections.abc import Callable

import numpy as np
import osqp
import scipy.sparse as sp

from swarm_runtime.control.cbf import (
    OSQP_SETTINGS,
    CbfParams,
    FovCbf,
    neighbor_rows,
    speed_polygon,
)

NEIGHBOR_COUNTS = (0, 1, 3, 5, 8)
_OSQP_INF = float(osqp.constant("OSQP_INFTY"))


# ------------------------------------------------------------------------------------------ machine


def machine_info() -> dict[str, str]:
    """Platform, CPU model, core count and library versions."""
    cpu = platform.processor() or "unknown"
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    try:
        load = " ".join(f"{v:.2f}" for v in os.getloadavg())
    except OSError:
        load = "n/a"
    return {
        "platform": platform.platform(),
        "cpu": cpu,
        "cores": str(os.cpu_count()),
        "load avg (1/5/15 min)": load,
        "python": sys.version.split()[0],
        "osqp": getattr(osqp, "__version__", "?"),
        "numpy": np.__version__,
    }


# ------------------------------------------------------------------------------------------ problems


def make_problems(n_neighbors: int, count: int, params: CbfParams, seed: int) -> list[tuple[list, tuple]]:
    """``count`` realistic problems: neighbours inside the FOV, a saturated u* towards a goal."""
    rng = np.random.default_rng(seed)
    half = math.radians(params.beta_deg) / 2.0
    problems = []
    for _ in range(count):
        nb = []
        for j in range(n_neighbors):
            bearing = rng.uniform(-0.9 * half, 0.9 * half)
            d = rng.uniform(0.8, 4.0)
            nb.append((j + 1, d * math.cos(bearing), d * math.sin(bearing)))
        heading = rng.uniform(-math.pi, math.pi)
        speed = rng.uniform(0.0, 3.0 * params.v_max)
        u_des = (speed * math.cos(heading), speed * math.sin(heading), 0.0)
        problems.append((nb, u_des))
    return problems


def make_sequences(
    n_neighbors: int, count: int, params: CbfParams, seed: int, length: int = 200, dt: float = 0.02
) -> list[tuple[list, tuple]]:
    """``count`` problems as a drone meets them: runs of ``length`` closed-loop ticks at ``dt``.

    Each run starts like :func:`make_problems`. Then, tick by tick, the drone applies the safe command
    (solved here by a separate, untimed FovCbf) and every neighbour moves at a random, slowly turning
    velocity of speed ``v_max`` (what the CBF assumes of it); the neighbours' body-frame positions
    follow exactly, and u* turns slowly. Consecutive problems are close, as they are on a drone.
    """
    rng = np.random.default_rng(seed)
    half = math.radians(params.beta_deg) / 2.0
    pilot = FovCbf(params)
    problems: list[tuple[list, tuple]] = []
    while len(problems) < count:
        pos, headings = [], []
        for _ in range(n_neighbors):
            bearing = rng.uniform(-0.9 * half, 0.9 * half)
            d = rng.uniform(0.8, 4.0)
            pos.append((d * math.cos(bearing), d * math.sin(bearing)))
            headings.append(rng.uniform(-math.pi, math.pi))
        goal = rng.uniform(-math.pi, math.pi)
        speed = rng.uniform(0.0, 3.0 * params.v_max)
        for _ in range(min(length, count - len(problems))):
            nb = [(j + 1, pos[j][0], pos[j][1]) for j in range(n_neighbors)]
            u_des = (speed * math.cos(goal), speed * math.sin(goal), 0.0)
            problems.append((nb, u_des))
            vx, vy, om = pilot.solve(nb, u_des).u
            c, s = math.cos(-om * dt), math.sin(-om * dt)
            for j in range(n_neighbors):
                headings[j] += rng.normal(0.0, 0.05)
                x = pos[j][0] + (params.v_max * math.cos(headings[j]) - vx) * dt
                y = pos[j][1] + (params.v_max * math.sin(headings[j]) - vy) * dt
                pos[j] = (c * x - s * y, s * x + c * y)
            goal += rng.normal(0.0, 0.02) - om * dt
    return problems


def _pattern(params: CbfParams) -> np.ndarray:
    """FovCbf's hard-QP sparsity: 3 dense rows per neighbour slot, polygon rows on (vx, vy), yaw row."""
    m_cbf = 3 * params.max_neighbors
    sides = params.speed_polygon_sides
    pat = np.zeros((m_cbf + sides + 1, 3), dtype=bool)
    pat[:m_cbf, :] = True
    pat[m_cbf : m_cbf + sides, :2] = True
    pat[-1, 2] = True
    return pat


def qp_data(params: CbfParams, selector: FovCbf, nb: list, u_des: tuple) -> dict[str, np.ndarray]:
    """The hard QP of one problem as FovCbf states it (same selection, rows, bounds, cost)."""
    chosen = selector.select(nb)  # (margin, id, x, y), lowest margin first
    ids = np.array([c[1] for c in chosen], dtype=int)
    xs = np.array([c[2] for c in chosen])
    ys = np.array([c[3] for c in chosen])
    normals, offset = speed_polygon(params.v_max, params.speed_polygon_sides)
    n_used = ids.size
    rows = 3 * n_used
    m_cbf = 3 * params.max_neighbors
    sides = params.speed_polygon_sides
    A = np.zeros((m_cbf + sides + 1, 3))
    lower = np.full(A.shape[0], -np.inf)
    upper = np.full(A.shape[0], np.inf)
    if n_used:
        A_c, b_c, _ = neighbor_rows(xs, ys, params)
        A[:rows] = A_c.reshape(rows, 3)
        lower[:rows] = b_c.reshape(rows)
    A[m_cbf : m_cbf + sides, :2] = normals
    upper[m_cbf : m_cbf + sides] = offset
    A[-1, 2] = 1.0
    lower[-1], upper[-1] = -params.omega_max, params.omega_max
    H = np.asarray(params.H)
    return {
        "A": A,
        "l": np.maximum(lower, -_OSQP_INF),
        "u": np.minimum(upper, _OSQP_INF),
        "q": -2.0 * H * np.asarray(u_des),
        "P": 2.0 * H,
        "rows_used": np.concatenate((np.arange(rows), np.arange(m_cbf, A.shape[0]))),
    }


# ------------------------------------------------------------------------------------------ timing


def _percentiles(samples_ns: list[int]) -> tuple[float, float]:
    us = np.asarray(samples_ns, dtype=float) / 1000.0
    return float(np.percentile(us, 50)), float(np.percentile(us, 99))


def _time_calls(
    call: Callable[[int], object],
    count: int,
    warmup: int,
    after_warmup: Callable[[], object] | None = None,
    first_timed: int = 0,
) -> list[int]:
    """Call ``call(k)`` for ``warmup`` untimed k (from 0, modulo ``count`` unless ``first_timed``), then
    time ``count`` calls from ``first_timed`` on (nanoseconds each)."""
    for k in range(warmup):
        call(k if first_timed else k % count)
    if after_warmup is not None:
        after_warmup()
    out = []
    clock = time.perf_counter_ns
    for k in range(first_timed, first_timed + count):
        t0 = clock()
        call(k)
        out.append(clock() - t0)
    return out


def bench_cbf(
    params: CbfParams, count: int, warmup: int, workload: str = "sequences"
) -> list[dict[str, object]]:
    """FovCbf.solve vs bare persistent OSQP vs OSQP set up per problem, per neighbour count.

    ``workload`` is ``sequences`` (:func:`make_sequences`, what a drone meets) or ``independent``
    (:func:`make_problems`: each problem unrelated to the last, the worst case for warm starts).
    """
    results = []
    pattern = _pattern(params)
    cols, rows = np.nonzero(pattern.T)  # CSC order of the structural nonzeros
    indptr = np.concatenate(([0], np.cumsum(pattern.sum(axis=0)))).astype(np.int64)
    make = make_sequences if workload == "sequences" else make_problems
    for n in NEIGHBOR_COUNTS:
        problems = make(n, count + warmup, params, seed=1000 + n)

        # (1) the library call.
        cbf = FovCbf(params)
        statuses: dict[str, int] = {}
        solvers: dict[str, int] = {}

        def lib_call(k, cbf=cbf, problems=problems, statuses=statuses, solvers=solvers):
            res = cbf.solve(*problems[k])
            statuses[res.status] = statuses.get(res.status, 0) + 1
            solvers[res.solver] = solvers.get(res.solver, 0) + 1

        lib = _time_calls(
            lib_call,
            count,
            warmup,
            after_warmup=lambda statuses=statuses, solvers=solvers: (statuses.clear(), solvers.clear()),
            first_timed=warmup,
        )

        # Precompute every problem's data (untimed).
        selector = FovCbf(params)
        data = [qp_data(params, selector, nb, u_des) for nb, u_des in problems]
        Axs = [d["A"][rows, cols].copy() for d in data]

        # (2) bare persistent OSQP, public API.
        d0 = data[0]
        A0 = sp.csc_matrix((Axs[0], rows, indptr), shape=pattern.shape)
        bare = osqp.OSQP()
        bare.setup(sp.diags(d0["P"], format="csc"), d0["q"], A0, d0["l"], d0["u"], **OSQP_SETTINGS)

        def bare_call(k, bare=bare, data=data, Axs=Axs):
            d = data[k]
            bare.update(q=d["q"], Ax=Axs[k], l=d["l"], u=d["u"])
            bare.solve()

        bare_t = _time_calls(bare_call, count, warmup, first_timed=warmup)

        # (3) a fresh OSQP per problem, only the problem's own rows.
        P_csc = sp.diags(data[0]["P"], format="csc")
        one_shot = [
            (sp.csc_matrix(d["A"][d["rows_used"]]), d["q"], d["l"][d["rows_used"]], d["u"][d["rows_used"]])
            for d in data
        ]

        def fresh_call(k, one_shot=one_shot, P_csc=P_csc):
            A, q, lo, up = one_shot[k]
            s = osqp.OSQP()
            s.setup(P_csc, q, A, lo, up, **OSQP_SETTINGS)
            s.solve()

        fresh = _time_calls(fresh_call, count, min(warmup, 50), first_timed=warmup)

        lp50, lp99 = _percentiles(lib)
        bp50, bp99 = _percentiles(bare_t)
        fp50, fp99 = _percentiles(fresh)
        results.append(
            {
                "neighbors": n,
                "used": min(n, params.max_neighbors),
                "cbf_p50": lp50,
                "cbf_p99": lp99,
                "bare_p50": bp50,
                "bare_p99": bp99,
                "fresh_p50": fp50,
                "fresh_p99": fp99,
                "ratio": lp50 / bp50,
                "statuses": dict(statuses),
                "solvers": dict(solvers),
            }
        )
    return results


# ------------------------------------------------------------------------------------------ coverage


def bench_coverage(count: int) -> list[dict[str, object]] | None:
    """voronoi_centroid + the eq. (14) law for 0-8 neighbours, uniform and gaussian densities.

    Returns None when ``swarm_runtime.control.coverage`` (or its ``voronoi_centroid``) is not available.
    """
    try:
        from swarm_runtime.control import coverage
    except ImportError:
        return None
    centroid_fn = getattr(coverage, "voronoi_centroid", None)
    if centroid_fn is None:
        return None
    law = getattr(coverage, "coverage_law_body", None)
    bounds = [(0.0, 0.0), (10.0, 0.0), (10.0, 6.0), (0.0, 6.0)]
    densities = {
        "uniform": {"kind": "uniform"},
        "gaussian": {"kind": "gaussian", "mean": [7.0, 3.0], "sigma": 1.0},
    }
    out = []
    for name, density in densities.items():
        for n in NEIGHBOR_COUNTS:
            rng = np.random.default_rng(2000 + n)
            cases = []
            for _ in range(count):
                p = (
                    float(rng.uniform(1.5, 8.5)),
                    float(rng.uniform(1.5, 4.5)),
                    float(rng.uniform(-math.pi, math.pi)),
                )
                nbs = []
                for _ in range(n):
                    a, d = rng.uniform(-math.pi, math.pi), rng.uniform(0.6, 3.5)
                    nbs.append((p[0] + d * math.cos(a), p[1] + d * math.sin(a)))
                cases.append((p, nbs))

            def call(k, cases=cases, density=density):
                pose, nbs = cases[k]
                c = centroid_fn(p=pose[:2], neighbors=nbs, bounds=bounds, sensing_radius=3.0, density=density)
                if law is not None:
                    law(pose, c, 0.5)

            samples = _time_calls(call, count, min(100, count))
            p50, p99 = _percentiles(samples)
            out.append({"density": name, "neighbors": n, "p50": p50, "p99": p99})
    return out


# ------------------------------------------------------------------------------------------ output


def _print_table(title: str, headers: list[str], rows: list[list[str]]) -> None:
    try:
        from rich.console import Console
        from rich.table import Table
    except ImportError:  # plain text
        print(title)
        widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(headers)]
        print("  ".join(h.rjust(w) for h, w in zip(headers, widths, strict=True)))
        for r in rows:
            print("  ".join(c.rjust(w) for c, w in zip(r, widths, strict=True)))
        return
    table = Table(title=title)
    for h in headers:
        table.add_column(h, justify="right")
    for r in rows:
        table.add_row(*r)
    Console(width=200).print(table)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.bench_control", description=__doc__.splitlines()[0]
    )
    parser.add_argument("--quick", action="store_true", help="300 timed solves per size instead of 3000")
    parser.add_argument("--no-coverage", action="store_true", help="skip the coverage benchmark")
    args = parser.parse_args(argv)
    count = 300 if args.quick else 3000
    warmup = 100 if args.quick else 500

    info = machine_info()
    print("machine:")
    for k, v in info.items():
        print(f"  {k}: {v}")
    params = CbfParams()
    print(f"CbfParams: paper defaults (max_neighbors={params.max_neighbors}); {count} timed solves per row")
    print(f"OSQP_SETTINGS: {OSQP_SETTINGS}")

    titles = {
        "sequences": "FOV CBF QP solve time, us: sequences (consecutive ticks at 50 Hz, as on a drone)",
        "independent": "FOV CBF QP solve time, us: independent problems (each unrelated to the last)",
    }
    for workload in ("sequences", "independent"):
        res = bench_cbf(params, count, warmup, workload)
        _print_table(
            titles[workload],
            [
                "neighbours",
                "in QP",
                "FovCbf p50",
                "FovCbf p99",
                "bare p50",
                "bare p99",
                "setup+solve p50",
                "setup+solve p99",
                "FovCbf/bare p50",
                "status",
                "found by",
            ],
            [
                [
                    str(r["neighbors"]),
                    str(r["used"]),
                    f"{r['cbf_p50']:.1f}",
                    f"{r['cbf_p99']:.1f}",
                    f"{r['bare_p50']:.1f}",
                    f"{r['bare_p99']:.1f}",
                    f"{r['fresh_p50']:.1f}",
                    f"{r['fresh_p99']:.1f}",
                    f"{r['ratio']:.2f}",
                    " ".join(f"{k[:3]} {v}" for k, v in sorted(r["statuses"].items())),
                    " ".join(f"{k} {v}" for k, v in sorted(r["solvers"].items())),
                ]
                for r in res
            ],
        )

    if not args.no_coverage:
        cov = bench_coverage(max(100, count // 3))
        if cov is None:
            print("coverage: swarm_runtime.control.coverage.voronoi_centroid not available; skipped")
        else:
            _print_table(
                "voronoi_centroid + coverage law, us",
                ["density", "neighbours", "p50", "p99"],
                [[str(r["density"]), str(r["neighbors"]), f"{r['p50']:.1f}", f"{r['p99']:.1f}"] for r in cov],
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
