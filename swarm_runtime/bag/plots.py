"""``swarm plot``: the paper's figures from a recording, as PNG files.

Data and drawing are kept apart. The ``*_data`` functions are pure: they take a
:class:`~swarm_runtime.bag.recording.Recording` (and its scenario) and return plain numpy series, so a test can
check that what goes into a figure is what the recording holds. The ``draw_*`` functions take those series
and write one PNG each with matplotlib's Agg canvas (no display, no pyplot state).

Figures (``<stem>`` is the recording's file name without ``.mcap``):

* ``<stem>-trajectories.png``: paths with heading arrows, FOV wedges at start and end, the initial
  detection edges as arrows, the room (paper Figs. 6 and 10);
* ``<stem>-barriers.png``: h1, h2 (FOV borders) and h3 (distance) of every drone for every neighbour it
  guarded, from the cmd messages' ``qp.h`` (Figs. 7-8); for a run without the CBF, whose QPs report no
  h, the same functions evaluated on the ground-truth poses for the initial edges;
* ``<stem>-distance.png``: minimum pair distance over time, guarded pairs and all pairs, against D;
* ``<stem>-coverage.png``: the locational coverage cost over time (only if a drone runs coverage);
* ``<stem>-qp.png``: QP status per drone as a coloured strip, and solve time (log scale);
* ``<stemA>-vs-<stemB>.png`` for two files: the two runs side by side (e.g. Figs. 9 and 10).

Time axes are sim time ``t`` (s) of the messages.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from swarm_runtime.bag.recording import Recording
from swarm_runtime.control import frames
from swarm_runtime.control.coverage import coverage_cost
from swarm_runtime.errors import RecordingError, ScenarioError
from swarm_runtime.scenario import Scenario, scenario_from_map, scenario_from_toml
from swarm_runtime.wire.messages import QP_STATUSES

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = [
    "CoverageData",
    "DistanceData",
    "DroneTrack",
    "HSeries",
    "QpSeries",
    "Run",
    "TrajectoryData",
    "barrier_data",
    "barrier_truth_data",
    "cmd_plot",
    "coverage_data",
    "distance_data",
    "draw_barriers",
    "draw_comparison",
    "draw_coverage",
    "draw_distance",
    "draw_qp",
    "draw_trajectories",
    "load_run",
    "progress",
    "qp_data",
    "scenario_of",
    "trajectory_data",
    "write_figures",
]

#: Radius of the FOV wedges drawn on the trajectories, m (the real detection range is much longer).
FOV_RADIUS = 0.6
#: Length of the heading arrows, m.
HEADING_LENGTH = 0.22
#: At most this many samples of the coverage cost per run (it costs a Voronoi tessellation each).
COVERAGE_SAMPLES = 400
#: A recording with at least this many world/state ticks counts as long (progress bar on a tty).
LONG_TICKS = 2000
#: Resolution of the PNG files.
DPI = 130

#: Drone colours: the paper's Fig. 10 draws drones 0, 1, 2 in blue, red and yellow.
PALETTE = (
    "#1f77b4",
    "#d62728",
    "#e0a800",
    "#2ca02c",
    "#9467bd",
    "#8c564b",
    "#e377c2",
    "#17becf",
    "#7f7f7f",
    "#bcbd22",
    "#ff7f0e",
    "#393b79",
)
#: Colours of the QP statuses.
STATUS_COLORS = {
    "optimal": "#2ca02c",
    "unconstrained": "#c7c7c7",
    "relaxed": "#ff7f0e",
    "hold": "#d62728",
}
_COMPONENT_STYLE = {"h1": "-", "h2": "--", "h3": "-"}


# ================================================================================================ loading


@dataclass
class Run:
    """One recording opened for plotting."""

    path: Path
    rec: Recording
    scenario: Scenario

    @property
    def label(self) -> str:
        """``<scenario>, CBF on|off`` (and ``truncated``), for titles."""
        text = f"{self.scenario.name}, CBF {'on' if self.scenario.cbf_enabled else 'off'}"
        return text + (", truncated file" if self.rec.truncated else "")

    @property
    def stem(self) -> str:
        return self.path.name[: -len(".mcap")] if self.path.name.endswith(".mcap") else self.path.name


def scenario_of(rec: Recording) -> Scenario:
    """The scenario a recording was made with: its ``scenario`` metadata, else its config message.

    Raises
    ------
    RecordingError
        If the recording holds no scenario, or an invalid one.
    """
    try:
        if rec.scenario_toml is not None:
            return scenario_from_toml(rec.scenario_toml, source="recording")
        config = rec.config()
        if config is not None:
            return scenario_from_map(config, source="recording")
    except ScenarioError as exc:
        raise RecordingError(f"{rec.path}: the recorded scenario is invalid ({exc})") from None
    raise RecordingError(f"{rec.path}: the recording holds no scenario (no metadata, no config message)")


def load_run(path: str | Path) -> Run:
    """Open a recording and its scenario, and check it has something to plot.

    Raises
    ------
    RecordingError
        Not an MCAP file, not a swarm recording, no scenario, or no decodable world/state message.
    """
    rec = Recording.open(path)
    scenario = scenario_of(rec)
    if not rec.world_states():
        raise RecordingError(f"{rec.path}: no decodable world/state message: nothing to plot")
    return Run(Path(path), rec, scenario)


def _colors(ids: Sequence[int]) -> dict[int, str]:
    return {i: PALETTE[k % len(PALETTE)] for k, i in enumerate(sorted(ids))}


def _drone_ids(rec: Recording, scenario: Scenario | None) -> list[int]:
    ids: set[int] = set(scenario.drone_ids) if scenario is not None else set()
    for ws in rec.world_states():
        ids.update(int(p[0]) for p in ws.poses)
    return sorted(ids)


# ================================================================================================ data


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
        initial_edges=sorted((int(i), int(j)) for i, j in states[0].edges) if states else [],
        final_edges=sorted((int(i), int(j)) for i, j in states[-1].edges) if states else [],
        bounds=np.array(scenario.world.bounds, dtype=float),
        beta_deg=float(scenario.cbf.beta_deg),
        goals=goals,
    )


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
            for j, h1, h2, h3 in cmd.qp.h:
                rows.setdefault(int(j), []).append((tick, cmd.t, h1, h2, h3))
        out[drone] = {j: _h_series(rows[j]) for j in sorted(rows)}
    return out


def barrier_truth_data(rec: Recording, scenario: Scenario | None = None) -> dict[int, dict[int, HSeries]]:
    """Per drone i, per neighbour j with an initial edge (i, j): eq. (3) evaluated on the world/state poses
    (what h would have been, whether or not a QP guarded the edge). For runs without the CBF."""
    scenario = scenario if scenario is not None else scenario_of(rec)
    states = rec.world_states()
    tan_half = scenario.cbf.half_fov_tan
    D2 = scenario.cbf.safe_distance**2
    edges = sorted((int(i), int(j)) for i, j in states[0].edges) if states else []
    rows: dict[tuple[int, int], list[tuple[int, float, float, float, float]]] = {e: [] for e in edges}
    for ws in states:
        poses = {int(p[0]): (p[1], p[2], p[3]) for p in ws.poses}
        for i, j in edges:
            if i in poses and j in poses:
                x, y = frames.world_to_body(poses[i], poses[j][:2])
                rows[(i, j)].append((ws.tick, ws.t, tan_half * x + y, tan_half * x - y, x * x + y * y - D2))
    out: dict[int, dict[int, HSeries]] = {i: {} for i in _drone_ids(rec, scenario)}
    for (i, j), r in rows.items():
        out.setdefault(i, {})[j] = _h_series(r)
    return out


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
    ids = _drone_ids(rec, scenario)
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


@dataclass
class CoverageData:
    """The locational cost (:func:`coverage.coverage_cost`) at sampled world/state ticks."""

    tick: np.ndarray
    t: np.ndarray
    cost: np.ndarray
    sensing_radius: float
    density: str


def _coverage_task(scenario: Scenario) -> bool:
    return any(d.task.kind == "coverage" for d in scenario.drones)


def coverage_data(
    rec: Recording,
    scenario: Scenario | None = None,
    max_samples: int = COVERAGE_SAMPLES,
    on_sample: Any = None,
) -> CoverageData:
    """The coverage cost of the world/state poses at most ``max_samples`` evenly spaced ticks (the first
    and the last always among them), with the scenario's room, sensing radius and density.

    ``on_sample``, if given, is called once per computed sample (for a progress bar).
    """
    scenario = scenario if scenario is not None else scenario_of(rec)
    states = rec.world_states()
    n = len(states)
    if n == 0:
        idx = np.zeros(0, dtype=int)
    elif n <= max_samples:
        idx = np.arange(n)
    else:
        idx = np.unique(np.round(np.linspace(0, n - 1, max(2, max_samples))).astype(int))
    task = scenario.task
    cost = np.empty(len(idx))
    for k, s in enumerate(idx):
        pos = [(p[1], p[2]) for p in states[s].poses]
        cost[k] = coverage_cost(pos, scenario.world.bounds, task.sensing_radius, task.density)
        if on_sample is not None:
            on_sample()
    return CoverageData(
        tick=np.array([states[s].tick for s in idx], dtype=int),
        t=np.array([states[s].t for s in idx], dtype=float),
        cost=cost,
        sensing_radius=float(task.sensing_radius),
        density=task.density.kind,
    )


@dataclass
class QpSeries:
    """One drone's QP diagnostics over its cmd messages."""

    tick: np.ndarray
    t: np.ndarray
    status: np.ndarray  # of str
    solve_us: np.ndarray


