"""The trajectory figure (paper Figs. 6 and 10): paths with heading arrows, FOV wedges at start and end,
the initial detection edges as arrows, waypoint goals, the room.

:func:`trajectory_data` is pure (recording -> arrays); :func:`draw_trajectories` writes the PNG;
:func:`trajectory_axes` draws one run into given axes (the side-by-side comparison draws two).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from swarm_runtime.bag.plots import style
from swarm_runtime.bag.plots.run import edges, even_indices, scenario_of
from swarm_runtime.bag.recording import Recording
from swarm_runtime.scenario import Scenario

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.axes import Axes

__all__ = [
    "DroneTrack",
    "TrajectoryData",
    "draw_trajectories",
    "room_aspect",
    "run_subtitle",
    "trajectory_axes",
    "trajectory_data",
]

#: Radius of the FOV wedges drawn on the trajectories, m (the real detection range is much longer).
FOV_RADIUS = 0.6
#: Length of the heading arrows, m.
HEADING_LENGTH = 0.22


@dataclass
class DroneTrack:
    """One drone's ground-truth path: arrays over the ticks where the world state holds it."""

    id: int
    tick: np.ndarray
    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    theta: np.ndarray


@dataclass
class TrajectoryData:
    """What the trajectory figure draws."""

    tracks: dict[int, DroneTrack]
    initial_edges: list[tuple[int, int]]
    final_edges: list[tuple[int, int]]
    bounds: np.ndarray
    beta_deg: float
    goals: dict[int, tuple[float, float]] = field(default_factory=dict)

    @property
    def initial_edges_kept(self) -> int:
        final = set(self.final_edges)
        return sum(1 for e in self.initial_edges if e in final)


def trajectory_data(rec: Recording, scenario: Scenario | None = None) -> TrajectoryData:
    """Per drone, the poses of the world/state messages (tick, t, x, y, theta), plus the first and last
    tick's detection edges, the room and the FOV angle."""
    scenario = scenario if scenario is not None else scenario_of(rec)
    states = rec.world_states()
    rows: dict[int, list[tuple[int, float, float, float, float]]] = {}
    for ws in states:
        for i, x, y, th in ws.poses:
            rows.setdefault(int(i), []).append((ws.tick, ws.t, x, y, th))
    tracks = {}
    for i in sorted(rows):
        a = np.array(rows[i], dtype=float)
        tracks[i] = DroneTrack(i, a[:, 0].astype(int), a[:, 1], a[:, 2], a[:, 3], a[:, 4])
    goals = {
        d.id: (float(d.task.goal[0]), float(d.task.goal[1]))
        for d in scenario.drones
        if d.task.kind == "waypoint" and d.task.goal is not None
    }
    return TrajectoryData(
        tracks=tracks,
        initial_edges=edges(states[0] if states else None),
        final_edges=edges(states[-1] if states else None),
        bounds=np.array(scenario.world.bounds, dtype=float),
        beta_deg=float(scenario.cbf.beta_deg),
        goals=goals,
    )


def heading_marks(
    track: DroneTrack, spacing: float, turn: float = math.radians(35.0), cap: int = 40
) -> list[int]:
    """Indices where to draw heading arrows: every ``spacing`` m of path, and where the heading turned by
    ``turn`` since the last arrow; the first and last sample always."""
    n = len(track.x)
    if n == 0:
        return []
    marks = [0]
    run = 0.0
    for k in range(1, n):
        run += math.hypot(track.x[k] - track.x[k - 1], track.y[k] - track.y[k - 1])
        dth = abs(math.remainder(track.theta[k] - track.theta[marks[-1]], 2 * math.pi))
        if run >= spacing or dth >= turn:
            marks.append(k)
            run = 0.0
    if marks[-1] != n - 1:
        marks.append(n - 1)
    if len(marks) > cap:
        keep = even_indices(len(marks), cap)
        marks = [marks[k] for k in keep]
    return marks


def _nice_step(span: float, parts: int = 6) -> float:
    """A round time step (1, 2 or 5 times a power of ten) cutting ``span`` into about ``parts`` pieces."""
    if span <= 0:
        return 1.0
    raw = span / parts
    power = 10.0 ** math.floor(math.log10(raw))
    return next(m * power for m in (1.0, 2.0, 5.0, 10.0) if m * power >= raw)


def _time_marks(tr: DroneTrack, step: float, min_gap: float = 0.35) -> list[int]:
    """Indices of the samples at t = step, 2 step, ..., skipping any within ``min_gap`` m of the last mark,
    the start or the end (a drone that parks would pile its labels up)."""
    if len(tr.t) < 2:
        return []
    out: list[int] = []
    last = (tr.x[0], tr.y[0])
    end = (tr.x[-1], tr.y[-1])
    k = 1
    while k * step < tr.t[-1]:
        n = int(np.searchsorted(tr.t, k * step))
        k += 1
        if n >= len(tr.t) - 1:
            break
        p = (tr.x[n], tr.y[n])
        if math.dist(p, last) >= min_gap and math.dist(p, end) >= min_gap:
            out.append(n)
            last = p
    return out


