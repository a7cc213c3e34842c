"""Does a fake flight hold (issue 20's target)? Three ``swarm fly paper-validation`` flights of 30 s in a row
against fake PX4 vehicles on free loopback ports (the built-in fake-mavlink's supervisor limits), and per
flight: whether every drone stayed in the air through the run phase, drone 0's progress towards its goal
(8, 3) over the run, the largest setpoint gap (from ``world/vehicles``: the socket's own count), the failed
sends, the supervisor's vehicle events and the fakes' own failsafes.

Target (issue 20): all up, drone 0 >= 1.5 m, the largest gap under PX4's ``COM_OF_LOSS_T`` (1 s). Run it with
the test suite (or other load) beside it.

``--baseline REPO`` interleaves each flight with one flown by another checkout's code (its world, agents and
fakes; e.g. ``/work/main``), judged by the same reading of its recording (a recording without
``world/vehicles`` has no setpoint gap to report).

usage: PYTHONPATH=. python benchmarks/fly_hold.py [--flights 3] [--duration 30] [--out DIR] [--baseline REPO]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PY = sys.executable
GOAL = (8.0, 3.0)
COM_OF_LOSS_T = 1.0


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _hardware_file(path: Path) -> Path:
    lines = ['[source]\nkind = "mavlink"', '[sink]\nkind = "mavlink"', "[supervisor]\ntakeoff_altitude = 1.0"]
    lines.append("takeoff_time = 8.0")
    for i in range(3):
        lines.append(
            f'[[drones]]\nid = {i}\nsystem_id = {i + 1}\nendpoint = "udpout:127.0.0.1:{_free_port()}"'
        )
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def _status_lines(text: str) -> list[dict]:
    from swarm_runtime.process import parse_status

    return [s for s in map(parse_status, text.splitlines()) if s is not None]


def fly_once(work: Path, duration: float, code: Path = REPO) -> dict:
    """One flight flown by the code of checkout ``code``; the figures of it."""
    from swarm_runtime.bag.recording import Recording
    from swarm_runtime.wire import messages
    from swarm_runtime.wire.vehicle_messages import decode_vehicle_report

    work.mkdir(parents=True, exist_ok=True)
    hw = _hardware_file(work / "hw.toml")
    env = {**os.environ, "PYTHONPATH": str(code)}
    cli = [PY, "-m", "swarm_runtime.cli"]
    fakes = subprocess.Popen(
        [*cli, "hardware", "fake", "paper-validation", "--hardware", str(hw)],
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env=env,
    )  # fmt: skip
    try:
        ready = fakes.stdout.readline()  # type: ignore[union-attr]
        assert "fake_ready" in ready, ready
        out = work / "fly.mcap"
        t0 = time.monotonic()
        fly = subprocess.run(
            [*cli, "fly", "paper-validation", "--hardware", str(hw), "--duration", str(duration), "--out", str(out)],
            capture_output=True, text=True, env=env, cwd=work, timeout=duration + 120,
        )  # fmt: skip
        wall = time.monotonic() - t0
    finally:
        fakes.send_signal(signal.SIGINT)
        rest, _ = fakes.communicate(timeout=20)
    finals = [e for e in _status_lines(rest) if e.get("event") == "fake_status" and e.get("final")]
    fake_status = {v["drone"]: v for v in finals[-1]["vehicles"]} if finals else {}
    rec = Recording.open(out)
    states = rec.world_states()
    run = [st for st in states if st.extra.get("phase") == "run"]
    up = bool(run)
    for st in run:
        if any(s not in ("flying", "hovering") for _, s in st.extra.get("states", [])):
            up = False
    heights = []
    for m in rec.messages(kinds=["world_poses"]):
        rep = messages.decode_pose_report(m.payload)
        if run and run[0].tick <= rep.tick <= run[-1].tick:
            heights.extend(z for _, z in rep.heights)
    low = min(heights) if heights else math.nan
    up = up and low > 0.5
    if run:
        p0 = next((r[1], r[2]) for r in run[0].poses if r[0] == 0)
        p1 = next((r[1], r[2]) for r in run[-1].poses if r[0] == 0)
        progress = math.dist(p0, GOAL) - math.dist(p1, GOAL)
    else:
        progress = math.nan
    gap, sent, failed = None, {}, 0
    for m in rec.messages(kinds=["world_vehicles"]):
        for row in decode_vehicle_report(m.payload).vehicles:
            gap = max(gap or 0.0, row.max_gap or 0.0)
            sent[row.id] = row.sent or 0
            failed = max(failed, row.failed or 0)
    events = [
        e for e in (messages.decode_world_event(m.payload) for m in rec.messages(kinds=["world_events"]))
        if e.kind == "vehicle"
    ]  # fmt: skip
    return {
        "rc": fly.returncode,
        "wall_s": round(wall, 1),
        "all_up_through_run": up,
        "lowest_run_height_m": round(low, 3),
        "drone0_progress_m": round(progress, 3),
        "largest_setpoint_gap_s": None if gap is None else round(gap, 3),
        "setpoints_sent": sent,
        "failed_sends": failed,
        "vehicle_events": [f"drone {list(e.drones)}: {e.reason}" for e in events],
        "fake_failsafes": {d: v.get("failsafes") for d, v in fake_status.items()},
        "summary_lines": [ln for ln in fly.stderr.splitlines() if "setpoint" in ln],
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--flights", type=int, default=3)
    p.add_argument("--duration", type=float, default=30.0)
    p.add_argument("--out", type=Path, default=None)
    p.add_argument(
        "--baseline", type=Path, default=None, help="another checkout, flown in turn with this one"
    )
    args = p.parse_args(argv)
    base = args.out or Path(tempfile.mkdtemp(prefix="fly_hold-"))
    ok = True
    print(
        f"fly_hold: {args.flights} flights of {args.duration:g} s, {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}"
    )
    codes = [("this", REPO)] + ([("baseline", args.baseline.resolve())] if args.baseline else [])
    for k in range(args.flights):
        for label, code in codes:
            r = fly_once(base / f"{label}-flight{k}", args.duration, code)
            gap = r["largest_setpoint_gap_s"]
            held = (
                r["all_up_through_run"]
                and r["drone0_progress_m"] >= 1.5
                and (gap is None or gap < COM_OF_LOSS_T)
            )
            ok = ok and (held or label != "this")
            print(
                f"{label} flight {k}: {'HELD' if held else 'FAILED'}  all up through the run: "
                f"{r['all_up_through_run']}  drone 0 progress: {r['drone0_progress_m']:.2f} m  largest setpoint gap: "
                f"{'not recorded' if gap is None else f'{gap:.3f} s'}  failed sends: {r['failed_sends']}  "
                f"(rc {r['rc']}, {r['wall_s']} s)",
                flush=True,
            )
            print("  " + json.dumps(r), flush=True)
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