def qp_data(rec: Recording) -> dict[int, QpSeries]:
    """Per drone: QP status and solve time (us) of every cmd message, by tick."""
    out = {}
    for drone, cmds in rec.commands().items():
        out[drone] = QpSeries(
            tick=np.array([tick for tick, _ in cmds], dtype=int),
            t=np.array([c.t for _, c in cmds], dtype=float),
            status=np.array([c.qp.status for _, c in cmds], dtype=object),
            solve_us=np.array([c.qp.solve_us for _, c in cmds], dtype=float),
        )
    return out


# ================================================================================================ drawing


def _figure(width: float, height: float) -> Figure:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Figure, path: Path) -> Path:
    fig.savefig(path, dpi=DPI, facecolor="white")
    return path


def _gaps(tick: np.ndarray, *series: np.ndarray) -> tuple[np.ndarray, ...]:
    """Insert NaN where ticks jump, so a line is broken where a neighbour was not reported."""
    if len(tick) < 2:
        return series
    breaks = np.nonzero(np.diff(tick) > 1)[0] + 1
    if not len(breaks):
        return series
    return tuple(np.insert(s.astype(float), breaks, np.nan) for s in series)


def _heading_marks(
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
        keep = np.unique(np.round(np.linspace(0, len(marks) - 1, cap)).astype(int))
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


def _trajectory_axes(ax: Axes, data: TrajectoryData, *, legend: bool = True) -> list[Any]:
    """Draw one run's trajectories into ``ax``; returns the legend handles."""
    from matplotlib import patheffects
    from matplotlib.lines import Line2D
    from matplotlib.patches import FancyArrowPatch, Patch, Wedge

    colors = _colors(list(data.tracks))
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
        marks = _heading_marks(tr, spacing=max(length / 12.0, 0.05 * extent, 0.3))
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
        for k, (alpha, style) in ((0, (0.13, "--")), (len(tr.x) - 1, (0.30, "-"))):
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
                    ls=style,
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
            handler_map=_arrow_handler(),
        )
    return handles


