"""What the world's tick acts on: a simulator, or real drones. The tick loop is the same for both.

Each tick the server calls, in order: :meth:`refresh` (before the detections: a hardware plant writes the
newest measured poses into the model, so the same FOV filter computes the detections from them),
:meth:`decide` (after the commands are collected: a hardware plant's safety supervisor decides what each
drone is sent; what it returns goes into ``world/state``), :meth:`apply` (a simulated plant integrates
eq. 2; a hardware plant sends the decisions to the command sink). :meth:`finished` ends the run.

:class:`SimulatedPlant` is exactly what the world did before plants existed (``WorldModel.step`` on the
collected commands, for ``scenario.ticks`` ticks): a ``swarm run`` is bit for bit what it was.
:class:`HardwarePlant` is a pose source, the supervisor (:mod:`.supervisor`) and a command sink; it
publishes and records the raw poses it received (``world/poses``), every supervisor decision
(``world/events``) and, every tick, what each vehicle reports about itself and what actually left for it
(``world/vehicles``: mode, armed, landed state, battery, link, setpoints sent, failed sends, the largest
gap), which the supervisor also watches. It runs until the supervisor says the flight is over (the run phase lasts the
scenario's duration; preflight, takeoff and landing come on top).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable, Mapping
from typing import Any, Protocol

from swarm_runtime.hardware.base import (
    CommandAck,
    CommandSink,
    HardwareError,
    PoseSample,
    PoseSource,
    SendStats,
    SupervisorLimits,
    VehicleStatus,
)
from swarm_runtime.process import emit_status
from swarm_runtime.scenario import Scenario
from swarm_runtime.wire import messages
from swarm_runtime.wire.vehicle_messages import VehicleReport, VehicleRow, encode_vehicle_report

from .intake import LatestCommand
from .model import Command3, WorldModel
from .supervisor import CommandInput, Decision, Supervisor

log = logging.getLogger("world")


class Plant(Protocol):
    """What the tick loop drives (see the module docstring for the order of the calls)."""

    hardware: bool

    def finished(self, tick: int) -> bool: ...

    def refresh(self, tick: int, t: float) -> None: ...

    def decide(
        self, tick: int, t: float, commands: Mapping[int, Command3], latest: Mapping[int, LatestCommand]
    ) -> dict[str, Any]: ...

    def apply(self, commands: Mapping[int, Command3]) -> None: ...

    def close(self) -> None: ...


class SimulatedPlant:
    """The simulator: the model integrates each drone's collected command (eq. 2, exact); missing -> hover."""

    hardware = False

    def __init__(self, model: WorldModel, ticks: int) -> None:
        self.model = model
        self.ticks = ticks

    def finished(self, tick: int) -> bool:
        return tick >= self.ticks

    def refresh(self, tick: int, t: float) -> None:
        """Nothing: the model's poses are the truth."""

    def decide(self, tick, t, commands, latest) -> dict[str, Any]:
        return {}

    def apply(self, commands: Mapping[int, Command3]) -> None:
        self.model.step(commands)

    def close(self) -> None:
        """Nothing to release."""


