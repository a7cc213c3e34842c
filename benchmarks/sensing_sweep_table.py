"""The sensing sweep's table from its ``results.csv``: what docs/results/sensing-sweep.md reports.

``python -m benchmarks.sensing_sweep_table DIR/results.csv [--compare OTHER.csv]``: one row per (N, level,
variant), over the starts: edges kept over the run (median / worst, % of the initial edges), runs with a
collision (and of those, beyond the error bound), the closest pair (worst), the share of relaxed ticks
(median / worst), the camera's recall (median) and the final coverage cost (median).

With ``--compare`` every row present in both files (same variant, level, N and seed) is compared on every
column but the timing ones (``wall_time``, ``solve_us_*``), as printed: the count of rows and of rows that
differ is printed, and each differing row (so two trees' sweeps can be checked against each other).
"""

from __future__ import annotations

import argparse
import csv
import statistics
from collections import defaultdict

LEVELS = ("perfect", "good", "poor")
VARIANTS = ("safe", "safe-range", "tracked", "estimated")
TIMING = {"wall_time", "solve_us_p50", "solve_us_p99", "engine"}


def _read(path: str) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def _pct(values: list[float]) -> str:
    return f"{statistics.median(values):.0f} % / {min(values):.0f} %"


def table(rows: list[dict[str, str]]) -> str:
    """The markdown table, one line per (N, level, variant) present."""
    groups: dict[tuple[int, str, str], list[dict[str, str]]] = defaultdict(list)
    for row in rows:
        groups[(int(row["n"]), row["level"], row["variant"])].append(row)
    out = [
        "| N | level | variant | runs | edges kept over the run, median / worst | runs with a collision "
        "(beyond the bound) | min distance, worst | ticks relaxed, median / worst | camera recall, median "
        "| final cost, median |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for key in sorted(groups, key=lambda k: (k[0], LEVELS.index(k[1]), VARIANTS.index(k[2]))):
        runs = [r for r in groups[key] if r["status"] == "ok"]
        if not runs:
            out.append(f"| {key[0]} | {key[1]} | {key[2]} | 0 | | | | | | |")
            continue
        kept = [
            100.0 * float(r["edges_kept_run"]) / float(r["initial_edges"])
            if float(r["initial_edges"])
            else 100.0
            for r in runs
        ]
        collided = sum(1 for r in runs if int(r["collisions"]) > 0)
        beyond = sum(1 for r in runs if int(r["collisions_beyond_bound"] or 0) > 0)
        relaxed = [100.0 * float(r["relaxed_share"]) for r in runs]
        recall = [float(r["camera_recall"]) for r in runs if r["camera_recall"] not in ("", "None")]
        out.append(
            f"| {key[0]} | {key[1]} | {key[2]} | {len(runs)} | {_pct(kept)} | {collided} ({beyond}) | "
            f"{min(float(r['min_distance_all']) for r in runs):.3f} m | "
            f"{statistics.median(relaxed):.1f} % / {max(relaxed):.1f} % | "
            f"{statistics.median(recall):.3f} | {statistics.median(float(r['cost_end']) for r in runs):.1f} |"
            if recall
            else f"| {key[0]} | {key[1]} | {key[2]} | {len(runs)} | {_pct(kept)} | {collided} ({beyond}) | "
            f"{min(float(r['min_distance_all']) for r in runs):.3f} m | "
            f"{statistics.median(relaxed):.1f} % / {max(relaxed):.1f} % | - | "
            f"{statistics.median(float(r['cost_end']) for r in runs):.1f} |"
        )
    return "\n".join(out)


def compare(rows: list[dict[str, str]], other: list[dict[str, str]]) -> tuple[int, list[str]]:
    """Rows in both files and a line for each that differs in a non-timing column."""

    def key(r: dict[str, str]) -> tuple[str, str, str, str]:
        return (r["variant"], r["level"], r["n"], r["seed"])

    theirs = {key(r): r for r in other}
    both, diffs = 0, []
    for row in rows:
        mate = theirs.get(key(row))
        if mate is None:
            continue
        both += 1
        cols = [c for c in row if c not in TIMING and row[c] != mate.get(c)]
        if cols:
            diffs.append(f"{key(row)}: " + ", ".join(f"{c} {row[c]} vs {mate.get(c)}" for c in cols))
    return both, diffs


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("results", help="a sweep's results.csv")
    ap.add_argument("--compare", help="another results.csv: compare the rows both have")
    args = ap.parse_args(argv)
    rows = _read(args.results)
    print(table(rows))
    if args.compare:
        both, diffs = compare(rows, _read(args.compare))
        print(f"\ncompared {both} rows present in both files: {len(diffs)} differ (timing columns left out)")
        for line in diffs:
            print(line)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
