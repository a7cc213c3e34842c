"""A Crazyflie through the ``crazyflow`` library (0.4.0; optional extra ``physics``): its identified model
and its onboard (Mellinger) state controller, flown by velocity setpoints at the world's rate.

Velocity-only tracking through crazyflow's state control (``/work/shared/notes/dynamics.md``, measured):
every tick each drone's state setpoint is its current position (so the position error is zero and the
controller is a pure velocity loop), the velocity the world-frame command (the body command rotated by the
drone's measured yaw at the start of the tick), vertical velocity and acceleration zero, the height the
flight altitude, and the yaw a reference integrated at the commanded yaw rate (also sent as the body rate
``wz``). The simulator then runs ``freq / state_freq`` physics steps (``freq`` 500 Hz, the state
controller at the world's ``1 / dt``). The pose the world sees is the simulated position's ``(x, y)`` and
yaw; the twist is the simulated world velocity in the body frame, and the body yaw rate.

crazyflow switches scipy's array API on (``SCIPY_ARRAY_API=1``) and refuses to load once scipy was imported
without it: :func:`load_crazyflow` imports it first when it can, and otherwise says what to do. The world
process imports no scipy, so it always can; an in-process run prepares its plant before it builds its
controllers; a process that runs controllers before its first crazyflow plant calls :func:`prepare_process`
at start. Building the simulator and compiling its step take 10-20 s: :meth:`CrazyflowPlant.prepare` does it
(the world calls it once it listens, while its agents start), else the first step.
"""

from __future__ import annotations

import importlib.util
import math
import os
import sys
from collections.abc import Mapping, MutableMapping
from types import ModuleType
from typing import Any

import numpy as np

from swarm_runtime.errors import SwarmError

from .lag import Command3, Pose, wrap_angle

__all__ = ["PHYSICS_FREQ", "CrazyflowPlant", "PlantError", "load_crazyflow", "prepare_process"]

#: crazyflow's physics and attitude-loop rate, Hz; the world's 1 / dt must divide it.
PHYSICS_FREQ = 500
_INSTALL = "pip install 'swarm-runtime[physics]' (crazyflow 0.4.0)"


class PlantError(SwarmError):
    """A plant cannot be built or stepped (its library is missing, or cannot be loaded in this process)."""


def prepare_process() -> bool:
    """Make this process able to load crazyflow later: if crazyflow is installed and scipy not yet imported,
    import crazyflow now (which switches scipy's array API on). Call it first thing in a process that will
    run controllers before its first crazyflow plant (e.g. a sweep's worker). Returns whether crazyflow
    is loaded."""
    if "crazyflow" in sys.modules:
        return True
    if importlib.util.find_spec("crazyflow") is None or "scipy" in sys.modules:
        return False
    load_crazyflow()
    return True


def load_crazyflow() -> ModuleType:
    """``crazyflow``, imported (once).

    Raises
    ------
    PlantError
        When it is not installed, or when this process imported scipy before without its array API.
    """
    if "crazyflow" in sys.modules:
        return sys.modules["crazyflow"]
    if importlib.util.find_spec("crazyflow") is None:  # not installed: say that first, whatever else is wrong
        raise PlantError(
            f"the crazyflow plant needs the optional extra `physics`: {_INSTALL} (not installed)"
        )
    if "scipy" in sys.modules and os.environ.get("SCIPY_ARRAY_API") != "1":
        raise PlantError(
            "the crazyflow plant needs scipy's array API, which must be on before scipy is imported, and "
            "this process imported scipy first: start it with SCIPY_ARRAY_API=1 in its environment, or call "
            "swarm_runtime.dynamics.crazyflow_plant.prepare_process() before anything imports scipy"
        )
    try:
        import crazyflow  # noqa: PLC0415 - an optional extra, loaded only for this plant
    except ImportError as exc:
        raise PlantError(
            f"the crazyflow plant needs the optional extra `physics`: {_INSTALL} ({exc})"
        ) from None
    return crazyflow


def state_freq_of(dt: float) -> int:
    """The state controller's rate for the world's tick ``dt``: ``1 / dt``, which must divide
    :data:`PHYSICS_FREQ` (else :class:`PlantError`)."""
    freq = round(1.0 / dt)
    if freq < 1 or abs(freq * dt - 1.0) > 1e-9 or PHYSICS_FREQ % freq:
        raise PlantError(f"the crazyflow plant needs 1 / dt to divide {PHYSICS_FREQ} Hz, got dt = {dt} s")
    return freq


def _yaw_of(quat: np.ndarray) -> np.ndarray:
    """Yaw of scipy-order ``(x, y, z, w)`` quaternions (rows)."""
    x, y, z, w = quat[:, 0], quat[:, 1], quat[:, 2], quat[:, 3]
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


