"""The tables of docs/results/speed-sweep.md from sweep rows: ``python3 benchmarks/speed/table.py results.csv...``."""

from __future__ import annotations

import csv
import statistics
import sys


def main(paths: list[str]) -> None:
    rows = []
    for path in paths:
        with open(path, encoding="utf-8") as fh:
            rows += [r for r in csv.DictReader(fh) if r["status"] == "ok"]
    groups: dict[tuple[str, str, int], list[dict[str, str]]] = {}
    for r in rows:
        groups.setdefault((r["variant"], r["level"], int(r["n"])), []).append(r)
    print(
        "| variant | level | N | runs | edges kept median / worst | relaxed ticks median / worst "
        "| closest pair (min over runs) | collisions | coverage cost end, median |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for (variant, level, n), rs in sorted(groups.items(), key=lambda k: (k[0][1], k[0][2], k[0][0])):
        kept = [int(r["edges_kept_run"]) / int(r["initial_edges"]) for r in rs]
        relaxed = [float(r["relaxed_share"]) for r in rs]
        closest = min(float(r["min_distance_all"]) for r in rs)
        collisions = sum(int(r["collisions"]) for r in rs)
        cost = statistics.median(float(r["cost_end"]) for r in rs)
        seeds = ",".join(sorted(r["seed"] for r in rs))
        print(
            f"| {variant} | {level} | {n} | {len(rs)} (seeds {seeds}) | {100 * statistics.median(kept):.0f} / "
            f"{100 * min(kept):.0f} % | {100 * statistics.median(relaxed):.0f} / {100 * max(relaxed):.0f} % "
            f"| {closest:.3f} m | {collisions} | {cost:.1f} |"
        )


if __name__ == "__main__":
    main(sys.argv[1:])
