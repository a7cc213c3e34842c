"""The coverage figure: the locational coverage cost of the world/state poses over time (only for a run
in which a drone covers).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from swarm_runtime.bag.plots import style
from swarm_runtime.bag.plots.run import even_indices, scenario_of
from swarm_runtime.bag.recording import Recording
from swarm_runtime.control.coverage import coverage_cost
from swarm_runtime.scenario import Scenario

__all__ = [
    "COST_LABEL",
    "COVERAGE_SAMPLES",
    "CoverageData",
    "coverage_data",
    "draw_coverage",
    "has_coverage_task",
]

#: At most this many samples of the coverage cost per run (it costs a Voronoi tessellation each).
COVERAGE_SAMPLES = 400
#: The y label of a coverage cost axis.
COST_LABEL = "cost H (m⁴ · φ)"


@dataclass
class CoverageData:
    """The locational cost (:func:`coverage.coverage_cost`) at sampled world/state ticks."""

    tick: np.ndarray
    t: np.ndarray
    cost: np.ndarray
    sensing_radius: float
    density: str


def has_coverage_task(scenario: Scenario) -> bool:
    """Whether a drone of ``scenario`` runs coverage (else the run has no coverage figure)."""
    return any(d.task.kind == "coverage" for d in scenario.drones)


def coverage_data(
    rec: Recording,
    scenario: Scenario | None = None,
    max_samples: int = COVERAGE_SAMPLES,
    on_sample: Callable[[], object] | None = None,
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
        idx = even_indices(n, max(2, max_samples))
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


def draw_coverage(data: CoverageData, title: str, path: Path) -> Path:
    """Coverage cost over time."""
    fig = style.figure(10.0, 4.4)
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
    style.time_axis(ax, COST_LABEL)
    ax.set_title(
        f"{title}: locational coverage cost (lower is better)\n"
        f"sensing radius r = {data.sensing_radius:g} m, {data.density} density, {len(data.t)} samples",
        fontsize=11,
    )
    return style.save(fig, path)