def _arrow_handler() -> dict[type, Any]:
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


def _run_subtitle(data: TrajectoryData) -> str:
    t_end = max((float(tr.t[-1]) for tr in data.tracks.values() if len(tr.t)), default=0.0)
    n = len(data.initial_edges)
    kept = f"{data.initial_edges_kept} of {n} initial edges kept at the end" if n else "no initial edges"
    return f"{len(data.tracks)} drones, {t_end:.1f} s, {kept}"


def draw_trajectories(data: TrajectoryData, title: str, path: Path) -> Path:
    """Trajectories with heading arrows, FOV wedges at start and end, initial edges, room (Figs. 6, 10)."""
    span = np.ptp(data.bounds, axis=0)
    aspect = float(span[1] / span[0]) if span[0] > 0 else 1.0
    width = 11.0
    fig = _figure(width, max(4.0, min(9.0, (width - 3.2) * aspect + 1.0)))
    ax = fig.add_subplot()
    _trajectory_axes(ax, data)
    ax.set_title(f"{title}: trajectories\n{_run_subtitle(data)}", fontsize=11)
    return _save(fig, path)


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
    colors = _colors(neighbours)
    rows = max(1, len(drones))
    heights = [1.0 if data.get(d) else 0.22 for d in drones] or [1.0]
    fig = _figure(12.5, 1.5 + 2.1 * sum(heights))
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
    return _save(fig, path)


