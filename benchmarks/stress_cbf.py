"""Soak test of FovCbf.solve: random and slowly drifting problems for a while, every answer checked.

Run ``python -m benchmarks.stress_cbf --seconds 600``. Over the test suite's parameter sets, it draws
random problems (0-9 neighbours, some outside the FOV; u* from well inside to 30x beyond the speed limits)
and follows each with a few small perturbations (so the hot starts are exercised). Each answer is checked
against the independent reference of ``tests/cbf_reference.py``: an ``optimal`` one must satisfy the KKT
conditions (or equal the enumeration within 1e-6), a ``relaxed`` one must come from an infeasible hard QP,
and ``hold`` must not happen. It prints counts per status and solver step, and every failure.

``--contract`` soaks the whole contract instead: sensed drones all round (proximity rows) and both
relaxations (``safety-first`` and ``uniform`` alternately), every answer compared with
``cbf_reference.reference_contract`` (u within 1e-5, both slacks within 1e-6 of HiGHS's).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
import cbf_reference as ref  # noqa: E402
import test_cbf as helpers  # noqa: E402

from swarm_runtime.control.cbf import FovCbf  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.stress_cbf", description=__doc__.splitlines()[0]
    )
    parser.add_argument("--seconds", type=float, default=60.0, help="how long to run (default 60)")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--contract", action="store_true", help="proximity rows and both relaxations")
    args = parser.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    deadline = time.monotonic() + args.seconds
    counts: Counter = Counter()
    failures: list[tuple] = []
    while time.monotonic() < deadline:
        params = helpers.PARAM_SETS[int(rng.integers(len(helpers.PARAM_SETS)))]
        if args.contract:
            relaxation = ("safety-first", "uniform")[int(rng.integers(2))]
            params = dataclasses.replace(params, relaxation=relaxation, max_proximity=int(rng.integers(0, 7)))
            _contract_soak(rng, params, counts, failures)
            continue
        rp = helpers._ref_params(params)
        solver = FovCbf(params)
        for _ in range(200):
            nb = helpers._random_neighbors(rng, int(rng.integers(0, 10)))
            u_des = helpers._random_u_des(rng, params)
            for _ in range(int(rng.integers(1, 6))):
                res = solver.solve(nb, u_des)
                counts[(res.status, res.solver)] += 1
                if res.status == "hold":
                    failures.append(("hold", params, nb, u_des.tolist()))
                elif res.status in ("optimal", "unconstrained"):
                    if not helpers._kkt_certified(res.u, u_des, nb, rp):
                        u_ref, feasible, _ = ref.reference_solve(nb, u_des, rp)
                        if not feasible or np.max(np.abs(np.array(res.u) - u_ref)) > 1e-6:
                            failures.append(("not the optimum", params, nb, u_des.tolist(), res.u))
                elif ref.reference_solve(nb, u_des, rp)[1]:
                    failures.append(("relaxed, yet feasible", params, nb, u_des.tolist(), res.max_slack))
                nb = [(j, x + rng.normal(0, 0.003), y + rng.normal(0, 0.003)) for j, x, y in nb]
                u_des = u_des + rng.normal(0, 0.003, 3)
    total = sum(counts.values())
    print(f"{total} solves in {args.seconds:.0f} s, {len(failures)} failures")
    for key, n in sorted(counts.items()):
        print("  " + " ".join(f"{part:>13}" for part in key[:-1]) + f" by {key[-1]:<12} {n}")
    for failure in failures[:20]:
        print("FAILURE", failure)
    return 1 if failures else 0


def _contract_soak(rng, params, counts: Counter, failures: list) -> None:
    """200 problems with sensed drones, each followed by a few small perturbations, against the contract."""
    rp = helpers._ref_params(params)
    solver = FovCbf(params)
    for _ in range(200):
        nb = helpers._random_neighbors(rng, int(rng.integers(0, 8)))
        prox = helpers._random_proximity(rng, nb, int(rng.integers(0, 8)))
        u_des = helpers._random_u_des(rng, params)
        for _ in range(int(rng.integers(1, 6))):
            res = solver.solve(nb, u_des, prox)
            counts[(params.relaxation, res.status, res.solver)] += 1
            want = ref.reference_contract(nb, prox, u_des, rp, params.relaxation)
            bad = (
                res.status != want.status
                or want.u is None
                or np.max(np.abs(np.array(res.u) - want.u)) > 1e-5
                or abs(res.slack_fov - want.slack_fov) > 1e-6
                or abs(res.slack_distance - want.slack_distance) > 1e-6
            )
            if bad:
                failures.append(("contract", params, nb, prox, u_des.tolist(), res, want))
            nb = [(j, x + rng.normal(0, 0.003), y + rng.normal(0, 0.003)) for j, x, y in nb]
            prox = [(j, x + rng.normal(0, 0.003), y + rng.normal(0, 0.003)) for j, x, y in prox]
            u_des = u_des + rng.normal(0, 0.003, 3)


if __name__ == "__main__":
    raise SystemExit(main())