class HardwarePlant:
    """Real drones: measured poses in, the supervisor's decisions out to a command sink.

    Parameters
    ----------
    model : WorldModel
        The world's model; its poses are overwritten by the measured ones every tick.
    scenario : Scenario
        The resolved scenario (room, speed limits, stale_after, the run's duration).
    source : PoseSource
        Where poses come from (not started).
    sink : CommandSink
        Where commands go (not started; may be the source itself, e.g. MAVLink vehicles; a
        :class:`~swarm_runtime.hardware.base.DryRunSink` with ``dry_run``).
    limits : SupervisorLimits
        The hardware file's ``[supervisor]``.
    publish : callable
        ``publish(kind, payload)`` with kind ``"events"``, ``"poses"`` or ``"vehicles"``: the server puts
        it on ``world/<kind>`` and records it.
    dry_run : bool
        Nothing is flown (the sink sends nothing): no takeoff, landings over at once.
    """

    hardware = True

    def __init__(
        self,
        model: WorldModel,
        scenario: Scenario,
        source: PoseSource,
        sink: CommandSink,
        limits: SupervisorLimits,
        publish: Callable[[str, bytes], None],
        *,
        dry_run: bool = False,
    ) -> None:
        self.model = model
        self.scenario = scenario
        self.source = source
        self.sink = sink
        self.limits = limits
        self.publish = publish
        self.dry_run = dry_run
        self.supervisor = Supervisor.for_scenario(scenario, limits, dry_run=dry_run)
        self.ids = tuple(scenario.drone_ids)
        self._lock = threading.Lock()
        self._request: str | None = None
        self._requested_by = ""
        self._poses: dict[int, PoseSample] = {}
        self._decision: Decision | None = None
        self._tick, self._t = 0, 0.0
        self._takeoff: threading.Thread | None = None
        self._takeoff_error: str | None = None
        self.events = 0
        self.running = False
        self._sends: dict[int, SendStats] = {}

    # ------------------------------------------------------------------------------------ lifecycle

    def start(self) -> None:
        """Start the source and the sink (raise :class:`HardwareError` if one cannot be reached)."""
        self.source.start()
        if self.sink is not self.source:
            self.sink.start()
        if getattr(self.sink, "forward_mocap", "off") != "off" and hasattr(self.source, "on_frame"):
            # each fresh mocap frame into the estimators as it arrives (the mocap rate), not once a tick;
            # the tick's own forward_poses still keeps the height hold's mocap height
            self.source.on_frame = self.sink.forward_poses
        log.info(
            "hardware: poses from %s, commands to %s%s",
            self.source.name,
            self.sink.name,
            " (DRY RUN: nothing is sent)" if self.dry_run else "",
        )

    def request(self, cmd: str, who: str) -> None:
        """An operator request (``"stop"`` / ``"estop"``), from any thread; an estop is never downgraded."""
        if cmd not in messages.CTL_COMMANDS:
            raise ValueError(f"unknown request {cmd!r}")
        with self._lock:
            if self._request != "estop":
                self._request, self._requested_by = cmd, who
        log.warning("%s requested %s", who, cmd)

    def close(self) -> None:
        """Land whoever is still in the air (the loop died before the supervisor finished), then close."""
        try:
            up = [i for i, s in self.supervisor.states.items() if s in ("flying", "hovering")]
            if up and self.supervisor.phase != "preflight":
                log.error("the world stops with drones %s in the air: landing them", up)
                for i in up:
                    self._call("land", i)
        finally:
            for part in (self.sink, self.source):
                try:
                    part.close()
                except Exception as exc:  # closing must not hide the reason we stop
                    log.error("closing %s: %s", part.name, exc)

    # ------------------------------------------------------------------------------------ the tick

    def finished(self, tick: int) -> bool:
        return self._decision is not None and self._decision.done

    def refresh(self, tick: int, t: float) -> None:
        """The newest measured poses into the model (and ``world/poses``), before the detections."""
        self._tick, self._t = tick, t
        samples = self.source.latest()
        now = time.monotonic()
        self._poses = samples
        rows, heights = [], []
        for i in self.ids:
            s = samples.get(i)
            if s is None:
                continue
            rows.append((i, s.x, s.y, s.theta, now - s.stamp))
            if math.isfinite(s.z):
                heights.append((i, s.z))
            if math.isfinite(s.x) and math.isfinite(s.y) and math.isfinite(s.theta):
                self.model.poses[i] = (s.x, s.y, s.theta)
        self.publish(
            "poses",
            messages.encode_pose_report(
                messages.PoseReport(tick, t, self.source.name, tuple(rows), tuple(heights))
            ),
        )
        if samples:
            try:
                self.sink.forward_poses(samples)
            except HardwareError as exc:
                log.error("forwarding poses to %s: %s", self.sink.name, exc)

    def decide(
        self, tick: int, t: float, commands: Mapping[int, Command3], latest: Mapping[int, LatestCommand]
    ) -> dict[str, Any]:
        """The supervisor's decision of this tick; published as events, summed up for ``world/state``."""
        now = time.monotonic()
        cmd_in: dict[int, CommandInput | None] = {}
        for i in self.ids:
            lc = latest.get(i)
            cmd_in[i] = None if lc is None or lc.issued < 0 else CommandInput(lc.u, now - lc.issued)
        with self._lock:
            request, self._request = self._request, None
            who = self._requested_by
        if self._takeoff_error is not None and request is None:
            request, who = "stop", f"the sink's takeoff failed ({self._takeoff_error})"
            self._takeoff_error = None
        try:
            links = self.sink.links_up()
        except HardwareError as exc:
            log.error("link state from %s: %s", self.sink.name, exc)
            links = {}
        vehicles: dict[int, VehicleStatus] = self._ask("vehicle_status")
        self._sends = sends = self._ask("send_stats")
        acks: dict[int, CommandAck] = self._ask("acks")
        decision = self.supervisor.step(
            now,
            self._poses,
            links,
            cmd_in,
            request,
            who or "operator",
            vehicles=vehicles,
            sends=sends,
            acks=acks,
        )
        self._decision = decision
        for ev in decision.events:
            self.events += 1
            msg = messages.WorldEvent(tick, t, ev.kind, ev.phase, ev.drones, ev.reason)
            self.publish("events", messages.encode_world_event(msg))
            warn = ("land", "estop", "reject", "hold", "vehicle", "nack")
            level = logging.WARNING if ev.kind in warn else logging.INFO
            who = f" drones {list(ev.drones)}" if ev.drones else ""
            log.log(level, "supervisor [%s] %s%s: %s", ev.phase, ev.kind, who, ev.reason)
            emit_status("supervisor", kind=ev.kind, phase=ev.phase, drones=list(ev.drones), reason=ev.reason)
        self.publish("vehicles", encode_vehicle_report(self._vehicle_report(tick, t, links, vehicles, sends)))
        return {
            "phase": decision.phase,
            "sent": [[i, a.kind] for i, a in sorted(decision.actions.items())],
            "states": [[i, s] for i, s in sorted(decision.states.items())],
        }

    def _ask(self, method: str) -> dict:
        """A sink's telemetry (``vehicle_status``, ``send_stats``, ``acks``); {} from a sink that has none
        or fails to answer (its link state still lands a drone it cannot reach)."""
        fn = getattr(self.sink, method, None)
        if fn is None:
            return {}
        try:
            return dict(fn())
        except HardwareError as exc:
            log.error("%s from %s: %s", method, self.sink.name, exc)
            return {}

    def _vehicle_report(
        self,
        tick: int,
        t: float,
        links: Mapping[int, bool],
        vehicles: Mapping[int, VehicleStatus],
        sends: Mapping[int, SendStats],
    ) -> VehicleReport:
        rows = []
        states = self.supervisor.states
        for i in self.ids:
            st, sn = vehicles.get(i), sends.get(i)
            rows.append(
                VehicleRow(
                    i,
                    state=states.get(i),
                    mode=st.mode if st else None,
                    offboard=st.offboard if st else None,
                    armed=st.armed if st else None,
                    landed=st.landed if st else None,
                    battery_v=st.battery_v if st else None,
                    battery_v_cell=st.battery_v_per_cell if st else None,
                    battery_pct=st.battery_pct if st else None,
                    failsafe=st.failsafe if st else None,
                    link_ok=bool(links.get(i, False)),
                    sent=sn.sent if sn else None,
                    failed=sn.failed if sn else None,
                    max_gap=sn.max_gap if sn else None,
                )
            )
        return VehicleReport(tick, t, tuple(rows))

    def vehicle_summary(self) -> dict[str, dict[str, Any]]:
        """Per drone, what actually left for its vehicle over the flight (``swarm fly``'s summary)."""
        out: dict[str, dict[str, Any]] = {}
        for i in self.ids:
            sn = self._sends.get(i)
            if sn is not None:
                out[str(i)] = {
                    "sent": sn.sent,
                    "failed": sn.failed,
                    "max_gap": round(sn.max_gap, 4),
                    "failures": dict(sn.failures),
                }
        return out

    def apply(self, commands: Mapping[int, Command3]) -> None:
        """Send the decisions to the sink (the supervisor is its only caller)."""
        decision = self._decision
        if decision is None:
            return
        takeoff = [i for i, a in decision.actions.items() if a.kind == "takeoff"]
        if takeoff:
            # arm_and_takeoff blocks (mode switches, acknowledgements): on a thread of its own, so that
            # the tick goes on (poses, detections, the supervisor's checks, the hover stream). A land or
            # estop sent while it runs is never overtaken by its arming (the sinks see to that).
            self._takeoff = threading.Thread(target=self._arm_and_takeoff, args=(takeoff,), daemon=True)
            self._takeoff.start()
        for i, action in decision.actions.items():
            if action.kind == "velocity":
                self._call("send_velocity", i, *action.u)
            elif action.kind in ("hover", "land", "estop", "release"):
                self._call(action.kind, i)

    def _arm_and_takeoff(self, drones: list[int]) -> None:
        lim = self.limits
        try:
            self.sink.arm_and_takeoff(drones, lim.takeoff_altitude, lim.takeoff_time)
        except HardwareError as exc:
            log.error("takeoff: %s", exc)
            self._takeoff_error = str(exc)

    def _call(self, method: str, drone: int, *args: float) -> None:
        try:
            getattr(self.sink, method)(drone, *args)
        except HardwareError as exc:
            log.error("%s(%d) on %s: %s", method, drone, self.sink.name, exc)
