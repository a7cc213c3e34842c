"""A recording opened for plotting: the file, its scenario, and what every figure's data reads from it."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from swarm_runtime.bag import verify
from swarm_runtime.bag.recording import Recording
from swarm_runtime.errors import RecordingError, ScenarioError
from swarm_runtime.scenario import Scenario
from swarm_runtime.wire.messages import WorldState

__all__ = ["Run", "drone_ids", "edges", "even_indices", "load_run", "scenario_of"]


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
    """The scenario a recording was made with (:func:`swarm_runtime.bag.verify.scenario_of`: its
    ``scenario`` metadata, else its config message), an invalid one reported as a recording error.

    Raises
    ------
    RecordingError
        If the recording holds no scenario, or an invalid one.
    """
    try:
        return verify.scenario_of(rec)
    except ScenarioError as exc:
        raise RecordingError(f"{rec.path}: the recorded scenario is invalid ({exc})") from None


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


def drone_ids(rec: Recording, scenario: Scenario | None) -> list[int]:
    """The scenario's drones and every drone a world/state message holds, sorted."""
    ids: set[int] = set(scenario.drone_ids) if scenario is not None else set()
    for ws in rec.world_states():
        ids.update(int(p[0]) for p in ws.poses)
    return sorted(ids)


def edges(state: WorldState | None) -> list[tuple[int, int]]:
    """The detection edges (i, j), i sees j, of one world/state message, sorted; none for None."""
    return sorted((int(i), int(j)) for i, j in state.edges) if state is not None else []


def even_indices(n: int, count: int) -> np.ndarray:
    """About ``count`` indices spread evenly over ``range(n)``, the first and the last among them."""
    return np.unique(np.round(np.linspace(0, n - 1, count)).astype(int))
