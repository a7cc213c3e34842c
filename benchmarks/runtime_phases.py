"""Phase CPU of a tick, re-run in this process on a recording's own messages (``phase_costs``): where the
agent's and the world's CPU goes, decode / task / QP / encode, without the transport."""

from __future__ import annotations

import time
from collections import defaultdict
from pathlib import Path
from typing import Any

from benchmarks.pingpong import percentile


def _cpu_ns() -> int:
    return time.thread_time_ns()


def phase_costs(mcap: Path, max_agents: int = 3, max_ticks: int = 1000) -> dict[str, Any]:
    """CPU time of each phase of a tick, re-run in this process on a recording's own messages.

    Agent (for up to ``max_agents`` drones, their recorded detections in tick order, a fresh controller
    each, so the warm starts follow the run's): decode, task (coverage), CBF QP, encode. World (every
    recorded tick): detections geometry from the recorded poses, encode N detections, decode N cmds,
    encode world/state, integrate. ``thread_time_ns`` is this thread's CPU clock, so the figures do not
    count time the machine gave to other processes (cache and frequency effects of a loaded machine do
    remain). Zenoh's share (put, routing, receive threads) is not here: see the /proc thread CPU of
    ``--profile``. Returns ``{"agent": {phase: (p50_us, mean_us)}, "world": {...}, "n": N, "ticks": k}``.
    """
    from swarm_runtime.bag.recording import Recording
    from swarm_runtime.control.tasks import desired_input
    from swarm_runtime.scenario import scenario_from_toml
    from swarm_runtime.wire import keys, messages
    from swarm_runtime.wire.messages import Command, QpReport, WorldState

    rec = Recording.open(mcap)
    scenario = scenario_from_toml(rec.scenario_toml or "", "<recording>")
    det_payloads: dict[int, list[bytes]] = defaultdict(list)
    cmd_payloads: dict[int, list[bytes]] = defaultdict(list)
    for m in rec.messages(kinds=["detections", "cmd"]):
        _, kind, i = keys.parse(m.topic)
        (det_payloads if kind == "detections" else cmd_payloads)[i].append(m.payload)

    def stats(xs: list[int]) -> tuple[float, float]:
        us = [x / 1000.0 for x in xs]
        return (percentile(us, 50), sum(us) / len(us)) if us else (float("nan"), float("nan"))

    agent: dict[str, list[int]] = defaultdict(list)
    for i in list(det_payloads)[:max_agents]:
        ctl = scenario.drone_controller(i)
        dets = sorted(((messages.decode_detections(b).tick, b) for b in det_payloads[i]), key=lambda x: x[0])[
            :max_ticks
        ]
        for _, payload in dets:
            t0 = _cpu_ns()
            det = messages.decode_detections(payload)
            t1 = _cpu_ns()
            u_des = desired_input(ctl.task, det.pose, det.neighbors, ctl.bounds)
            t2 = _cpu_ns()
            res = ctl.cbf.solve(det.neighbors if ctl.cbf_enabled else (), u_des)
            t3 = _cpu_ns()
            out = messages.encode_cmd(
                Command(det.tick, det.t, res.u, u_des, QpReport(res.status, res.solve_us, res.used, res.h))
            )
            t4 = _cpu_ns()
            assert out
            agent["decode detections"].append(t1 - t0)
            agent["task: coverage"].append(t2 - t1)
            agent["CBF QP (FovCbf.solve)"].append(t3 - t2)
            agent["encode cmd"].append(t4 - t3)
            agent["total (Python, no Zenoh)"].append(t4 - t0)

    world: dict[str, list[int]] = defaultdict(list)
    try:
        from world_server.model import WorldModel
    except ImportError:  # pragma: no cover
        WorldModel = None  # noqa: N806
    states = rec.world_states()[:max_ticks]
    cmds_by_tick: dict[int, dict[int, tuple[float, float, float]]] = defaultdict(dict)
    cmd_bytes_by_tick: dict[int, list[bytes]] = defaultdict(list)
    for i, payloads in cmd_payloads.items():
        for b in payloads[:max_ticks]:
            c = messages.decode_cmd(b)
            cmds_by_tick[c.tick][i] = c.u
            cmd_bytes_by_tick[c.tick].append(b)
    if WorldModel is not None:
        model = WorldModel(scenario)
        for ws in states:
            for row in ws.poses:
                model.poses[int(row[0])] = (float(row[1]), float(row[2]), float(row[3]))
            t0 = _cpu_ns()
            seen = model.all_detections()
            t1 = _cpu_ns()
            for i in model.ids:
                messages.encode_detections(messages.Detections(ws.tick, ws.t, model.poses[i], tuple(seen[i])))
            t2 = _cpu_ns()
            for b in cmd_bytes_by_tick.get(ws.tick, ()):
                messages.decode_cmd(b)
            t3 = _cpu_ns()
            messages.encode_world_state(
                WorldState(
                    ws.tick, ws.t, tuple(model.pose_rows()), tuple(WorldModel.edges(seen)), dict(ws.extra)
                )
            )
            t4 = _cpu_ns()
            model.step(cmds_by_tick.get(ws.tick, {}))
            t5 = _cpu_ns()
            world["detections geometry"].append(t1 - t0)
            world["encode N detections"].append(t2 - t1)
            world["decode N cmds"].append(t3 - t2)
            world["build + encode world/state"].append(t4 - t3)
            world["integrate"].append(t5 - t4)
            world["total (Python, no Zenoh)"].append(t5 - t0)
    neigh = [
        len(messages.decode_detections(b).neighbors)
        for i in list(det_payloads)[:max_agents]
        for b in det_payloads[i][:max_ticks]
    ]
    return {
        "n": len(scenario.drones),
        "ticks": len(states),
        "mean_neighbors": sum(neigh) / len(neigh) if neigh else 0.0,
        "agent": {k: stats(v) for k, v in agent.items()},
        "world": {k: stats(v) for k, v in world.items()},
    }


def print_phase_costs(pc: dict[str, Any]) -> None:
    print(
        f"\nPhase CPU per tick, N={pc['n']} (re-run in-process on the recording, {pc['ticks']} ticks, "
        f"{pc['mean_neighbors']:.1f} detected neighbours per drone on average): p50 / mean us"
    )
    for who in ("agent", "world"):
        items = pc[who]
        if items:
            print(f"  {who:6s} " + "; ".join(f"{k} {a:.0f} / {b:.0f}" for k, (a, b) in items.items()))


# ------------------------------------------------------------------------------------------ profiling
