"""The barrier figure (paper Figs. 7-8): h1, h2 (FOV borders) and h3 (distance) of eq. (3) over time, per
drone and neighbour, from the cmd messages' ``qp.h``; for a run without the CBF, whose QPs report no h,
the same functions evaluated on the ground-truth poses for the initial edges.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from swarm_runtime.bag.plots import style
from swarm_runtime.bag.plots.run import drone_ids, edges, scenario_of
from swarm_runtime.bag.recording import Recording
from swarm_runtime.control import frames
from swarm_runtime.control.cbf import fov_barrier
from swarm_runtime.scenario import Scenario

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.axes import Axes

__all__ = ["HSeries", "barrier_data", "barrier_truth_data", "draw_barriers"]


@dataclass
class HSeries:
    """h = (h1, h2, h3) of eq. (3) of one drone for one neighbour, over the ticks where it was reported."""

    tick: np.ndarray
    t: np.ndarray
    h1: np.ndarray
    h2: np.ndarray
    h3: np.ndarray


def _h_series(rows: list[tuple[int, float, float, float, float]]) -> HSeries:
    a = np.array(rows, dtype=float).reshape(-1, 5)
    return HSeries(a[:, 0].astype(int), a[:, 1], a[:, 2], a[:, 3], a[:, 4])


def barrier_data(rec: Recording) -> dict[int, dict[int, HSeries]]:
    """Per drone, per neighbour: the ``qp.h`` values of the drone's cmd messages.

    Every drone with cmd messages gets an entry, empty if its QPs never reported a neighbour (no
    neighbour detected, or the CBF off).
    """
    out: dict[int, dict[int, HSeries]] = {}
    for drone, cmds in rec.commands().items():
        rows: dict[int, list[tuple[int, float, float, float, float]]] = {}
        for tick, cmd in cmds:
            for j, h1, h2, h3, *_ in cmd.qp.h:  # h4 (the range row) is not plotted
                rows.setdefault(int(j), []).append((tick, cmd.t, h1, h2, h3))
        out[drone] = {j: _h_series(rows[j]) for j in sorted(rows)}
    return out


def barrier_truth_data(rec: Recording, scenario: Scenario | None = None) -> dict[int, dict[int, HSeries]]:
    """Per drone i, per neighbour j with an initial edge (i, j): eq. (3) evaluated on the world/state poses
    (what h would have been, whether or not a QP guarded the edge). For runs without the CBF."""
    scenario = scenario if scenario is not None else scenario_of(rec)
    states = rec.world_states()
    tan_half = scenario.cbf.half_fov_tan
    D = scenario.cbf.safe_distance
    initial = edges(states[0] if states else None)
    rows: dict[tuple[int, int], list[tuple[int, float, float, float, float]]] = {e: [] for e in initial}
    for ws in states:
        poses = {int(p[0]): (p[1], p[2], p[3]) for p in ws.poses}
        for i, j in initial:
            if i in poses and j in poses:
                x, y = frames.world_to_body(poses[i], poses[j][:2])
                rows[(i, j)].append((ws.tick, ws.t, *fov_barrier(x, y, tan_half, D)))
    out: dict[int, dict[int, HSeries]] = {i: {} for i in drone_ids(rec, scenario)}
    for (i, j), r in rows.items():
        out.setdefault(i, {})[j] = _h_series(r)
    return out


def _gaps(tick: np.ndarray, *series: np.ndarray) -> tuple[np.ndarray, ...]:
    """Insert NaN where ticks jump, so a line is broken where a neighbour was not reported."""
    if len(tick) < 2:
        return series
    breaks = np.nonzero(np.diff(tick) > 1)[0] + 1
    if not len(breaks):
        return series
    return tuple(np.insert(s.astype(float), breaks, np.nan) for s in series)


def _end_labels(ax: Axes, items: list[tuple[float, float, str, str]]) -> None:
    """Label lines at their right end: ``items`` = (t_end, value, text, colour). Labels of lines ending
    at (nearly) the same value are merged, then spread so none overlaps."""
    if not items:
        return
    lo, hi = ax.get_ylim()
    tol = 0.015 * (hi - lo)
    items = sorted(items, key=lambda it: it[1])
    merged: list[list[Any]] = []
    for t_end, v, text, color in items:
        if merged and abs(v - merged[-1][1]) <= tol:
            merged[-1][2] += f", {text}"
            merged[-1][3] = "#333333"
        else:
            merged.append([t_end, v, text, color])
    gap = 0.085 * (hi - lo)
    if len(merged) > 8 or (len(merged) - 1) * gap > 0.95 * (hi - lo):
        return  # too many to label legibly: the legend has to do
    ys = [m[1] for m in merged]
    for k in range(1, len(ys)):
        ys[k] = max(ys[k], ys[k - 1] + gap)
    top = hi - 0.03 * (hi - lo)
    if ys[-1] > top:  # spread downwards from the top instead, keeping every label inside the axes
        ys[-1] = top
        for k in range(len(ys) - 2, -1, -1):
            ys[k] = min(ys[k], ys[k + 1] - gap)
    t_last = max(m[0] for m in merged)
    for (t_end, v, text, color), y in zip(merged, ys, strict=True):
        # lines that run to the end are labelled in the margin right of the axes, others where they stop
        at_end = t_end >= t_last - 1e-9
        ax.annotate(
            text,
            (t_end, v),
            xytext=(1.006, y) if at_end else (t_end, y),
            textcoords=("axes fraction", "data") if at_end else "data",
            xycoords="data",
            ha="left",
            va="center",
            fontsize=7.5,
            color=color,
            annotation_clip=False,
        )


def draw_barriers(
    data: dict[int, dict[int, HSeries]],
    title: str,
    path: Path,
    *,
    source: str = "cmd",
) -> Path:
    """h1, h2 (left: FOV borders, m) and h3 (right: distance, m²) per drone, a line per neighbour and
    component, with h = 0 marked (Figs. 7-8). ``source`` says where h came from (``cmd`` or ``truth``).

    Lines of different neighbours often coincide (symmetric formations): earlier neighbours are drawn
    wider, and each line is labelled at its right end (``h1[j]``: h1 for neighbour j)."""
    from matplotlib.lines import Line2D

    drones = sorted(data)
    neighbours = sorted({j for per in data.values() for j in per} | set(drones))
    colors = style.colors(neighbours)
    rows = max(1, len(drones))
    heights = [1.0 if data.get(d) else 0.22 for d in drones] or [1.0]
    fig = style.figure(12.5, 1.5 + 2.1 * sum(heights))
    axes = fig.subplots(rows, 2, sharex=True, squeeze=False, gridspec_kw={"height_ratios": heights})
    for r, drone in enumerate(drones or [None]):
        ax_fov, ax_dist = axes[r]
        per = data.get(drone, {}) if drone is not None else {}
        label = f"drone {drone}" if drone is not None else "no drone"
        if not per:
            why = (
                "no neighbour in its QP (it detected none)" if source == "cmd" else "no initial edge from it"
            )
            for ax in (ax_fov, ax_dist):
                ax.set_axis_off()
            ax_fov.text(
                0.0, 0.5, f"{label}: {why}, so no h", transform=ax_fov.transAxes, va="center", color="#555555"
            )
            continue
        for ax in (ax_fov, ax_dist):
            ax.axhline(0.0, color="black", lw=1.0, ls=":", zorder=1)
            ax.grid(True, lw=0.4, alpha=0.5)
        ends: tuple[list[Any], list[Any]] = ([], [])
        for k, (j, s) in enumerate(per.items()):
            width = max(1.1, 3.0 - 0.9 * k)
            t, h1, h2, h3 = _gaps(s.tick, s.t, s.h1, s.h2, s.h3)
            ax_fov.plot(t, h1, color=colors[j], ls="-", lw=width, alpha=0.9, solid_capstyle="butt")
            ax_fov.plot(t, h2, color=colors[j], ls="--", lw=width, alpha=0.9, dash_capstyle="butt")
            ax_dist.plot(t, h3, color=colors[j], ls="-", lw=width, alpha=0.9, solid_capstyle="butt")
            if len(s.t):
                ends[0].append((float(s.t[-1]), float(s.h1[-1]), f"h1[{j}]", colors[j]))
                ends[0].append((float(s.t[-1]), float(s.h2[-1]), f"h2[{j}]", colors[j]))
                ends[1].append((float(s.t[-1]), float(s.h3[-1]), f"h3[{j}]", colors[j]))
        for ax in (ax_fov, ax_dist):
            lo, hi = ax.get_ylim()
            if lo > 0:  # keep h = 0 in view: the distance to the border is what matters
                ax.set_ylim(-0.05 * hi, hi)
        _end_labels(ax_fov, ends[0])
        _end_labels(ax_dist, ends[1])
        ax_fov.set_ylabel(f"{label}\nh1, h2 (m)")
        ax_dist.set_ylabel("h3 (m²)")
    top = next((r for r, d in enumerate(drones) if data.get(d)), 0)
    axes[top][0].set_title(
        "FOV borders: h1 = t·x + y (left), h2 = t·x − y (right), t = tan(β/2)", fontsize=9.5
    )
    axes[top][1].set_title("safe distance: h3 = x² + y² − D²", fontsize=9.5)
    for ax in axes[-1]:
        ax.set_xlabel("sim time t (s)")
    last = max((r for r, d in enumerate(drones) if data.get(d)), default=None)
    if last is not None and last != rows - 1:  # the bottom row is blank: label the last real one
        for ax in axes[last]:
            ax.set_xlabel("sim time t (s)")
            ax.xaxis.set_tick_params(labelbottom=True)
    used = [j for j in neighbours if any(j in p for p in data.values())]
    handles = [Line2D([], [], color=colors[j], lw=2, label=f"neighbour {j}") for j in used]
    handles += [
        Line2D([], [], color="#555555", ls="-", label="h1 (left border), h3"),
        Line2D([], [], color="#555555", ls="--", label="h2 (right border)"),
        Line2D([], [], color="black", ls=":", label="h = 0 (border of the safe set)"),
    ]
    fig.legend(handles=handles, loc="outside lower center", ncols=min(len(handles), 6), fontsize=8.5)
    note = (
        "h from the cmd messages' qp.h (what each QP saw)"
        if source == "cmd"
        else "h evaluated on the world/state poses for the initial edges (CBF off: the QPs report no h)"
    )
    fig.suptitle(
        f"{title}: control barrier functions h of eq. (3)\n{note}; hk[j] = component k for neighbour j",
        fontsize=11,
    )
    return style.save(fig, path)