def _distance_axes(ax: Axes, data: DistanceData, label: str = "", color: str | None = None) -> None:
    suffix = f" ({label})" if label else ""
    has_guarded = not np.all(np.isnan(data.min_guarded))
    same = has_guarded and np.allclose(data.min_guarded, data.min_all, equal_nan=True)
    if has_guarded:
        what = "all pairs (every pair guarded)" if same else "guarded pairs"
        ax.plot(data.t, data.min_guarded, lw=1.8, color=color or "#1f77b4", label=f"{what}{suffix}")
    if not same and not np.all(np.isnan(data.min_all)):
        ax.plot(data.t, data.min_all, lw=1.2, ls="--", color=color or "#7f7f7f", label=f"all pairs{suffix}")


def _finish_distance_axes(ax: Axes, D: float) -> None:
    ax.axhline(D, color="#d62728", lw=1.2, ls="-.", label=f"D = {D:g} m (safe distance)")
    top = ax.get_ylim()[1]
    ax.axhspan(0.0, D, color="#d62728", alpha=0.07, lw=0)
    ax.set_ylim(0.0, max(top, 1.3 * D))
    ax.set_xlabel("sim time t (s)")
    ax.set_ylabel("min pair distance (m)")
    ax.grid(True, lw=0.4, alpha=0.5)


def draw_distance(data: DistanceData, title: str, path: Path) -> Path:
    """Minimum pair distance over time (guarded pairs, all pairs) against the safe distance D."""
    fig = _figure(10.0, 4.6)
    ax = fig.add_subplot()
    _distance_axes(ax, data)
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
    _finish_distance_axes(ax, data.safe_distance)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8.5)
    guarded = ", ".join(f"{a}-{b}" for a, b in data.guarded_pairs) or "none"
    ax.set_title(
        f"{title}: closest approach\nguarded pairs (an initial edge either way): {guarded}", fontsize=11
    )
    return _save(fig, path)


def draw_coverage(data: CoverageData, title: str, path: Path) -> Path:
    """Coverage cost over time."""
    fig = _figure(10.0, 4.4)
    ax = fig.add_subplot()
    ax.plot(data.t, data.cost, lw=1.8, color="#1f77b4", label="coverage cost")
    if len(data.cost):
        ax.plot(data.t[[0, -1]], data.cost[[0, -1]], "o", color="#1f77b4")
        change = (data.cost[-1] - data.cost[0]) / data.cost[0] * 100 if data.cost[0] else 0.0
        ax.annotate(
            f"{data.cost[0]:.1f}",
            (data.t[0], data.cost[0]),
            xytext=(6, 4),
            textcoords="offset points",
            fontsize=8.5,
        )
        ax.annotate(
            f"{data.cost[-1]:.1f} ({change:+.0f} %)",
            (data.t[-1], data.cost[-1]),
            xytext=(-6, 6),
            textcoords="offset points",
            ha="right",
            fontsize=8.5,
        )
    ax.set_xlabel("sim time t (s)")
    ax.set_ylabel("cost H (m⁴ · φ)")
    ax.grid(True, lw=0.4, alpha=0.5)
    ax.set_title(
        f"{title}: locational coverage cost (lower is better)\n"
        f"sensing radius r = {data.sensing_radius:g} m, {data.density} density, {len(data.t)} samples",
        fontsize=11,
    )
    return _save(fig, path)


