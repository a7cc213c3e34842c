"""The comparison figure of two runs: both trajectories side by side on top (e.g. the paper's Figs. 9
and 10), the closest approach and the coverage cost of both below.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from swarm_runtime.bag.plots import style
from swarm_runtime.bag.plots.coverage import COST_LABEL, CoverageData
from swarm_runtime.bag.plots.distance import DistanceData, distance_axes, finish_distance_axes
from swarm_runtime.bag.plots.trajectories import (
    TrajectoryData,
    arrow_handler,
    room_aspect,
    run_subtitle,
    trajectory_axes,
)

__all__ = ["Parts", "draw_comparison"]

#: What the comparison draws of one run: (title, trajectories, distances, coverage or None).
Parts = tuple[str, TrajectoryData, DistanceData, CoverageData | None]


def draw_comparison(
    a: Parts,
    b: Parts,
    path: Path,
) -> Path:
    """Two runs side by side: trajectories on top (e.g. Fig. 9 vs Fig. 10), min distance and coverage cost
    of both below."""
    runs = (a, b)
    aspect = room_aspect(a[1].bounds)
    with_cov = all(r[3] is not None for r in runs)
    fig = style.figure(15.0, 6.0 * aspect + 5.2)
    grid = fig.add_gridspec(2, 2, height_ratios=[6.0 * aspect + 0.6, 3.4])
    handles: list[Any] = []
    top_axes = []
    for k, (label, traj, _, _) in enumerate(runs):
        ax = fig.add_subplot(
            grid[0, k], sharex=top_axes[0] if top_axes else None, sharey=top_axes[0] if top_axes else None
        )
        top_axes.append(ax)
        handles += trajectory_axes(ax, traj, legend=False)
        ax.set_title(f"{'AB'[k]}: {label}\n{run_subtitle(traj)}", fontsize=10.5)
    unique: dict[str, Any] = {}
    for h in handles:  # both runs' entries once each: the drones first, by id, then the symbols
        unique.setdefault(h.get_label(), h)
    drones = sorted((lb for lb in unique if lb.startswith("drone ")), key=lambda lb: int(lb.split()[1]))
    ordered = [unique[lb] for lb in drones] + [h for lb, h in unique.items() if lb not in drones]
    fig.legend(handles=ordered, loc="outside right upper", fontsize=8.5, handler_map=arrow_handler())
    styles = ("#222222", "#9467bd")  # not drone colours: these are runs A and B
    ax_d = fig.add_subplot(grid[1, 0] if with_cov else grid[1, :])
    for k, (_, _, dist, _) in enumerate(runs):
        distance_axes(ax_d, dist, label=f"{'AB'[k]}", color=styles[k])
    finish_distance_axes(ax_d, a[2].safe_distance)
    ax_d.set_title("closest approach", fontsize=10)
    ax_d.legend(loc="upper center", bbox_to_anchor=(0.5, -0.2), fontsize=8, ncols=3)
    if with_cov:
        ax_c = fig.add_subplot(grid[1, 1])
        for k, (_, _, _, cov) in enumerate(runs):
            assert cov is not None
            ax_c.plot(cov.t, cov.cost, color=styles[k], lw=1.6, label=f"{'AB'[k]}")
        style.time_axis(ax_c, COST_LABEL)
        ax_c.set_title("coverage cost (lower is better)", fontsize=10)
        ax_c.legend(loc="upper center", bbox_to_anchor=(0.5, -0.2), fontsize=8, ncols=2)
    fig.suptitle(f"A: {a[0]}   vs   B: {b[0]}", fontsize=12)
    return style.save(fig, path)
