"""An in-process lockstep run: the world's model and every drone's controller in one loop, no Zenoh.

Each tick does what a lockstep ``swarm run`` does, in the same order and through the same code: the
world's :class:`~world_server.model.WorldModel` computes every drone's detections from the true poses;
each detections message is encoded and decoded through :mod:`swarm_runtime.wire.messages` exactly as on the
wire; each drone's :class:`~swarm_runtime.control.controller.DroneController` (built, as an agent builds it, from
the scenario map the world serves) answers; its command crosses the wire format the same way; the world
applies it unless it breaks the speed limits (as the world server rejects such a command) and integrates
one dt. The poses and commands are therefore bit-identical to those a ``swarm run`` of the same scenario
records (``tests/test_sweep.py`` checks it tick by tick against a real recording); only ``solve_us``,
a wall-clock measurement, differs.

The result, :class:`InMemoryRun`, offers the part of :class:`~swarm_runtime.bag.recording.Recording`'s reading
API that :func:`swarm_runtime.bag.metrics.compute` uses, so a sweep computes a run's figures with the very
definitions of ``swarm run``'s summary.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field

from swarm_runtime.scenario import Scenario, scenario_from_map, scenario_from_toml
from swarm_runtime.wire import messages
from swarm_runtime.wire.messages import Command, Detections, WorldState
from world_server.model import WorldModel
from world_server.sensor import SensorModel, tick_detections

__all__ = ["InMemoryRun", "StateStamp", "run_lockstep"]


@dataclass(frozen=True)
class StateStamp:
    """The wall-clock time at which a tick's world state was complete (``log_time_ns`` as in MCAP)."""

    log_time_ns: int


@dataclass
class InMemoryRun:
    """What a lockstep run produced, kept in memory; reads like a :class:`~swarm_runtime.bag.recording.Recording`.

    Parameters
    ----------
    scenario : Scenario
        The scenario that ran.
    states : list of WorldState
        World state of every tick (poses before the tick's step, edges of the tick's detections).
    cmds : dict of int to list of (tick, Command)
        Every drone's decoded commands, sorted by tick.
    dets : dict of int to list of (tick, Detections)
        Every drone's decoded detections, with a sensor model (the sensing error metrics read them) or a
        plant with dynamics (they carry the drones' measured twist) only.
    stamps : list of StateStamp
        Wall-clock time of each state.
    wall_time : float
        Wall time of the whole run, s.
    """

    scenario: Scenario
    states: list[WorldState] = field(default_factory=list)
    cmds: dict[int, list[tuple[int, Command]]] = field(default_factory=dict)
    stamps: list[StateStamp] = field(default_factory=list)
    wall_time: float = 0.0
    dets: dict[int, list[tuple[int, Detections]]] = field(default_factory=dict)
    run_id: str | None = None
    decode_errors: int = 0
    truncated: bool = False

    @property
    def scenario_toml(self) -> str:
        """The resolved scenario as TOML text (as a recording's ``scenario`` metadata holds it)."""
        return self.scenario.to_toml()

    @property
    def total(self) -> int:
        """Messages a recording of this run would hold (states, detections and commands)."""
        return len(self.states) * (1 + 2 * len(self.scenario.drones))

    def world_states(self) -> list[WorldState]:
        """The world state of every tick, sorted by tick."""
        return self.states

    def commands(self) -> dict[int, list[tuple[int, Command]]]:
        """Commands per drone id, as ``(tick, Command)`` sorted by tick."""
        return self.cmds

    def detections(self) -> dict[int, list[tuple[int, Detections]]]:
        """Detections per drone id as ``(tick, Detections)``, as sent; kept only for a run with a sensor
        model or a plant with dynamics (with perfect sensing and the kinematic plant they are the truth of
        the world states, and empty lists here)."""
        return self.dets

    def messages(self, topics: Iterable[str] | None = None, kinds: Iterable[str] | None = None) -> Iterator:
        """Time stamps of the world states (the only messages :func:`metrics.compute` iterates over)."""
        if kinds is not None and "world_state" not in set(kinds):
            return iter(())
        return iter(self.stamps)


def _wire_scenarios(scenario: Scenario) -> tuple[Scenario, Scenario]:
    """The scenario as the world reads it (the TOML file ``swarm run`` writes) and as each agent builds
    it (the config map the world serves, through msgpack): identical by construction, taken the same way."""
    world_side = scenario_from_toml(scenario.to_toml(), "<world>", default_name=scenario.name)
    served = messages.decode_config(messages.encode_config(world_side.to_map()))
    return world_side, scenario_from_map(served, source="config")


