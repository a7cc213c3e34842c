"""Where the initial edges are lost (issue 16): every initial edge (i, j) that a run loses, classified at the
tick before it went (the last tick it existed), from the in-process engine's world states and commands.

Run ``python -m benchmarks.range_edge_loss SWEEP_FILE --variants safe,safe-range --counts 6,10,12 --seeds 0,1,2``.

A lost edge is put down to the first of these that holds at the last tick it existed:
* ``range``: j was more than 90 % of the detection range R away (drifting out of range; without the range
  row nothing holds it back);
* ``not in QP``: j was not among the neighbours that entered i's QP (more than ``max_neighbors`` in view);
* ``relaxed``: i's answer was relaxed with a visibility slack > 0 (the relaxation gave the row up);
* ``other``: none of these (e.g. a row that held but the edge went at the sector's border between ticks).
"""

from __future__ import annotations

import argparse
import math
from collections import Counter

from swarm_runtime.control.frames import world_to_body
from swarm_runtime.sweep.engine import run_lockstep
from swarm_runtime.sweep.spec import load_sweep


def classify(run, detection_range: float) -> tuple[int, Counter]:
    states = run.world_states()
    initial = {tuple(e) for e in states[0].edges}
    present = [{tuple(e) for e in ws.edges} for ws in states]
    cmds = {i: dict(c) for i, c in run.commands().items()}
    causes: Counter = Counter()
    for i, j in sorted(initial):
        last = None
        for k, edges in enumerate(present):
            if (i, j) not in edges:
                last = k - 1
                break
        if last is None:
            continue
        ws = states[last]
        pose = {p[0]: p[1:] for p in ws.poses}
        x, y = world_to_body(tuple(pose[i]), pose[j][:2])
        cmd = cmds[i].get(ws.tick)
        if math.hypot(x, y) > 0.9 * detection_range:
            causes["range"] += 1
        elif cmd is not None and j not in cmd.qp.used:
            causes["not in QP"] += 1
        elif cmd is not None and cmd.qp.status == "relaxed" and cmd.qp.slack_fov > 0.0:
            causes["relaxed"] += 1
        else:
            causes["other"] += 1
    return len(initial), causes


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sweep")
    ap.add_argument("--variants", default="safe,safe-range")
    ap.add_argument("--counts", default="6,10,12")
    ap.add_argument("--seeds", default="0,1,2")
    args = ap.parse_args()
    sweep = load_sweep(args.sweep)
    print(f"{'variant':<20} {'N':>3} {'seed':>4} {'initial':>7} {'lost':>4}  causes")
    totals: dict = {}
    for n in (int(v) for v in args.counts.split(",")):
        for seed in (int(v) for v in args.seeds.split(",")):
            for variant in args.variants.split(","):
                scenario = sweep.scenario(variant, n, seed)
                initial, causes = classify(run_lockstep(scenario), scenario.world.detection_range)
                lost = sum(causes.values())
                totals.setdefault((variant, n), Counter()).update(causes)
                print(f"{variant:<20} {n:>3} {seed:>4} {initial:>7} {lost:>4}  {dict(causes)}", flush=True)
    print("\ntotals per variant and N:")
    for (variant, n), c in sorted(totals.items()):
        print(f"{variant:<20} {n:>3}  {dict(c)}")


if __name__ == "__main__":
    main()
