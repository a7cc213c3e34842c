"""The kernels' start-up: a fresh process loads only the kernel groups its controller calls, answers numba's
BLAS check without importing scipy.linalg, and its kernels' results do not depend on it."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from swarm_runtime.control import kernels
from swarm_runtime.control.controller import kernel_groups
from swarm_runtime.control.kernels import numba_setup, warm
from swarm_runtime.control.params import CbfParams
from swarm_runtime.scenario import load_scenario

ROOT = Path(__file__).resolve().parent.parent

_PROBE = r"""
import json, re, sys
from swarm_runtime.control.types import Detections
from swarm_runtime.scenario import load_scenario
from swarm_runtime.control.kernels import warm
sc = load_scenario(sys.argv[1])
ctl = sc.drone_controller(sc.drones[0].id)
warmed = sorted(warm.WARM)
cmd = ctl.step(Detections(0, 0.0, (2.0, 2.0, 0.0), ((2, 1.0, 0.5),)))
import gc, time
t0 = time.process_time()
gc.collect()
out = {"full_gc_s": time.process_time() - t0, "frozen": gc.get_freeze_count(), "warm_at_ready": warmed, "scipy_linalg": "scipy.linalg" in sys.modules, "cmd": re.sub(r"solve_us=[0-9.e+-]+", "", repr(cmd))}
if "numba.np.arraymath" in sys.modules:
    import numba.np.arraymath as am, numba.np.linalg as la
    out["have_blas"] = am._HAVE_BLAS
    out["restored"] = am.ensure_blas is la.ensure_blas and la.ensure_blas.__module__ == "numba.np.linalg"
print(json.dumps(out))
"""


def _probe(scenario: str, no_jit: bool = False) -> dict:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    env.pop("SWARM_NO_JIT", None)
    if no_jit:
        env["SWARM_NO_JIT"] = "1"
    proc = subprocess.run(
        [sys.executable, "-c", _PROBE, scenario],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
        cwd="/",
    )
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.mark.skipif(not kernels.COMPILED, reason="numba not importable or SWARM_NO_JIT set")
def test_a_uniform_agent_loads_only_its_kernels_and_no_scipy_linalg():
    got = _probe("paper-coverage-symmetric")
    # warmed in the constructor, before the first tick: its density's and the CBF's (every FovCbf's)
    assert got["warm_at_ready"] == ["cbf", "uniform"]
    assert got["scipy_linalg"] is False
    assert got["have_blas"] is True  # numba's answer unchanged: scipy's cython_blas is installed
    assert got["restored"] is True  # numba's own ensure_blas back in both modules afterwards
    assert got["frozen"] > 50_000  # numba's objects out of the collector's reach: a full collection is cheap


@pytest.mark.skipif(not kernels.COMPILED, reason="numba not importable or SWARM_NO_JIT set")
def test_the_first_command_is_the_plain_python_one():
    assert _probe("paper-coverage-symmetric")["cmd"] == _probe("paper-coverage-symmetric", no_jit=True)["cmd"]


def test_kernel_groups_follow_the_task_and_the_relaxation():
    sc = load_scenario("paper-coverage-symmetric")
    task = sc.drones[0].task
    assert kernel_groups(task, CbfParams()) == ("uniform",)
    assert kernel_groups(task, CbfParams(relaxation="fewest-edges")) == ("uniform", "fewest-edges")

    class Gaussian:
        kind = "coverage"
        density = {"kind": "gaussian", "mean": (1.0, 2.0), "sigma": 1.5}

    class Hold:
        kind = "hold"

    assert kernel_groups(Gaussian(), CbfParams()) == ("gaussian",)
    assert kernel_groups(Hold(), CbfParams()) == ()


def test_warm_up_rejects_an_unknown_group_and_is_idempotent():
    with pytest.raises(ValueError, match="unknown kernel groups"):
        warm.warm_up(("quadratic",))
    warm.warm_up()
    assert warm.READY and set(warm.GROUPS) == warm.WARM
    warm.warm_up(("uniform",))  # nothing left to load
    assert warm.READY


def test_scipy_cython_blas_is_found_as_a_file():
    assert numba_setup.scipy_has_cython_blas() is True
