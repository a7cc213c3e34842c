"""Run metrics computed from a recording: the one source of ``swarm run``'s summary and ``swarm info``."""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from swarm_runtime.bag.recording import Recording
from swarm_runtime.control import frames
from swarm_runtime.control.barrier import barrier_gradient_norms, fov_barrier
from swarm_runtime.control.coverage import coverage_cost
from swarm_runtime.errors import DecodeError
from swarm_runtime.scenario import Scenario, scenario_from_toml
from swarm_runtime.wire import messages


@dataclass
class RunMetrics:
    """What a run did, from its recording. Distances in m, times in s unless named otherwise.

    A pair of drones is *guarded* when a distance row kept them apart: an initial detection edge joins
    them (the paper's guarantee), or one of them had the other in its QP as a proximity row at some tick
    (``qp.proximity``). ``ticks_relaxed`` counts the ticks at which at least one drone's QP was relaxed;
    ``max_slack_distance`` / ``max_slack_fov`` are the largest loosenings of the distance and the FOV
    rows over the run (``qp.slack``; 0 for recordings made before the field existed).

    A hover is counted by cause (``world_server.hover``): ``stall_hover_ticks`` at the ticks at which the
    world itself was late by more than ``stale_after`` (``stalled_ticks``, realtime, flagged ``stalled`` in
    world/state: no agent could have flown), ``agent_hover_ticks`` at every other (a slow, silent or dead
    agent). ``hover_ticks`` is their sum.
    """

    scenario: str
    run: str | None
    mode: str
    cbf_enabled: bool
    ticks: int
    drones: int
    sim_time: float
    initial_edges: list[tuple[int, int]]
    initial_edges_lost: list[tuple[int, int]]
    min_fov_margin: float | None
    min_pair_distance_guarded: float | None
    min_pair_distance_all: float | None
    collisions_guarded: int
    collisions_unguarded: int
    qp_status: dict[str, int]
    solve_us_p50: float | None
    solve_us_p99: float | None
    initial_coverage_cost: float | None
    final_coverage_cost: float | None
    wall_time: float | None
    real_time_factor: float | None
    hover_ticks: dict[int, int] = field(default_factory=dict)
    rejected_by_world: int = 0
    messages: int = 0
    decode_errors: int = 0
    truncated: bool = False
    tick_wait_us_p50: float | None = None
    tick_wait_us_p99: float | None = None
    guarded_pairs: int = 0
    proximity_guarded_pairs: int = 0
    ticks_relaxed: int = 0
    max_slack_distance: float = 0.0
    max_slack_fov: float = 0.0
    stall_hover_ticks: dict[int, int] = field(default_factory=dict)
    agent_hover_ticks: dict[int, int] = field(default_factory=dict)
    stalled_ticks: int = 0
    #: Hardware flights: the safety supervisor's decisions (``world/events``) by kind.
    supervisor_events: dict[str, int] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON-able map (edges as [i, j] lists, drone keys as strings)."""
        out = asdict(self)
        out["initial_edges"] = [list(e) for e in self.initial_edges]
        out["initial_edges_lost"] = [list(e) for e in self.initial_edges_lost]
        for name in ("hover_ticks", "stall_hover_ticks", "agent_hover_ticks"):
            out[name] = {str(k): v for k, v in getattr(self, name).items()}
        return out


def _fov_margins(poses: dict[int, tuple[float, float, float]], pairs, tan_half: float) -> float:
    """The least distance of a guarded neighbour to the nearest FOV border (eq. 3's h1, h2 over their
    gradient norm), over ``pairs``."""
    worst = math.inf
    for i, j in pairs:
        x, y = frames.world_to_body(poses[i], poses[j][:2])
        h1, h2, _ = fov_barrier(x, y, tan_half, 0.0)
        worst = min(worst, min(h1, h2) / barrier_gradient_norms(x, y, tan_half)[0])
    return worst


def compute(rec: Recording, scenario: Scenario | None = None) -> RunMetrics:
    """Metrics of the run recorded in ``rec`` (scenario from the recording unless given)."""
    if scenario is None:
        if rec.scenario_toml is None:
            raise ValueError("the recording holds no scenario")
        scenario = scenario_from_toml(rec.scenario_toml, source="recording")
    states = rec.world_states()
    ids = list(scenario.drone_ids)
    D = scenario.cbf.safe_distance
    tan_half = scenario.cbf.half_fov_tan
    E0: list[tuple[int, int]] = sorted(tuple(e) for e in states[0].edges) if states else []  # type: ignore[misc]
    status: Counter[str] = Counter()
    solve = []
    relaxed_ticks: set[int] = set()
    by_proximity: set[tuple[int, int]] = set()
    max_slack_distance = max_slack_fov = 0.0
    for drone, cmds in rec.commands().items():
        for tick, c in cmds:
            status[c.qp.status] += 1
            solve.append(c.qp.solve_us)
            if c.qp.status == "relaxed":
                relaxed_ticks.add(tick)
            max_slack_distance = max(max_slack_distance, c.qp.slack_distance)
            max_slack_fov = max(max_slack_fov, c.qp.slack_fov)
            by_proximity.update((min(drone, j), max(drone, j)) for j in c.qp.proximity)
    guarded = {(min(i, j), max(i, j)) for i, j in E0} | by_proximity
    lost: set[tuple[int, int]] = set()
    min_fov = math.inf
    min_guarded = math.inf
    min_all = math.inf
    close_guarded: set[tuple[int, int]] = set()
    close_unguarded: set[tuple[int, int]] = set()
    hover: Counter[int] = Counter()
    hover_by_cause: dict[bool, Counter[int]] = {True: Counter(), False: Counter()}  # stalled or not
    stalled_ticks = 0
    rejected = 0
    waits = []
    for st in states:
        poses = {int(r[0]): (r[1], r[2], r[3]) for r in st.poses}
        edges = {tuple(e) for e in st.edges}
        lost.update(e for e in E0 if e not in edges)
        if E0:
            min_fov = min(min_fov, _fov_margins(poses, E0, tan_half))
        pts = np.array([poses[i][:2] for i in ids])
        if len(ids) > 1:
            d = np.hypot(pts[:, None, 0] - pts[None, :, 0], pts[:, None, 1] - pts[None, :, 1])
            iu = np.triu_indices(len(ids), 1)
            for a, b, dist in zip(iu[0], iu[1], d[iu], strict=True):
                pair = (min(ids[a], ids[b]), max(ids[a], ids[b]))
                min_all = min(min_all, dist)
                if pair in guarded:
                    min_guarded = min(min_guarded, dist)
                    if dist < D:
                        close_guarded.add(pair)
                elif dist < D:
                    close_unguarded.add(pair)
        extra = st.extra
        stalled = extra.get("stalled") is True
        stalled_ticks += stalled
        for i in extra.get("hover", []) or []:
            if isinstance(i, int):
                hover[i] += 1
                hover_by_cause[stalled][i] += 1
        if isinstance(extra.get("rejected"), int):
            rejected = max(rejected, extra["rejected"])
        if isinstance(extra.get("wait_us"), int | float) and extra["wait_us"] > 0:
            waits.append(float(extra["wait_us"]))

    def cost_at(state) -> float | None:
        if state is None or scenario.task.kind != "coverage":
            return None
        pos = [(r[1], r[2]) for r in state.poses]
        return coverage_cost(pos, scenario.world.bounds, scenario.task.sensing_radius, scenario.task.density)

    wall = None
    rtf = None
    state_times = [m.log_time_ns for m in rec.messages(kinds=["world_state"])]
    if len(state_times) > 1:
        wall = (state_times[-1] - state_times[0]) / 1e9
        sim = (len(state_times) - 1) * scenario.dt
        rtf = sim / wall if wall > 0 else None

    events: Counter[str] = Counter()
    for msg in rec.messages(kinds=["world_events"]):
        try:
            events[messages.decode_world_event(msg.payload).kind] += 1
        except DecodeError:
            continue

    def pct(values, q):
        return float(np.percentile(values, q)) if values else None

    return RunMetrics(
        scenario=scenario.name,
        run=rec.run_id,
        mode=scenario.mode,
        cbf_enabled=scenario.cbf_enabled,
        ticks=len(states),
        drones=len(ids),
        sim_time=len(states) * scenario.dt,
        initial_edges=E0,
        initial_edges_lost=sorted(lost),
        min_fov_margin=None if math.isinf(min_fov) else float(min_fov),
        min_pair_distance_guarded=None if math.isinf(min_guarded) else float(min_guarded),
        min_pair_distance_all=None if math.isinf(min_all) else float(min_all),
        collisions_guarded=len(close_guarded),
        collisions_unguarded=len(close_unguarded),
        qp_status=dict(status),
        solve_us_p50=pct(solve, 50),
        solve_us_p99=pct(solve, 99),
        initial_coverage_cost=cost_at(states[0] if states else None),
        final_coverage_cost=cost_at(states[-1] if states else None),
        wall_time=wall,
        real_time_factor=rtf,
        hover_ticks=dict(sorted(hover.items())),
        stall_hover_ticks=dict(sorted(hover_by_cause[True].items())),
        agent_hover_ticks=dict(sorted(hover_by_cause[False].items())),
        stalled_ticks=stalled_ticks,
        rejected_by_world=rejected,
        messages=rec.total,
        decode_errors=rec.decode_errors,
        truncated=rec.truncated,
        tick_wait_us_p50=pct(waits, 50),
        tick_wait_us_p99=pct(waits, 99),
        guarded_pairs=len(guarded),
        proximity_guarded_pairs=len(by_proximity),
        ticks_relaxed=len(relaxed_ticks),
        max_slack_distance=float(max_slack_distance),
        max_slack_fov=float(max_slack_fov),
        supervisor_events=dict(sorted(events.items())),
    )


def summary_rows(m: RunMetrics) -> list[tuple[str, str]]:
    """(label, value) rows of the human summary."""

    def f(v, fmt="{:.3f}", unit=""):
        return "-" if v is None else fmt.format(v) + unit

    lost = f"{len(m.initial_edges_lost)}" + (f"  {m.initial_edges_lost[:8]}" if m.initial_edges_lost else "")
    status = ", ".join(f"{k} {v}" for k, v in sorted(m.qp_status.items())) or "-"
    hover = ", ".join(f"{k}: {v}" for k, v in m.hover_ticks.items() if v) or "none"
    share = 100.0 * m.ticks_relaxed / m.ticks if m.ticks else 0.0
    return [
        ("scenario", f"{m.scenario}  ({m.mode}, CBF {'on' if m.cbf_enabled else 'off'})"),
        ("run", m.run or "-"),
        ("ticks", f"{m.ticks}  ({m.sim_time:.2f} s sim)"),
        ("drones", str(m.drones)),
        ("initial edges", str(len(m.initial_edges))),
        ("initial edges lost", lost),
        ("min FOV margin", f(m.min_fov_margin, unit=" m")),
        (
            "min pair distance",
            f"{f(m.min_pair_distance_guarded, unit=' m')} guarded, {f(m.min_pair_distance_all, unit=' m')} all",
        ),
        (
            "collisions (< D)",
            f"{m.collisions_guarded} guarded pairs, {m.collisions_unguarded} unguarded pairs",
        ),
        (
            "guarded pairs",
            f"{m.guarded_pairs}  ({m.proximity_guarded_pairs} by proximity rows)",
        ),
        ("QP status", status),
        ("ticks relaxed", f"{m.ticks_relaxed} of {m.ticks}" + (f"  ({share:.1f} %)" if m.ticks else "")),
        ("max distance slack", f"{m.max_slack_distance:.4g}"),
        ("max FOV slack", f"{m.max_slack_fov:.4g}"),
        ("QP solve p50 / p99", f"{f(m.solve_us_p50, '{:.0f}')} / {f(m.solve_us_p99, '{:.0f}')} us"),
        ("coverage cost", f"{f(m.initial_coverage_cost)} -> {f(m.final_coverage_cost)}"),
        ("wall time", f(m.wall_time, "{:.2f}", " s")),
        ("real-time factor", f(m.real_time_factor, "{:.1f}", "x")),
        ("hover ticks", hover),
        (
            "hovers by cause",
            f"{sum(m.agent_hover_ticks.values())} slow agent, {sum(m.stall_hover_ticks.values())} world "
            f"stalled  (world late > stale_after on {m.stalled_ticks} ticks)",
        ),
        ("rejected messages", str(m.rejected_by_world)),
        ("messages recorded", f"{m.messages}" + ("  (TRUNCATED file)" if m.truncated else "")),
    ] + (
        [("supervisor events", ", ".join(f"{k} {v}" for k, v in m.supervisor_events.items()))]
        if m.supervisor_events
        else []
    )
