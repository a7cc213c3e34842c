"""What every figure of ``swarm plot`` (and of a sweep) shares: colours, the Agg figure, saving, time axes.

Figures are drawn on matplotlib's Agg canvas through :class:`~matplotlib.figure.Figure` directly: no
display, no pyplot state, so figures can be drawn from any thread and none is left open.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = ["DPI", "PALETTE", "STATUS_COLORS", "colors", "figure", "save", "time_axis"]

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


def colors(ids: Sequence[int]) -> dict[int, str]:
    """One palette colour per drone id, in id order (so drone 0 is always the first colour)."""
    return {i: PALETTE[k % len(PALETTE)] for k, i in enumerate(sorted(ids))}


def figure(width: float, height: float, *, layout: str | None = "constrained") -> Figure:
    """A figure of ``width`` x ``height`` inches on its own Agg canvas (``layout`` as for
    :class:`~matplotlib.figure.Figure`: None lays out nothing by itself)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), layout=layout)
    FigureCanvasAgg(fig)
    return fig


def save(fig: Figure, path: Path, *, dpi: int = DPI) -> Path:
    """Write ``fig`` as a PNG on white; returns ``path``."""
    fig.savefig(path, dpi=dpi, facecolor="white")
    return path


def time_axis(ax: Axes, ylabel: str) -> None:
    """Label a plot over sim time (x) against ``ylabel`` (y), with a light grid."""
    ax.set_xlabel("sim time t (s)")
    ax.set_ylabel(ylabel)
    ax.grid(True, lw=0.4, alpha=0.5)
