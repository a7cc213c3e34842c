"""The range sweep's table (docs/results/range-row-sweep.md) from a sweep's ``results.csv``: per N and variant, the initial
edges kept over the run (median / worst run), runs with a collision, relaxed ticks (median / worst), the
final coverage cost (median); then, start by start, which variant kept more edges.

Run ``python -m benchmarks.range_table benchmarks/results/range-row/results.csv``.
"""

from __future__ import annotations

import csv
import statistics as st
import sys
from collections import defaultdict

VARIANTS = ("paper", "safe", "safe-range", "safe-range-fewest")
PAIRS = (("safe-range", "safe"), ("safe-range-fewest", "safe"), ("safe-range-fewest", "safe-range"))


def main(path: str) -> None:
    with open(path, encoding="utf-8", newline="") as fh:
        rows = list(csv.DictReader(fh))
    by: dict = defaultdict(list)
    kept_of: dict = {}
    for r in rows:
        if r["status"] != "ok":
            print("not ok:", r["variant"], r["n"], r["seed"], r["error"])
            continue
        kept = int(r["edges_kept_run"]) / int(r["initial_edges"])
        by[(int(r["n"]), r["variant"])].append(
            (kept, int(r["collisions"]), float(r["relaxed_share"]), float(r["cost_end"]))
        )
        kept_of[(r["variant"], int(r["n"]), int(r["seed"]))] = int(r["edges_kept_run"])
    print(
        "| N | variant | runs | edges kept over the run, median / worst | runs with a collision "
        "| ticks relaxed, median / worst | final coverage cost, median |"
    )
    print("|---|---|---|---|---|---|---|")
    for n in sorted({k[0] for k in by}):
        for v in VARIANTS:
            x = by.get((n, v))
            if not x:
                continue
            ks, rs, cs = [a[0] for a in x], [a[2] for a in x], [a[3] for a in x]
            print(
                f"| {n} | {v} | {len(x)} | {100 * st.median(ks):.0f} % / {100 * min(ks):.0f} % "
                f"| {sum(a[1] > 0 for a in x)} | {100 * st.median(rs):.1f} % / {100 * max(rs):.1f} % "
                f"| {st.median(cs):.1f} |"
            )
    print()
    for a, b in PAIRS:
        more = fewer = same = 0
        worse = []
        for (v, n, s), k in kept_of.items():
            if v != a or (b, n, s) not in kept_of:
                continue
            other = kept_of[(b, n, s)]
            more += k > other
            same += k == other
            if k < other:
                fewer += 1
                worse.append(f"N={n} seed={s}: {k} < {other}")
        print(f"{a} vs {b} on the same start: more edges {more}, fewer {fewer} {worse}, the same {same}")


if __name__ == "__main__":
    main(sys.argv[1])
