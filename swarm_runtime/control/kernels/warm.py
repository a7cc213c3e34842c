"""Loading the compiled kernels a process uses, once, before the first tick needs them.

A kernel's first call in a process loads it from numba's on-disk cache, or compiles it when no process has
yet (about 17 s of CPU for all of them). The first kernel a process loads pays numba's set-up (its
implementation registries, 0.2-0.3 s: :func:`~swarm_runtime.control.kernels.numba_setup.deferred_blas_check`
keeps scipy.linalg out of it); each further kernel costs 10-35 ms. :func:`warm_up` loads the kernels of the
groups it is given (:data:`GROUPS`) under :func:`~swarm_runtime.control.kernels.compile_lock`, so that an
agent pays it while it starts (``DroneController`` calls it with the groups its task and relaxation use)
and not at its first tick, and so that a dozen processes started together compile once. A kernel called
before its group was warmed warms its group there and then (the same results, only later).
"""

from __future__ import annotations

import gc
from collections.abc import Iterable

import numpy as np

from swarm_runtime.control.kernels import COMPILED, compile_lock, numba_setup

#: The kernel groups: ``cbf`` (the FOV CBF's selection, rows and exact steps 0 and 0b: every FovCbf
#: loads it when it is built), ``uniform`` (the uniform-density cell and coverage command), ``gaussian``
#: (the Gaussian-density cell moments), ``fewest-edges`` (the enumeration of ``relaxation = "fewest-edges"``),
#: ``tracks`` (the velocity estimator's fits, ``neighbor_model = "estimated"``), ``world`` (the world
#: model's sensing and step, :mod:`~swarm_runtime.control.kernels.geometry`).
GROUPS = ("cbf", "uniform", "gaussian", "fewest-edges", "tracks", "world")

#: The groups loaded in this process so far (every group at once without numba: nothing to load).
WARM: set[str] = set(GROUPS) if not COMPILED else set()

#: True once every group is loaded (:func:`warm_up` without arguments).
READY = not COMPILED


def _uniform() -> None:
    from swarm_runtime.control.kernels import cell

    room = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 6.0], [0.0, 6.0]])
    cell.uniform_coverage_command(2.0, 2.0, 0.1, np.array([[1.0, 1.0, 0.5]]), room, 3.0, 18.0, 4.5, 81.0, 0.5)
    cell.uniform_cell_moments(2.0, 2.0, np.array([[3.0, 2.5]]), room, 3.0, 18.0, 4.5, 81.0)


def _gaussian() -> None:
    from swarm_runtime.control.kernels import gaussian

    room = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 6.0], [0.0, 6.0]])
    gl = np.array([0.1, 0.5, 0.9]), np.array([0.3, 0.4, 0.3])
    gaussian.gaussian_cell_moments(
        2.0, 2.0, np.array([[3.0, 2.5]]), room, 3.0, 7.0, 3.0, 1.0, 0.5, *gl, 3.0, 0.785, 64
    )  # fmt: skip


def _fewest_edges() -> None:
    # relaxation.least_l1_slacks calls the pruned enumeration (it calls vertices._solve3 in turn).
    from swarm_runtime.control.kernels import robust_vertices

    box = np.array([[1.0, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]])
    one = np.ones(1)
    for fixed in (False, True):
        robust_vertices.least_l1_vertex_pruned(
            box, -np.ones(6), np.array([[1.0, 0.2, 0.1]]), 2 * one, one, np.zeros(3), np.ones(3),
            fixed, 0.0, 0.0, np.empty(1), np.empty(3), 1.5, 1.0,
        )  # fmt: skip