def _runs(status: np.ndarray, t: np.ndarray, dt: float) -> Iterator[tuple[str, float, float]]:
    """(status, start, width) of each run of equal statuses."""
    if not len(status):
        return
    start = 0
    for k in range(1, len(status) + 1):
        if k == len(status) or status[k] != status[start]:
            end = t[k] if k < len(status) else t[-1] + dt
            yield str(status[start]), float(t[start]), float(end - t[start])
            start = k


def _running_median(values: np.ndarray, window: int) -> np.ndarray:
    """Centred running median (shrinking windows at the ends)."""
    n = len(values)
    if window <= 1 or n < 3:
        return values.astype(float)
    half = window // 2
    if n > 2 * half:
        from numpy.lib.stride_tricks import sliding_window_view

        mid = np.median(sliding_window_view(values, 2 * half + 1), axis=1)
    else:
        mid = np.zeros(0)
    head = [np.median(values[: k + half + 1]) for k in range(min(half, n))]
    tail = [np.median(values[k - half :]) for k in range(max(n - half, len(head)), n)]
    return np.concatenate([head, mid, tail])[:n]


def draw_qp(data: dict[int, QpSeries], title: str, path: Path, dt: float) -> Path:
    """QP status per drone as a coloured strip over time, and the solve time (log scale)."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    drones = sorted(data)
    colors = _colors(drones)
    fig = _figure(11.0, 2.4 + 0.35 * max(1, len(drones)) + 3.2)
    strip, solve = fig.subplots(
        2, 1, sharex=True, gridspec_kw={"height_ratios": [0.9 + 0.3 * max(1, len(drones)), 3.2]}
    )
    counts = {s: 0 for s in QP_STATUSES}
    for row, drone in enumerate(drones):
        q = data[drone]
        by_status: dict[str, list[tuple[float, float]]] = {}
        for status, start, width in _runs(q.status, q.t, dt):
            by_status.setdefault(status, []).append((start, width))
        for status, spans in by_status.items():
            strip.broken_barh(spans, (row - 0.38, 0.76), facecolors=STATUS_COLORS.get(status, "black"), lw=0)
        for s in q.status:
            counts[str(s)] = counts.get(str(s), 0) + 1
        if len(q.solve_us):
            p50, p99 = np.percentile(q.solve_us, [50, 99])
            solve.plot(q.t, q.solve_us, lw=0.5, alpha=0.3, color=colors[drone])
            solve.plot(
                q.t,
                _running_median(q.solve_us, max(1, round(0.5 / dt))),
                lw=1.8,
                color=colors[drone],
                label=f"drone {drone} (p50 {p50:.0f} µs, p99 {p99:.0f} µs)",
            )
    strip.set_yticks(range(len(drones)), [f"drone {d}" for d in drones])
    strip.set_ylim(len(drones) - 0.5, -0.5)
    strip.set_title("QP status per tick", fontsize=9.5)
    strip.legend(
        handles=[Patch(color=STATUS_COLORS[s], label=f"{s} ({counts.get(s, 0)})") for s in QP_STATUSES],
        loc="upper left",
        bbox_to_anchor=(1.01, 1.0),
        fontsize=8.5,
    )
    solve.set_yscale("log")
    solve.set_ylabel("solve time (µs)")
    solve.set_xlabel("sim time t (s)")
    solve.grid(True, which="both", lw=0.3, alpha=0.5)
    solve.set_title(
        "solve time of each control step (faint: every tick; bold: running median over 0.5 s)", fontsize=9.5
    )
    if drones:
        solve.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8.5)
    else:
        solve.legend(handles=[Line2D([], [], color="none", label="no cmd message")], loc="upper left")
    fig.suptitle(f"{title}: CBF quadratic programs", fontsize=11)
    return _save(fig, path)


def draw_comparison(
    a: tuple[str, TrajectoryData, DistanceData, CoverageData | None],
    b: tuple[str, TrajectoryData, DistanceData, CoverageData | None],
    path: Path,
) -> Path:
    """Two runs side by side: trajectories on top (e.g. Fig. 9 vs Fig. 10), min distance and coverage cost
    of both below."""
    runs = (a, b)
    span = np.ptp(a[1].bounds, axis=0)
    aspect = float(span[1] / span[0]) if span[0] > 0 else 1.0
    with_cov = all(r[3] is not None for r in runs)
    fig = _figure(15.0, 6.0 * aspect + 5.2)
    grid = fig.add_gridspec(2, 2, height_ratios=[6.0 * aspect + 0.6, 3.4])
    handles: list[Any] = []
    top_axes = []
    for k, (label, traj, _, _) in enumerate(runs):
        ax = fig.add_subplot(
            grid[0, k], sharex=top_axes[0] if top_axes else None, sharey=top_axes[0] if top_axes else None
        )
        top_axes.append(ax)
        handles += _trajectory_axes(ax, traj, legend=False)
        ax.set_title(f"{'AB'[k]}: {label}\n{_run_subtitle(traj)}", fontsize=10.5)
    unique: dict[str, Any] = {}
    for h in handles:  # both runs' entries once each: the drones first, by id, then the symbols
        unique.setdefault(h.get_label(), h)
    drones = sorted((lb for lb in unique if lb.startswith("drone ")), key=lambda lb: int(lb.split()[1]))
    ordered = [unique[lb] for lb in drones] + [h for lb, h in unique.items() if lb not in drones]
    fig.legend(handles=ordered, loc="outside right upper", fontsize=8.5, handler_map=_arrow_handler())
    styles = ("#222222", "#9467bd")  # not drone colours: these are runs A and B
    ax_d = fig.add_subplot(grid[1, 0] if with_cov else grid[1, :])
    for k, (_, _, dist, _) in enumerate(runs):
        _distance_axes(ax_d, dist, label=f"{'AB'[k]}", color=styles[k])
    _finish_distance_axes(ax_d, a[2].safe_distance)
    ax_d.set_title("closest approach", fontsize=10)
    ax_d.legend(loc="upper center", bbox_to_anchor=(0.5, -0.2), fontsize=8, ncols=3)
    if with_cov:
        ax_c = fig.add_subplot(grid[1, 1])
        for k, (_, _, _, cov) in enumerate(runs):
            assert cov is not None
            ax_c.plot(cov.t, cov.cost, color=styles[k], lw=1.6, label=f"{'AB'[k]}")
        ax_c.set_xlabel("sim time t (s)")
        ax_c.set_ylabel("cost H (m⁴ · φ)")
        ax_c.grid(True, lw=0.4, alpha=0.5)
        ax_c.set_title("coverage cost (lower is better)", fontsize=10)
        ax_c.legend(loc="upper center", bbox_to_anchor=(0.5, -0.2), fontsize=8, ncols=2)
    fig.suptitle(f"A: {a[0]}   vs   B: {b[0]}", fontsize=12)
    return _save(fig, path)


# ================================================================================================ progress


class _NoProgress:
    def advance(self, n: float = 1.0) -> None:
        pass

    def describe(self, text: str) -> None:
        pass


@contextmanager
def progress(total: float, description: str, *, enabled: bool = True) -> Iterator[Any]:
    """A rich progress bar on stderr, only if ``enabled`` and stderr is a terminal; else a no-op.

    Yields an object with ``advance(n=1)`` and ``describe(text)``.
    """
    if not (enabled and sys.stderr.isatty()):
        yield _NoProgress()
        return
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    bar = Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        TextColumn("{task.percentage:>3.0f}%"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        console=Console(stderr=True),
        transient=True,
    )

    class _Bar:
        def __init__(self) -> None:
            self.task = bar.add_task(description, total=total)

        def advance(self, n: float = 1.0) -> None:
            bar.advance(self.task, n)

        def describe(self, text: str) -> None:
            bar.update(self.task, description=text)

    with bar:
        yield _Bar()


# ================================================================================================ command


def _unique_stems(runs: Sequence[Run]) -> list[str]:
    stems = [r.stem for r in runs]
    if len(stems) == 2 and stems[0] == stems[1]:
        stems = [f"{stems[0]}-A", f"{stems[1]}-B"]
    return stems


def _steps(run: Run) -> float:
    cov = min(len(run.rec.world_states()), COVERAGE_SAMPLES) if _coverage_task(run.scenario) else 0
    return 8 + cov


Parts = tuple[str, TrajectoryData, DistanceData, CoverageData | None]


def write_figures(
    run: Run, out_dir: Path, stem: str | None = None, bar: Any = None
) -> tuple[list[Path], Parts]:
    """Compute the series of one run and write its figures into ``out_dir``.

    Returns the paths written and ``(label, trajectories, distances, coverage or None)`` for a comparison.
    """
    bar = bar if bar is not None else _NoProgress()
    stem = stem or run.stem
    title = run.label
    out: list[Path] = []
    bar.describe(f"{run.path.name}: trajectories")
    traj = trajectory_data(run.rec, run.scenario)
    bar.advance()
    out.append(draw_trajectories(traj, title, out_dir / f"{stem}-trajectories.png"))
    bar.advance()
    bar.describe(f"{run.path.name}: barrier functions")
    hdata = barrier_data(run.rec)
    source = "cmd"
    if not run.scenario.cbf_enabled and not any(hdata.values()):
        hdata, source = barrier_truth_data(run.rec, run.scenario), "truth"
    for i in _drone_ids(run.rec, run.scenario):
        hdata.setdefault(i, {})
    bar.advance()
    out.append(draw_barriers(hdata, title, out_dir / f"{stem}-barriers.png", source=source))
    bar.advance()
    bar.describe(f"{run.path.name}: distances")
    dist = distance_data(run.rec, run.scenario)
    out.append(draw_distance(dist, title, out_dir / f"{stem}-distance.png"))
    bar.advance()
    cov = None
    if _coverage_task(run.scenario):
        bar.describe(f"{run.path.name}: coverage cost")
        cov = coverage_data(run.rec, run.scenario, on_sample=bar.advance)
        out.append(draw_coverage(cov, title, out_dir / f"{stem}-coverage.png"))
    bar.advance()
    bar.describe(f"{run.path.name}: QP")
    out.append(draw_qp(qp_data(run.rec), title, out_dir / f"{stem}-qp.png", run.scenario.dt))
    bar.advance(2)
    return out, (title, traj, dist, cov)


def _err(msg: str) -> None:
    print(f"swarm: {msg}", file=sys.stderr)


def cmd_plot(args: argparse.Namespace) -> int:
    """``swarm plot FILE [FILE2] [-o DIR]``: 0 ok, 2 bad input (one line on stderr)."""
    files = [Path(f) for f in args.files]
    if not 1 <= len(files) <= 2:
        _err(f"plot takes one recording, or two to compare side by side (got {len(files)})")
        return 2
    runs: list[Run] = []
    for f in files:
        try:
            runs.append(load_run(f))
        except RecordingError as exc:
            _err(str(exc) if str(f) in str(exc) else f"{f}: {exc}")
            return 2
        if runs[-1].rec.truncated:
            _err(f"warning: {f} is truncated (its writer was killed): plotting its complete chunks")
    out_dir = Path(args.out_dir) if getattr(args, "out_dir", None) else files[0].resolve().parent
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        _err(f"{out_dir}: cannot create the output directory ({exc.strerror or exc})")
        return 2
    stems = _unique_stems(runs)
    long = any(len(r.rec.world_states()) >= LONG_TICKS for r in runs)
    total = sum(_steps(r) for r in runs) + (2 if len(runs) == 2 else 0)
    written: list[Path] = []
    try:
        with progress(total, "plotting", enabled=long) as bar:
            parts = []
            for run, stem in zip(runs, stems, strict=True):
                paths, part = write_figures(run, out_dir, stem, bar)
                written += paths
                parts.append(part)
            if len(runs) == 2:
                bar.describe("comparison")
                written.append(draw_comparison(parts[0], parts[1], out_dir / f"{stems[0]}-vs-{stems[1]}.png"))
                bar.advance(2)
    except OSError as exc:
        _err(f"{out_dir}: cannot write a figure ({exc.strerror or exc})")
        return 1
    for p in written:
        print(p)
    return 0
