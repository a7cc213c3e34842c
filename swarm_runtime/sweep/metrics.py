"""A sweep's figures: one row per run, and the summary per drone count and variant.

A run's figures come from :func:`swarm_runtime.bag.metrics.compute`, the function behind ``swarm run``'s
summary, applied to the run's world states and commands (a recording, or the in-process engine's
:class:`~swarm_runtime.sweep.engine.InMemoryRun`, which reads the same way). Only what that summary lacks is
computed here: the initial edges still present at the end and the formation's rotation. ``relaxed_share``
is ``ticks_relaxed / ticks``, the share ``swarm run``'s summary prints.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from swarm_runtime.bag.metrics import compute
from swarm_runtime.scenario import Scenario
from swarm_runtime.sweep.sensing import sensing_errors
from swarm_runtime.wire.messages import WorldState

__all__ = ["COLUMNS", "formation_rotation", "run_row", "summarize"]

#: Columns of ``results.csv``, in order.
COLUMNS = (
    "variant",
    "level",
    "n",
    "seed",
    "status",
    "ticks",
    "initial_edges",
    "edges_kept_end",
    "edges_kept_run",
    "guarded_pairs",
    "min_distance_all",
    "min_distance_guarded",
    "collisions",
    "collisions_guarded",
    "collisions_unguarded",
    "collisions_beyond_bound",
    "collision_error_ratio",
    "sense_max_range_error",
    "sense_max_bearing_error_deg",
    "sense_max_position_error",
    "sense_max_error_now",
    "camera_recall",
    "ticks_relaxed",
    "relaxed_share",
    "hold",
    "max_slack_fov",
    "max_slack_distance",
    "solve_us_p50",
    "solve_us_p99",
    "cost_start",
    "cost_end",
    "rotation_deg",
    "rotation_min_deg",
    "rotation_max_deg",
    "wall_time",
    "engine",
    "error",
)


def formation_rotation(states: Sequence[WorldState]) -> dict[int, float]:
    """The signed angle each drone sweeps about the formation's centroid over the run, degrees.

    At every tick the centroid is the mean of the drones' positions then; a drone's angle about it is
    unwrapped from tick to tick (each step taken as the smallest turn), so a full lap counts 360.
    Positive is counter-clockwise (the room's x to y).

    Parameters
    ----------
    states : sequence of WorldState
        The run's world states, by tick.

    Returns
    -------
    dict of int to float
        Drone id -> swept angle, degrees.
    """
    if not states:
        return {}
    ids = [int(r[0]) for r in states[0].poses]
    xy = np.array([[(r[1], r[2]) for r in st.poses] for st in states], dtype=float)  # (ticks, n, 2)
    rel = xy - xy.mean(axis=1, keepdims=True)
    angle = np.unwrap(np.arctan2(rel[:, :, 1], rel[:, :, 0]), axis=0)
    swept = np.degrees(angle[-1] - angle[0])
    return {i: float(a) for i, a in zip(ids, swept, strict=True)}


def run_row(
    rec: Any, scenario: Scenario, *, variant: str, seed: int, wall_time: float, engine: str, level: str = ""
) -> dict:
    """The ``results.csv`` row of one run.

    Parameters
    ----------
    rec : Recording or InMemoryRun
        The run's world states and commands.
    scenario : Scenario
        The scenario that ran.
    variant, seed : str, int
        The run's labels.
    level : str
        The run's level (sweeps with ``[levels]``; ``""`` otherwise).
    wall_time : float
        Wall time of the run, s.
    engine : str
        ``"inprocess"`` or ``"distributed"``.

    Returns
    -------
    dict
        Keys :data:`COLUMNS`.
    """
    m = compute(rec, scenario)
    states = rec.world_states()
    initial = set(m.initial_edges)
    final = {tuple(e) for e in states[-1].edges} if states else set()
    rotation = formation_rotation(states)
    sensed = sensing_errors(rec, scenario)
    row = {
        "variant": variant,
        "level": level,
        "n": m.drones,
        "seed": seed,
        "status": "ok",
        "ticks": m.ticks,
        "initial_edges": len(initial),
        "edges_kept_end": len(initial & final),
        "edges_kept_run": len(initial) - len(m.initial_edges_lost),
        "guarded_pairs": m.guarded_pairs,
        "min_distance_all": m.min_pair_distance_all,
        "min_distance_guarded": m.min_pair_distance_guarded,
        "collisions": m.collisions_guarded + m.collisions_unguarded,
        "collisions_guarded": m.collisions_guarded,
        "collisions_unguarded": m.collisions_unguarded,
        # With a [sensor]: what the world injected, and whether it explains the collisions (sweep/sensing.py).
        "collisions_beyond_bound": sensed.collisions_beyond_bound,
        "collision_error_ratio": sensed.collision_error_ratio,
        "sense_max_range_error": sensed.max_range_error,
        "sense_max_bearing_error_deg": sensed.max_bearing_error_deg,
        "sense_max_position_error": sensed.max_position_error,
        "sense_max_error_now": sensed.max_error_now,
        "camera_recall": sensed.camera_recall,
        "ticks_relaxed": m.ticks_relaxed,
        "relaxed_share": m.ticks_relaxed / m.ticks if m.ticks else 0.0,
        "hold": m.qp_status.get("hold", 0),
        "max_slack_fov": m.max_slack_fov,
        "max_slack_distance": m.max_slack_distance,
        "solve_us_p50": m.solve_us_p50,
        "solve_us_p99": m.solve_us_p99,
        "cost_start": m.initial_coverage_cost,
        "cost_end": m.final_coverage_cost,
        "rotation_deg": statistics.fmean(rotation.values()) if rotation else None,
        "rotation_min_deg": min(rotation.values()) if rotation else None,
        "rotation_max_deg": max(rotation.values()) if rotation else None,
        "wall_time": wall_time,
        "engine": engine,
        "error": "",
    }
    return row


def _num(row: Mapping[str, Any], key: str) -> float | None:
    value = row.get(key)
    if value in (None, ""):
        return None
    out = float(value)
    return out if math.isfinite(out) else None


def _stats(values: Iterable[float | None], worst: str) -> dict[str, float | None]:
    vals = [v for v in values if v is not None]
    if not vals:
        return {"median": None, "worst": None}
    return {
        "median": float(statistics.median(vals)),
        "worst": float(min(vals) if worst == "min" else max(vals)),
    }


def summarize(rows: Sequence[Mapping[str, Any]], safe_distance: float | None = None) -> dict[str, Any]:
    """Per variant, level and drone count: median and worst edges kept, collisions (and those beyond the
    error bound), relaxed share, min distances.

    Parameters
    ----------
    rows : sequence of mappings
        ``results.csv`` rows (values may be strings, as read back from the CSV).
    safe_distance : float, optional
        D, reported beside the distances.

    Returns
    -------
    dict
        ``{"groups": [{"variant", "level", "n", "runs", "failed", "edges_kept_run_share": {median, worst}, ...}],
        "safe_distance": D}``; a share of edges kept is kept / initial per run (worst = least), a
        collision count is the pairs closer than D per run (worst = most).
    """
    groups: dict[tuple[str, str, int], list[Mapping[str, Any]]] = {}
    for row in rows:
        groups.setdefault((str(row["variant"]), str(row.get("level") or ""), int(row["n"])), []).append(row)
    out = []
    for (variant, level, n), members in sorted(groups.items()):
        ok = [r for r in members if r.get("status") == "ok"]

        def share(r: Mapping[str, Any], key: str) -> float | None:
            initial = _num(r, "initial_edges")
            kept = _num(r, key)
            return None if not initial or kept is None else kept / initial

        out.append(
            {
                "variant": variant,
                "level": level,
                "n": n,
                "runs": len(ok),
                "failed": len(members) - len(ok),
                "edges_kept_run_share": _stats((share(r, "edges_kept_run") for r in ok), "min"),
                "edges_kept_end_share": _stats((share(r, "edges_kept_end") for r in ok), "min"),
                "edges_kept_run": _stats((_num(r, "edges_kept_run") for r in ok), "min"),
                "collisions": _stats((_num(r, "collisions") for r in ok), "max"),
                "runs_with_collision": sum(1 for r in ok if (_num(r, "collisions") or 0) > 0),
                "collisions_unguarded": _stats((_num(r, "collisions_unguarded") for r in ok), "max"),
                "collisions_beyond_bound": _stats((_num(r, "collisions_beyond_bound") for r in ok), "max"),
                "camera_recall": _stats((_num(r, "camera_recall") for r in ok), "min"),
                "relaxed_share": _stats((_num(r, "relaxed_share") for r in ok), "max"),
                "min_distance_all": _stats((_num(r, "min_distance_all") for r in ok), "min"),
                "min_distance_guarded": _stats((_num(r, "min_distance_guarded") for r in ok), "min"),
                "max_slack_distance": _stats((_num(r, "max_slack_distance") for r in ok), "max"),
            }
        )
    return {"safe_distance": safe_distance, "groups": out}