_ROUND_TRIPS: dict[type, tuple[Callable, Callable, Callable]] = {
    Detections: (messages.lossless_detections, messages.encode_detections, messages.decode_detections),
    Command: (messages.lossless_cmd, messages.encode_cmd, messages.decode_cmd),
    WorldState: (messages.lossless_world_state, messages.encode_world_state, messages.decode_world_state),
}


def _over_the_wire(msg):
    """``msg`` as the other side of the wire decodes it: the message itself when
    :mod:`~swarm_runtime.wire.messages` can tell that the round trip gives it back unchanged (the engine's
    messages, every tick: a third of a run's time was spent encoding and decoding them), else the real
    round trip (which raises :class:`~swarm_runtime.errors.DecodeError` where the wire would)."""
    lossless, encode, decode = _ROUND_TRIPS[type(msg)]
    same = lossless(msg)
    return same if same is not None else decode(encode(msg))


def _detections_over_the_wire(msg: Detections) -> Detections:
    """:func:`_over_the_wire` of a detections message (the call per drone and tick without the lookup)."""
    same = messages.lossless_detections(msg)
    return same if same is not None else messages.decode_detections(messages.encode_detections(msg))


def _cmd_over_the_wire(msg: Command) -> Command:
    """:func:`_over_the_wire` of a command."""
    same = messages.lossless_cmd(msg)
    return same if same is not None else messages.decode_cmd(messages.encode_cmd(msg))


def run_lockstep(
    scenario: Scenario,
    *,
    on_tick: Callable[[int], None] | None = None,
) -> InMemoryRun:
    """Run ``scenario`` in lockstep, in this process, exactly as ``swarm run`` would.

    Parameters
    ----------
    scenario : Scenario
        The resolved scenario (overrides applied; its ``mode`` is ignored: this is always lockstep).
    on_tick : callable, optional
        Called with the tick number after each tick (progress).

    Returns
    -------
    InMemoryRun
    """
    world_side, agent_side = _wire_scenarios(scenario)
    model = WorldModel(world_side)
    model.prepare()  # the plant before the controllers: crazyflow must load before scipy
    sensor = SensorModel.of(world_side)
    keep_dets = sensor is not None or model.dynamics is not None
    ids = model.ids
    controllers = {i: agent_side.drone_controller(i) for i in ids}
    # The world rejects a command faster than the limits (server.WorldServer._on_cmd), with its tolerance.
    speed_limit = world_side.cbf.v_max * (1.0 + 1e-6) + 1e-9
    omega_limit = world_side.cbf.omega_max * (1.0 + 1e-6) + 1e-9
    out = InMemoryRun(scenario=world_side, cmds={i: [] for i in ids}, dets={i: [] for i in ids})
    dt = world_side.dt
    rejected = 0
    wall0 = time.perf_counter()
    for tick in range(world_side.ticks):
        t = tick * dt
        # As the world server builds them (WorldServer._publish_detections): the same code, the same draws.
        seen, sensed = tick_detections(model, sensor, tick, t)
        applied: dict[int, tuple[float, float, float]] = {}
        sent = time.perf_counter()
        for i in ids:
            received = _detections_over_the_wire(sensed[i])
            if keep_dets:
                out.dets[i].append((tick, received))
            wire = _cmd_over_the_wire(controllers[i].step(received))
            out.cmds[i].append((wire.tick, wire))
            vx, vy, omega = wire.u
            if math.hypot(vx, vy) > speed_limit or abs(omega) > omega_limit:
                rejected += 1
                continue
            applied[i] = wire.u
        wait_us = (time.perf_counter() - sent) * 1e6
        hover = [i for i in ids if i not in applied]
        state = WorldState(
            tick,
            t,
            tuple(model.pose_rows()),
            tuple(WorldModel.edges(seen)),
            {"hover": hover, "rejected": rejected, "wait_us": wait_us},
        )
        out.states.append(_over_the_wire(state))
        out.stamps.append(StateStamp(time.time_ns()))
        model.step(applied)
        if on_tick is not None:
            on_tick(tick)
    out.wall_time = time.perf_counter() - wall0
    return out