def _label_direction(tr: DroneTrack, others: Sequence[tuple[float, float]] = ()) -> tuple[float, float]:
    """Unit vector (screen axes) for the id label at the start: of 8 directions, the one farthest in angle
    from the heading (the wedge), from the first 0.3 m of the path and from the edges to ``others``."""
    busy = [tr.theta[0]]
    d = np.hypot(tr.x - tr.x[0], tr.y - tr.y[0])
    far = np.nonzero(d >= 0.3)[0]
    if len(far):
        busy.append(math.atan2(tr.y[far[0]] - tr.y[0], tr.x[far[0]] - tr.x[0]))
    busy += [math.atan2(oy - tr.y[0], ox - tr.x[0]) for ox, oy in others]

    def clearance(a: float) -> float:
        return min(abs(math.remainder(a - b, 2 * math.pi)) for b in busy)

    # candidates from straight up, counter-clockwise: ties go to the first (up, then up-left, ...)
    best = max((math.pi / 2 + k * math.pi / 4 for k in range(8)), key=lambda a: round(clearance(a), 6))
    return (math.cos(best), math.sin(best))


def trajectory_axes(ax: Axes, data: TrajectoryData, *, legend: bool = True) -> list[Any]:
    """Draw one run's trajectories into ``ax``; returns the legend handles."""
    from matplotlib import patheffects
    from matplotlib.lines import Line2D
    from matplotlib.patches import FancyArrowPatch, Patch, Wedge

    colors = style.colors(list(data.tracks))
    half = data.beta_deg / 2.0
    b = np.vstack([data.bounds, data.bounds[:1]])
    ax.plot(b[:, 0], b[:, 1], color="black", lw=1.2, zorder=1)
    extent = max(np.ptp(data.bounds[:, 0]), np.ptp(data.bounds[:, 1]), 1.0)
    handles: list[Any] = []
    for i, tr in data.tracks.items():
        c = colors[i]
        ax.plot(tr.x, tr.y, color=c, lw=1.6, zorder=3)
        handles.append(Line2D([], [], color=c, lw=2, label=f"drone {i}"))
        length = float(np.sum(np.hypot(np.diff(tr.x), np.diff(tr.y)))) if len(tr.x) > 1 else 0.0
        marks = heading_marks(tr, spacing=max(length / 12.0, 0.05 * extent, 0.3))
        if marks:
            mx, my, mth = tr.x[marks], tr.y[marks], tr.theta[marks]
            ax.quiver(
                mx,
                my,
                HEADING_LENGTH * np.cos(mth),
                HEADING_LENGTH * np.sin(mth),
                angles="xy",
                scale_units="xy",
                scale=1.0,
                color=c,
                width=0.0035,
                headwidth=4,
                headlength=4,
                zorder=4,
            )
        for k, (alpha, dashes) in ((0, (0.13, "--")), (len(tr.x) - 1, (0.30, "-"))):
            deg = math.degrees(tr.theta[k])
            ax.add_patch(
                Wedge(
                    (tr.x[k], tr.y[k]),
                    FOV_RADIUS,
                    deg - half,
                    deg + half,
                    facecolor=c,
                    edgecolor=c,
                    alpha=alpha,
                    lw=1.0,
                    ls=dashes,
                    zorder=2,
                )
            )
        ax.plot(tr.x[0], tr.y[0], "o", mfc="white", mec=c, mew=1.6, ms=7, zorder=5)
        ax.plot(tr.x[-1], tr.y[-1], "o", color=c, ms=7, zorder=5)
        # the id next to the start, away from both the heading (the wedge) and the path
        partners = {j for a, j in data.initial_edges if a == i} | {a for a, j in data.initial_edges if j == i}
        others = [(data.tracks[j].x[0], data.tracks[j].y[0]) for j in partners if j in data.tracks and j != i]
        away = _label_direction(tr, others)
        ax.annotate(
            str(i),
            (tr.x[0], tr.y[0]),
            xytext=(13 * away[0], 13 * away[1]),
            textcoords="offset points",
            ha="center",
            va="center",
            fontsize=9,
            fontweight="bold",
            color=c,
            zorder=6,
            path_effects=[patheffects.withStroke(linewidth=2.5, foreground="white")],
        )
    many = len(data.initial_edges) > 12  # a dense graph: keep the edges from hiding the paths
    t_span = max((float(tr.t[-1] - tr.t[0]) for tr in data.tracks.values() if len(tr.t)), default=0.0)
    step = _nice_step(t_span)
    marks_drawn = 0
    if len(data.tracks) <= 4:  # a label per mark would bury a big swarm
        for i, tr in data.tracks.items():
            for n in _time_marks(tr, step):
                marks_drawn += 1
                ax.plot(tr.x[n], tr.y[n], "o", ms=3.5, color=colors[i], mec="white", mew=0.6, zorder=5)
                ax.annotate(
                    f"{tr.t[n]:g} s",
                    (tr.x[n], tr.y[n]),
                    xytext=(4, 4),
                    textcoords="offset points",
                    fontsize=6.5,
                    color=colors[i],
                    zorder=6,
                    path_effects=[patheffects.withStroke(linewidth=2.0, foreground="white")],
                )
    for i, j in data.initial_edges:
        if i not in data.tracks or j not in data.tracks:
            continue
        a, bj = data.tracks[i], data.tracks[j]
        ax.add_patch(
            FancyArrowPatch(
                (a.x[0], a.y[0]),
                (bj.x[0], bj.y[0]),
                arrowstyle="-|>",
                mutation_scale=7 if many else 11,
                connectionstyle="arc3,rad=0.08" if many else "arc3,rad=0.15",
                shrinkA=5,
                shrinkB=5,
                color=colors[i],
                lw=0.5 if many else 1.0,
                alpha=0.35 if many else 0.85,
                zorder=2 if many else 4,
            )
        )
    for i, (gx, gy) in data.goals.items():
        ax.plot(gx, gy, "*", color=colors.get(i, "black"), ms=13, mec="black", mew=0.6, zorder=5)
    grey = "#555555"
    handles += [
        Line2D([], [], marker="o", ls="", mfc="white", mec=grey, mew=1.6, label="start"),
        Line2D([], [], marker="o", ls="", color=grey, label="end"),
        Line2D([], [], marker=r"$\rightarrow$", ls="", color=grey, ms=12, label="heading (where it faces)"),
        Patch(
            facecolor=grey,
            alpha=0.13,
            edgecolor=grey,
            ls="--",
            label=f"FOV at start (β = {data.beta_deg:g}°)",
        ),
        Patch(facecolor=grey, alpha=0.30, edgecolor=grey, label="FOV at end"),
        FancyArrowPatch(
            (0, 0),
            (1, 0),
            arrowstyle="-|>",
            mutation_scale=11,
            color=grey,
            label="initial edge i→j (i sees j)",
        ),
        Line2D([], [], color="black", lw=1.2, label="room bounds"),
    ]
    if marks_drawn:
        handles.append(
            Line2D([], [], marker="o", ls="", ms=3.5, color=grey, label=f"position every {step:g} s")
        )
    if data.goals:
        handles.append(
            Line2D([], [], marker="*", ls="", color=grey, mec="black", ms=12, label="waypoint goal")
        )
    pad = 0.04 * extent
    ax.set_xlim(data.bounds[:, 0].min() - pad, data.bounds[:, 0].max() + pad)
    ax.set_ylim(data.bounds[:, 1].min() - pad, data.bounds[:, 1].max() + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.grid(True, lw=0.4, alpha=0.5)
    if legend:
        ax.legend(
            handles=handles,
            loc="upper left",
            bbox_to_anchor=(1.02, 1.0),
            fontsize=8.5,
            handler_map=arrow_handler(),
        )
    return handles


def arrow_handler() -> dict[type, Any]:
    """Legend handler drawing a FancyArrowPatch proxy as a small arrow."""
    from matplotlib.legend_handler import HandlerPatch
    from matplotlib.patches import FancyArrowPatch

    class _Handler(HandlerPatch):
        def create_artists(self, legend, orig_handle, xdescent, ydescent, width, height, fontsize, trans):
            arrow = FancyArrowPatch(
                (0, height / 2),
                (width, height / 2),
                arrowstyle="-|>",
                mutation_scale=fontsize,
                color=orig_handle.get_edgecolor(),
                lw=1.0,
                transform=trans,
            )
            return [arrow]

    return {FancyArrowPatch: _Handler()}


def run_subtitle(data: TrajectoryData) -> str:
    t_end = max((float(tr.t[-1]) for tr in data.tracks.values() if len(tr.t)), default=0.0)
    n = len(data.initial_edges)
    kept = f"{data.initial_edges_kept} of {n} initial edges kept at the end" if n else "no initial edges"
    return f"{len(data.tracks)} drones, {t_end:.1f} s, {kept}"


def draw_trajectories(data: TrajectoryData, title: str, path: Path) -> Path:
    """Trajectories with heading arrows, FOV wedges at start and end, initial edges, room (Figs. 6, 10)."""
    aspect = room_aspect(data.bounds)
    width = 11.0
    fig = style.figure(width, max(4.0, min(9.0, (width - 3.2) * aspect + 1.0)))
    ax = fig.add_subplot()
    trajectory_axes(ax, data)
    ax.set_title(f"{title}: trajectories\n{run_subtitle(data)}", fontsize=11)
    return style.save(fig, path)


def room_aspect(bounds: np.ndarray) -> float:
    """Height over width of the room's bounding box (1 for a degenerate room)."""
    span = np.ptp(bounds, axis=0)
    return float(span[1] / span[0]) if span[0] > 0 else 1.0