def _cbf() -> None:
    from swarm_runtime.control.kernels import cbf_step

    # FovCbf's argument types (qp_steps.CompiledState): a square speed limit and the yaw-rate rows, two
    # neighbours and a sensed drone, from no hot start and then from the answer's (both steps run).
    size_i, size_f, at_limits, at_rows = cbf_step.layout(2, 1, 3, 4)
    floats = np.zeros(size_f)
    floats[: cbf_step.C_SIZE] = (
        1.19,
        0.5,
        0.0,
        0.1,
        1.0,
        2.0,
        2.0,
        1.0,
        1.0,
        0.05,
        1.55,
        0.5,
        0.5,
        10.0,
        1.0,
    )
    floats[at_limits:at_rows] = (-1, 0, 0, 0, 1, 0, 0, 0, 0, 0, 1, 0, 0, 0, -1, 0, -0.1, -0.1, -1, -1, 1, 1, 4.47, 4.47)  # fmt: skip
    ints = np.zeros(size_i, dtype=np.int64)
    ints[: cbf_step.I_N_NAMES + 1] = (2, 1, 3, 0, 4, 11, at_limits, at_rows, -1)
    drones = np.array([[1.0, 2.0, 0.5], [2.0, 1.0, -0.2], [3.0, -0.6, 0.1]])
    for _ in range(2):
        cbf_step.paper_step(drones, 2, 0.05, 0.0, 0.1, floats, ints)


def _tracks() -> None:
    from swarm_runtime.control.kernels import tracks

    frames = np.array(
        [[0.0, 0.0, 0.0, 0.01], [0.02, 0.01, 0.0, 0.01], [0.04, 0.02, 0.1, 0.01], [0.06, 0.0, 0.0, 0.0]]
    )
    tracks.window_fits(frames, 0, 4, 0.07, 0.1, 3, np.empty(6))


def _world() -> None:
    from swarm_runtime.control.kernels import geometry

    poses = np.array([[0.0, 0.0, 0.0], [1.0, 0.5, 1.0]])
    out, start = np.empty((3, 4)), np.empty(5, dtype=np.int64)
    geometry.sense_pairs(poses, np.array([1.0, 2.0]), 0.8, 3.0, 1.5, geometry.RANGE_BAND, out, start)
    geometry.integrate_poses(poses, np.array([[0.1, 0.0, 0.2], [0.0, 0.1, 0.0]]), 0.02, np.empty((2, 3)))


_LOADERS = {
    "cbf": _cbf,
    "uniform": _uniform,
    "gaussian": _gaussian,
    "fewest-edges": _fewest_edges,
    "tracks": _tracks,
    "world": _world,  # the world's pair loop and step (kernels.geometry): WorldModel.prepare
}


def warm_up(groups: Iterable[str] | None = None) -> None:
    """Load the kernels of ``groups`` (every group when None), compiling and caching them first if no
    process has yet, by calling each once on a small problem. Idempotent per group; a no-op without numba.

    A process that runs the controller calls it before it says it is ready, with the groups its
    controller uses (:meth:`DroneController.__init__ <swarm_runtime.control.controller.DroneController>`):
    the first call of a kernel otherwise pays its loading. Every :class:`~swarm_runtime.control.cbf.FovCbf`
    loads ``cbf`` when it is built (its solve calls it on every tick); with no group given, ``cbf`` is
    loaded here too, so numba's set-up (the larger part of the cost) is paid before the first tick.

    Raises
    ------
    ValueError
        A group not in :data:`GROUPS`.
    """
    global READY
    wanted = list(GROUPS) if groups is None else list(dict.fromkeys(groups))
    unknown = [g for g in wanted if g not in _LOADERS]
    if unknown:
        raise ValueError(f"unknown kernel groups {unknown}; expected some of {GROUPS}")
    if not wanted and not WARM:
        wanted = ["cbf"]  # numba's registries loaded by the kernels every controller's FovCbf calls
    todo = [g for g in wanted if g not in WARM]
    if todo:
        with compile_lock(), numba_setup.deferred_blas_check():
            for group in todo:
                _LOADERS[group]()
                WARM.add(group)
        # numba's types, templates and registries (some 75,000 objects, for the life of the process) out of
        # the cyclic collector's reach: every full collection otherwise walks them (48 ms against 14 ms
        # without numba: a stall of two ticks in an agent, whenever one comes), as does the exit.
        gc.freeze()
    READY = WARM.issuperset(GROUPS)
