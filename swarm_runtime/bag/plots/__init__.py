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

One module per figure family (:mod:`.trajectories`, :mod:`.barriers`, :mod:`.distance`, :mod:`.coverage`,
:mod:`.qp`, :mod:`.comparison`), over :mod:`.run` (a recording opened for plotting) and :mod:`.style`
(palette, Agg figure, saving); :mod:`.command` is the verb (its progress bar is :mod:`swarm_runtime.progress`'s).
"""

from swarm_runtime.bag.plots.barriers import HSeries, barrier_data, barrier_truth_data, draw_barriers
from swarm_runtime.bag.plots.command import cmd_plot, write_figures
from swarm_runtime.bag.plots.comparison import Parts, draw_comparison
from swarm_runtime.bag.plots.coverage import COVERAGE_SAMPLES, CoverageData, coverage_data, draw_coverage
from swarm_runtime.bag.plots.distance import DistanceData, distance_data, draw_distance
from swarm_runtime.bag.plots.qp import QpSeries, draw_qp, qp_data
from swarm_runtime.bag.plots.run import Run, load_run, scenario_of
from swarm_runtime.bag.plots.style import DPI, PALETTE, STATUS_COLORS
from swarm_runtime.bag.plots.trajectories import (
    DroneTrack,
    TrajectoryData,
    draw_trajectories,
    trajectory_data,
)

__all__ = [
    "COVERAGE_SAMPLES",
    "DPI",
    "PALETTE",
    "STATUS_COLORS",
    "CoverageData",
    "DistanceData",
    "DroneTrack",
    "HSeries",
    "Parts",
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
    "qp_data",
    "scenario_of",
    "trajectory_data",
    "write_figures",
]
