"""Loading the compiled kernels once per process, before the first tick needs them.

A kernel's first call in a process loads it from numba's on-disk cache (0.3-0.5 s, most of it numba's own
set-up), or compiles it when no process has yet (about 17 s of CPU for all of them). :func:`warm_up` does
that for every kernel at once, under :func:`~swarm_runtime.control.kernels.compile_lock`, so that an agent
pays it while it starts (``DroneController`` calls it) and not at its first tick, and so that a dozen
processes started together compile once.
"""

from __future__ import annotations

import numpy as np

from swarm_runtime.control.kernels import COMPILED, cell, compile_lock, gaussian, vertices

#: True once :func:`warm_up` has run in this process.
READY = False


def warm_up() -> None:
    """Load every kernel (compiling and caching them first if no process has yet), by calling each once
    on a small problem. Idempotent; a no-op without numba. A process that runs the controller calls it
    before it says it is ready (the first call of a kernel otherwise pays its loading, 0.3-0.5 s)."""
    global READY
    if READY or not COMPILED:
        READY = True
        return
    with compile_lock():
        room = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 6.0], [0.0, 6.0]])
        cell.uniform_coverage_command(
            2.0, 2.0, 0.1, np.array([[1.0, 1.0, 0.5]]), room, 3.0, 18.0, 4.5, 81.0, 0.5
        )
        cell.uniform_cell_moments(2.0, 2.0, np.array([[3.0, 2.5]]), room, 3.0, 18.0, 4.5, 81.0)
        gl = np.array([0.1, 0.5, 0.9]), np.array([0.3, 0.4, 0.3])
        gaussian.gaussian_cell_moments(
            2.0, 2.0, np.array([[3.0, 2.5]]), room, 3.0, 7.0, 3.0, 1.0, 0.5, *gl, 3.0, 0.785, 64
        )  # fmt: skip
        box = np.array([[1.0, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]])
        one = np.ones(1)
        for fixed in (False, True):
            vertices.least_l1_vertex(
                box, -np.ones(6), np.array([[1.0, 0.2, 0.1]]), 2 * one, one, np.zeros(3), np.ones(3),
                fixed, 0.0, 0.0, np.empty(1), np.empty(3),
            )  # fmt: skip
    READY = True
