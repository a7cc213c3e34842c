"""Summarise a sweep's results.csv per variant and N: what docs/results/tracks-sweeps.md reports.

``python -m benchmarks.tracks_sweep_summary DIR/results.csv``: per (variant, N), over the starts: initial
edges kept over the run (median and worst, % of the initial edges), the share of relaxed ticks (median),
the final coverage cost (median), collisions (sum), and how many starts.
"""

from __future__ import annotations

import csv
import statistics
import sys
from collections import defaultdict


def main(argv: list[str] | None = None) -> int:
    path = (argv or sys.argv[1:])[0]
    rows = defaultdict(list)
    order: list[str] = []
    with open(path, newline="") as fh:
        for row in csv.DictReader(fh):
            if row["status"] != "ok":
                continue
            if row["variant"] not in order:
                order.append(row["variant"])
            rows[(row["variant"], int(row["n"]))].append(row)
    print(
        "| variant | N | starts | edges kept over the run, median / worst | relaxed ticks (median) | final coverage cost (median) | collisions |"
    )
    print("|---|---|---|---|---|---|---|")
    for n in sorted({k[1] for k in rows}):
        for v in order:
            group = rows.get((v, n), [])
            if not group:
                continue
            kept = [100.0 * int(r["edges_kept_run"]) / max(int(r["initial_edges"]), 1) for r in group]
            relaxed = [100.0 * float(r["relaxed_share"]) for r in group]
            cost = [float(r["cost_end"]) for r in group]
            coll = sum(int(r["collisions"]) for r in group)
            print(
                f"| {v} | {n} | {len(group)} | {statistics.median(kept):.0f} % / {min(kept):.0f} % | "
                f"{statistics.median(relaxed):.1f} % | {statistics.median(cost):.1f} | {coll} |"
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
