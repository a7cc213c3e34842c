"""The figures of a sweep directory (``results.csv``): edges kept, min distance and relaxed QPs vs N.

``swarm plot DIR`` writes them when ``DIR`` holds a sweep's ``results.csv``; ``swarm sweep`` writes them
at the end of a sweep. Each figure has one series per variant: every run as a dot, the median per drone
count as a line.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from swarm_runtime.bag.plots import style

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = ["FIGURES", "cmd_plot_sweep", "is_sweep_dir", "write_sweep_figures"]

#: File names of the figures, in the order they are written.
FIGURES = ("edges-kept-vs-n.png", "min-distance-vs-n.png", "relaxed-vs-n.png")


def is_sweep_dir(path: Path) -> bool:
    """Whether ``path`` is a directory holding a sweep's ``results.csv``."""
    return Path(path).is_dir() and (Path(path) / "results.csv").is_file()


def _value(row: Mapping[str, Any], key: str) -> float | None:
    raw = row.get(key)
    if raw in (None, ""):
        return None
    try:
        return float(raw)
    except ValueError:
        return None


def _series(rows: Sequence[Mapping[str, Any]], key: str, per_initial: bool = False) -> dict[str, dict]:
    """variant (``variant / level`` in a sweep with levels) -> {n -> [values]} of the runs that finished."""
    out: dict[str, dict[int, list[float]]] = {}
    for row in rows:
        if row.get("status") != "ok":
            continue
        value = _value(row, key)
        if per_initial:
            initial = _value(row, "initial_edges")
            value = None if value is None or not initial else value / initial
        if value is None:
            continue
        label = str(row["variant"]) + (f" / {row['level']}" if row.get("level") else "")
        out.setdefault(label, {}).setdefault(int(row["n"]), []).append(value)
    return out


def _draw(ax: Axes, series: dict[str, dict[int, list[float]]]) -> None:
    variants = sorted(series)
    width = 0.6 / max(1, len(variants))
    for k, variant in enumerate(variants):
        by_n = series[variant]
        counts = sorted(by_n)
        offset = (k - (len(variants) - 1) / 2) * width
        color = f"C{k}"
        for n in counts:
            ax.scatter([n + offset] * len(by_n[n]), by_n[n], s=10, alpha=0.45, color=color, linewidths=0)
        medians = [statistics.median(by_n[n]) for n in counts]
        ax.plot([n + offset for n in counts], medians, "-o", color=color, label=f"{variant} (median)")
    ax.set_xticks(sorted({n for by_n in series.values() for n in by_n}))
    ax.grid(True, alpha=0.3)
    ax.set_xlabel("drones N")


def write_sweep_figures(directory: Path, out_dir: Path | None = None) -> list[Path]:
    """Write the sweep's figures as PNG.

    Parameters
    ----------
    directory : Path
        The sweep's output directory (``results.csv``, optionally ``summary.json`` for D).
    out_dir : Path, optional
        Where to write (default: ``directory``).

    Returns
    -------
    list of Path
        The figures written (:data:`FIGURES`).
    """
    from swarm_runtime.sweep.runner import read_results

    directory = Path(directory)
    out_dir = Path(out_dir) if out_dir is not None else directory
    out_dir.mkdir(parents=True, exist_ok=True)
    rows = read_results(directory / "results.csv")
    safe_distance = None
    summary = directory / "summary.json"
    if summary.is_file():
        try:
            safe_distance = json.loads(summary.read_text(encoding="utf-8")).get("safe_distance")
        except (OSError, ValueError):
            safe_distance = None
    written = []

    fig, ax = _figure()
    _draw(ax, _series(rows, "edges_kept_run", per_initial=True))
    ax.set_ylabel("initial edges kept over the whole run (share)")
    ax.set_ylim(-0.05, 1.05)
    ax.set_title("Edges kept vs N")
    ax.legend(loc="lower left", fontsize=8)
    written.append(_save(fig, out_dir / FIGURES[0]))

    fig, ax = _figure()
    _draw(ax, _series(rows, "min_distance_all"))
    if safe_distance:
        ax.axhline(safe_distance, color="red", linestyle="--", label=f"D = {safe_distance:g} m")
    ax.set_ylabel("min distance, all pairs (m)")
    ax.set_ylim(bottom=0.0)
    ax.set_title("Closest approach vs N")
    ax.legend(loc="upper right", fontsize=8)
    written.append(_save(fig, out_dir / FIGURES[1]))

    fig, ax = _figure()
    _draw(ax, _series(rows, "ticks_relaxed"))
    ax.set_ylabel("ticks with a relaxed QP")
    ax.set_title("Relaxed ticks vs N")
    ax.legend(loc="upper left", fontsize=8)
    written.append(_save(fig, out_dir / FIGURES[2]))
    return written


def _figure() -> tuple[Figure, Axes]:
    fig = style.figure(7, 4.2, layout=None)
    return fig, fig.add_subplot()


def _save(fig: Figure, path: Path) -> Path:
    fig.tight_layout()  # once its contents are known (layout="tight" lays out at draw time, differently)
    return style.save(fig, path, dpi=110)


def cmd_plot_sweep(args: argparse.Namespace) -> int:
    """``swarm plot DIR [-o OUT]`` on a sweep directory: 0 ok, 2 bad input, 1 a figure could not be written."""
    directory = Path(args.files[0])
    if len(args.files) != 1:
        print("swarm: plot takes one sweep directory", file=sys.stderr)
        return 2
    try:
        paths = write_sweep_figures(directory, Path(args.out_dir) if getattr(args, "out_dir", None) else None)
    except (KeyError, ValueError) as exc:
        print(f"swarm: {directory}/results.csv is not a sweep's table ({exc})", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"swarm: cannot write the figures ({exc.strerror or exc})", file=sys.stderr)
        return 1
    for p in paths:
        print(p)
    return 0
