import csv, sys, statistics as st
rows = []
for f in sys.argv[1:]:
    rows += [r for r in csv.DictReader(open(f)) if r["status"] == "ok"]
groups = {}
for r in rows:
    groups.setdefault((r["variant"], r["level"], int(r["n"])), []).append(r)
print("| variant | level | N | runs | edges kept median / worst | relaxed ticks median / worst | closest pair (min over runs) | collisions | coverage cost end, median |")
print("|---|---|---|---|---|---|---|---|---|")
for (v, l, n), rs in sorted(groups.items(), key=lambda k: (k[0][1], k[0][2], k[0][0])):
    kept = [int(r["edges_kept_run"]) / int(r["initial_edges"]) for r in rs]
    rel = [float(r["relaxed_share"]) for r in rs]
    dmin = min(float(r["min_distance_all"]) for r in rs)
    col = sum(int(r["collisions"]) for r in rs)
    cost = st.median(float(r["cost_end"]) for r in rs)
    seeds = ",".join(sorted(r["seed"] for r in rs))
    print(f"| {v} | {l} | {n} | {len(rs)} (seeds {seeds}) | {100*st.median(kept):.0f} / {100*min(kept):.0f} % | {100*st.median(rel):.0f} / {100*max(rel):.0f} % | {dmin:.3f} m | {col} | {cost:.1f} |")
