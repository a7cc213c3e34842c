"""The QP figure: each drone's QP status per tick as a coloured strip, and the solve time (log scale)."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from swarm_runtime.bag.plots import style
from swarm_runtime.bag.recording import Recording
from swarm_runtime.wire.messages import QP_STATUSES

__all__ = ["QpSeries", "draw_qp", "qp_data", "running_median"]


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


def running_median(values: np.ndarray, window: int) -> np.ndarray:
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
    colors = style.colors(drones)
    fig = style.figure(11.0, 2.4 + 0.35 * max(1, len(drones)) + 3.2)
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
            strip.broken_barh(
                spans, (row - 0.38, 0.76), facecolors=style.STATUS_COLORS.get(status, "black"), lw=0
            )
        for s in q.status:
            counts[str(s)] = counts.get(str(s), 0) + 1
        if len(q.solve_us):
            p50, p99 = np.percentile(q.solve_us, [50, 99])
            solve.plot(q.t, q.solve_us, lw=0.5, alpha=0.3, color=colors[drone])
            solve.plot(
                q.t,
                running_median(q.solve_us, max(1, round(0.5 / dt))),
                lw=1.8,
                color=colors[drone],
                label=f"drone {drone} (p50 {p50:.0f} µs, p99 {p99:.0f} µs)",
            )
    strip.set_yticks(range(len(drones)), [f"drone {d}" for d in drones])
    strip.set_ylim(len(drones) - 0.5, -0.5)
    strip.set_title("QP status per tick", fontsize=9.5)
    strip.legend(
        handles=[Patch(color=style.STATUS_COLORS[s], label=f"{s} ({counts.get(s, 0)})") for s in QP_STATUSES],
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
    return style.save(fig, path)
