"""The distance figure: the minimum pair distance over time, of the guarded pairs (an initial detection
edge either way) and of all pairs, against the safe distance D.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from swarm_runtime.bag.plots import style
from swarm_runtime.bag.plots.run import drone_ids, scenario_of
from swarm_runtime.bag.recording import Recording
from swarm_runtime.scenario import Scenario

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.axes import Axes

__all__ = ["DistanceData", "distance_axes", "distance_data", "draw_distance", "finish_distance_axes"]


@dataclass
class DistanceData:
    """Minimum pair distance per world/state tick (NaN where a set of pairs is empty), against D."""

    tick: np.ndarray
    t: np.ndarray
    min_all: np.ndarray
    min_guarded: np.ndarray
    safe_distance: float
    guarded_pairs: list[tuple[int, int]]
    pair_distance: dict[tuple[int, int], np.ndarray]


def distance_data(rec: Recording, scenario: Scenario | None = None) -> DistanceData:
    """Distances of every unordered pair of drones over time; guarded pairs are those with an initial
    detection edge in either direction (as in :mod:`metrics`)."""
    scenario = scenario if scenario is not None else scenario_of(rec)
    states = rec.world_states()
    ids = drone_ids(rec, scenario)
    pairs = [(a, b) for n, a in enumerate(ids) for b in ids[n + 1 :]]
    guarded = sorted({(min(i, j), max(i, j)) for i, j in states[0].edges} if states else set())
    dist = {p: np.full(len(states), np.nan) for p in pairs}
    for k, ws in enumerate(states):
        pos = {int(p[0]): (p[1], p[2]) for p in ws.poses}
        for a, b in pairs:
            if a in pos and b in pos:
                dist[(a, b)][k] = math.hypot(pos[a][0] - pos[b][0], pos[a][1] - pos[b][1])

    def nanmin(keys: list[tuple[int, int]]) -> np.ndarray:
        if not keys:
            return np.full(len(states), np.nan)
        stack = np.vstack([dist[p] for p in keys])
        out = np.full(len(states), np.nan)
        ok = ~np.all(np.isnan(stack), axis=0)
        out[ok] = np.nanmin(stack[:, ok], axis=0)
        return out

    return DistanceData(
        tick=np.array([ws.tick for ws in states], dtype=int),
        t=np.array([ws.t for ws in states], dtype=float),
        min_all=nanmin(pairs),
        min_guarded=nanmin([p for p in guarded if p in dist]),
        safe_distance=float(scenario.cbf.safe_distance),
        guarded_pairs=guarded,
        pair_distance=dist,
    )


def distance_axes(ax: Axes, data: DistanceData, label: str = "", color: str | None = None) -> None:
    suffix = f" ({label})" if label else ""
    has_guarded = not np.all(np.isnan(data.min_guarded))
    same = has_guarded and np.allclose(data.min_guarded, data.min_all, equal_nan=True)
    if has_guarded:
        what = "all pairs (every pair guarded)" if same else "guarded pairs"
        ax.plot(data.t, data.min_guarded, lw=1.8, color=color or "#1f77b4", label=f"{what}{suffix}")
    if not same and not np.all(np.isnan(data.min_all)):
        ax.plot(data.t, data.min_all, lw=1.2, ls="--", color=color or "#7f7f7f", label=f"all pairs{suffix}")


def finish_distance_axes(ax: Axes, D: float) -> None:
    ax.axhline(D, color="#d62728", lw=1.2, ls="-.", label=f"D = {D:g} m (safe distance)")
    top = ax.get_ylim()[1]
    ax.axhspan(0.0, D, color="#d62728", alpha=0.07, lw=0)
    ax.set_ylim(0.0, max(top, 1.3 * D))
    style.time_axis(ax, "min pair distance (m)")


def draw_distance(data: DistanceData, title: str, path: Path) -> Path:
    """Minimum pair distance over time (guarded pairs, all pairs) against the safe distance D."""
    fig = style.figure(10.0, 4.6)
    ax = fig.add_subplot()
    distance_axes(ax, data)
    if data.pair_distance and not np.all(np.isnan(data.min_all)):
        k = int(np.nanargmin(data.min_all))
        pair = min(data.pair_distance, key=lambda p: np.nan_to_num(data.pair_distance[p][k], nan=np.inf))
        ax.plot(data.t[k], data.min_all[k], "v", color="black", ms=7, zorder=5)
        ax.annotate(
            f"min {data.min_all[k]:.3f} m (drones {pair[0]}, {pair[1]}) at t = {data.t[k]:.1f} s",
            (data.t[k], data.min_all[k]),
            xytext=(0, -16),
            textcoords="offset points",
            ha="left" if k < len(data.t) / 2 else "right",
            fontsize=8.5,
        )
    else:
        ax.text(0.5, 0.5, "fewer than two drones: no pair", transform=ax.transAxes, ha="center")
    finish_distance_axes(ax, data.safe_distance)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8.5)
    guarded = ", ".join(f"{a}-{b}" for a, b in data.guarded_pairs) or "none"
    ax.set_title(
        f"{title}: closest approach\nguarded pairs (an initial edge either way): {guarded}", fontsize=11
    )
    return style.save(fig, path)