class CrazyflowPlant:
    """Every drone of a run as a simulated Crazyflie (see the module docstring).

    Parameters
    ----------
    drone : str
        crazyflow's drone model (``cf21B_500``, ``cf2x_L250``, ...).
    altitude : float
        The height the flight is held at, m.
    poses : mapping of int to (x, y, theta)
        Drone ids and initial poses (hovering there, at rest).
    dt : float
        The world's tick, s (``1 / dt`` must divide :data:`PHYSICS_FREQ`).
    seed : int
        The run's seed (crazyflow's JAX key).
    """

    def __init__(self, drone: str, altitude: float, poses: Mapping[int, Pose], dt: float, seed: int) -> None:
        self._state_freq = state_freq_of(dt)
        if "crazyflow" not in sys.modules and importlib.util.find_spec("crazyflow") is None:
            raise PlantError(f"the crazyflow plant needs the optional extra `physics`: {_INSTALL}")
        self.ids = tuple(poses)
        self.dt = dt
        self.altitude = altitude
        self._drone, self._seed = drone, int(seed) % 2**32
        start = np.array([poses[i] for i in self.ids], dtype=float).reshape(len(self.ids), 3)
        # The state before the simulator exists (drones at rest at their poses): tick 0's twist.
        self._pos = np.column_stack([start[:, :2], np.full(len(self.ids), altitude)])
        self._vel = np.zeros((len(self.ids), 3))
        self._yaw = start[:, 2].copy()
        self._wz = np.zeros(len(self.ids))
        self._yaw_ref = start[:, 2].copy()
        self.sim: Any = None

    def prepare(self) -> None:
        """Load crazyflow, build the simulator and compile its step (10-20 s on a laptop CPU; the world
        calls it while its agents start, the first :meth:`step` otherwise). The drones stay where they are."""
        if self.sim is not None:
            return
        load_crazyflow()
        import jax.numpy as jnp  # noqa: PLC0415 - crazyflow's dependency
        from crazyflow.control import Control  # noqa: PLC0415
        from crazyflow.control.transform import motor_force2rotor_vel  # noqa: PLC0415
        from crazyflow.drones import Drone  # noqa: PLC0415
        from crazyflow.dynamics import Dynamics, load_params  # noqa: PLC0415
        from crazyflow.sim import Sim  # noqa: PLC0415

        self._jnp = jnp
        n = len(self.ids)
        model = Drone[self._drone]
        sim = Sim(
            n_drones=n,
            drone=model,
            control=Control.state,
            freq=PHYSICS_FREQ,
            state_freq=self._state_freq,
            rng_key=self._seed,
        )
        self._steps = PHYSICS_FREQ // self._state_freq
        params = load_params(Dynamics.first_principles, model)
        mass = float(np.asarray(params["mass"]))
        gravity = float(np.linalg.norm(np.asarray(params["gravity_vec"])))
        hover_rpm = motor_force2rotor_vel(jnp.full((4,), mass * gravity / 4.0), params["rpm2thrust"])
        states = sim.data.states.replace(
            pos=jnp.asarray(self._pos[None], dtype=jnp.float32),
            quat=jnp.asarray(self._quat(self._yaw)[None], dtype=jnp.float32),
            rotor_vel=jnp.broadcast_to(hover_rpm, (1, n, 4)).astype(jnp.float32),
        )
        sim.data = sim.data.replace(states=states)
        sim.build_default_data()
        self._cmd = np.zeros((1, n, 16))
        self.sim = sim
        # Compile the step now (hover ticks), then go back to the start, so that the run's first tick is not
        # slow: twice, since a step from the reset's output compiles again (measured: 3-7 s at tick 0).
        for _ in range(2):
            self._stage({})
            sim.step(self._steps)
            sim.reset()
        self._yaw_ref = self._yaw.copy()

    @staticmethod
    def _quat(yaw: np.ndarray) -> np.ndarray:
        out = np.zeros((len(yaw), 4))
        out[:, 2], out[:, 3] = np.sin(yaw / 2.0), np.cos(yaw / 2.0)
        return out

    def _read(self) -> None:
        """The simulated state, copied to the host (float64)."""
        s = self.sim.data.states
        self._pos = np.asarray(s.pos, dtype=float)[0]
        self._vel = np.asarray(s.vel, dtype=float)[0]
        self._yaw = _yaw_of(np.asarray(s.quat, dtype=float)[0])
        self._wz = np.asarray(s.ang_vel, dtype=float)[0, :, 2]

    def _stage(self, commands: Mapping[int, Command3]) -> None:
        """Each drone's state setpoint for the next tick (see the module docstring)."""
        cmd, dt = self._cmd, self.dt
        for k, i in enumerate(self.ids):
            bx, by, w = commands.get(i, (0.0, 0.0, 0.0))
            c, s = math.cos(self._yaw[k]), math.sin(self._yaw[k])
            self._yaw_ref[k] = wrap_angle(self._yaw_ref[k] + w * dt)
            cmd[0, k, 3], cmd[0, k, 4], cmd[0, k, 15] = c * bx - s * by, s * bx + c * by, w
        cmd[0, :, 0:2] = self._pos[:, 0:2]
        cmd[0, :, 2] = self.altitude
        cmd[0, :, 9:13] = self._quat(self._yaw_ref)
        self.sim.state_control(self._jnp.asarray(cmd, dtype=self._jnp.float32))

    def step(self, poses: MutableMapping[int, Pose], commands: Mapping[int, Command3]) -> None:
        """Fly one tick: each drone's body command (missing: hover) as a state setpoint, then
        ``freq / state_freq`` physics steps; ``poses`` gets the simulated ``(x, y, yaw)``."""
        self.prepare()
        self._stage(commands)
        self.sim.step(self._steps)
        self._read()
        for k, i in enumerate(self.ids):
            pose = (float(self._pos[k, 0]), float(self._pos[k, 1]), wrap_angle(float(self._yaw[k])))
            if all(math.isfinite(v) for v in pose):
                poses[i] = pose

    def twist(self, drone_id: int, theta: float) -> Command3:
        """The drone's measured twist: simulated world velocity in its body frame (heading ``theta``), and
        its body yaw rate."""
        k = self.ids.index(drone_id)
        vx, vy = float(self._vel[k, 0]), float(self._vel[k, 1])
        c, s = math.cos(theta), math.sin(theta)
        return (c * vx + s * vy, -s * vx + c * vy, float(self._wz[k]))

    def heights(self) -> dict[int, float]:
        """Each drone's simulated height, m (the flight is held at ``altitude``)."""
        return {i: float(self._pos[k, 2]) for k, i in enumerate(self.ids)}
