"""The world server process: the run's Zenoh router, its clock, and its ground truth.

Each tick k it publishes every drone's detections (from the true poses), collects the commands, publishes
``world/state`` for tick k (poses, edges and how each drone's command was applied), then integrates one
``dt`` (eq. 2, exact). ``lockstep`` waits for tick k's command of every live agent; ``realtime`` ticks on
the wall clock and holds the latest command (zero-order hold), replaced by hover once older than
``stale_after``. A command's age is counted from the moment the world published the detections it
answers, not from its arrival: a late answer to old detections is as stale as those detections.

Commands are taken on the main thread from a ``FifoChannel`` (no callback thread, no handoff: the tick
loop itself blocks in Zenoh's channel). A wait is bounded by a session-local wake-up sample on the same
channel, put by a watchdog thread at the deadline and by the liveliness callback when an agent comes or
goes. With ``--record FILE`` the world writes every payload it publishes and every sample it receives to
MCAP through a :class:`~swarm_runtime.bag.recording.QueuedWriter` without a thread: the main loop writes what is
queued right after publishing a tick's detections, while the agents compute (a writer thread contending for
the GIL held the loop up as commands came in), and finishes the file before it announces the end.

The command intake (decode, check, apply; lockstep and realtime collection) is :mod:`.intake`; what the
tick acts on is a plant (:mod:`.plant`): the simulator, or real drones (``swarm fly``: measured poses
refresh the model before the detections, the safety supervisor decides what each drone is sent, and
``world/ctl`` is served for the operator's stop / estop).
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING

import msgpack
import zenoh

from swarm_runtime.bag.recorder import sample_publish_time_ns
from swarm_runtime.bag.recording import QueuedWriter, RecordingWriter
from swarm_runtime.errors import DecodeError, RecordingError
from swarm_runtime.hardware.base import HardwareError
from swarm_runtime.process import RejectLog, emit_status, stop_signals_deferred
from swarm_runtime.scenario import Scenario
from swarm_runtime.wire import keys, messages, transport
from swarm_runtime.wire.messages import WorldState

from .intake import CMD_QUEUE, CommandIntake, RunStats
from .model import WorldModel
from .plant import HardwarePlant, Plant, SimulatedPlant
from .sensor import SensorModel, tick_detections

if TYPE_CHECKING:
    from swarm_runtime.hardware.base import CommandSink, PoseSource, SupervisorLimits

log = logging.getLogger("world")

#: Pause between the last tick and withdrawing the world's token, s.
LINGER_S = 0.2
#: Bound on the wait for agents and recorder to leave after the token is withdrawn, s.
LEAVE_TIMEOUT_S = 5.0
#: How often the watchdog looks at the main loop's deadline, s (the slack of agent_timeout).
WATCHDOG_S = 0.05

__all__ = ["CMD_QUEUE", "RunStats", "WorldServer"]

#: The hardware-mode messages a plant publishes, by kind: their keys.
_HARDWARE_KEYS = {"events": keys.world_events, "poses": keys.world_poses, "vehicles": keys.world_vehicles}

#: Exit codes.
EXIT_OK, EXIT_USAGE, EXIT_STARTUP, EXIT_ERROR = 0, 2, 3, 1


class WorldServer:
    """The world of one run, over an open router session.

    Parameters
    ----------
    scenario : Scenario
        The resolved scenario.
    run : str
        Run id.
    session : zenoh.Session
        The router session (the caller owns and closes it).
    wait_recorder : bool
        Wait for the recorder's liveliness token before tick 0.
    start_timeout : float
        Bound on the wait for agents (and recorder), s.
    record : path, optional
        Write the run to this MCAP file (DESIGN.md's layout), finished before the end is announced.
    hardware : (PoseSource, CommandSink, SupervisorLimits, dry_run), optional
        Fly real drones (``swarm fly``; realtime only): a :class:`~.plant.HardwarePlant` instead of the
        simulator, ``world/ctl`` served, ``world/poses`` and ``world/events`` published.
    """

    def __init__(
        self,
        scenario: Scenario,
        run: str,
        session: zenoh.Session,
        *,
        wait_recorder: bool = False,
        start_timeout: float = 60.0,
        progress_every: float = 0.25,
        record: str | Path | None = None,
        hardware: tuple[PoseSource, CommandSink, SupervisorLimits, bool] | None = None,
    ) -> None:
        if hardware is not None and scenario.mode != "realtime":
            raise ValueError("a hardware flight is realtime only (real drones do not wait for a lockstep)")
        if hardware is not None and scenario.plant is not None and not scenario.plant.kinematic:
            raise ValueError("a hardware flight's plant is the real drones: leave [plant] out (or kinematic)")
        self.scenario = scenario
        self.run = run
        self.session = session
        self.wait_recorder = wait_recorder
        self.start_timeout = start_timeout
        self.progress_every = progress_every
        self.model = WorldModel(scenario)
        self.sensor = SensorModel.of(scenario)  # None: perfect sensing, the truth passed through
        self.ids = self.model.ids
        self.stats = RunStats(
            hover_ticks=dict.fromkeys(self.ids, 0),
            stall_hover_ticks=dict.fromkeys(self.ids, 0),
            agent_hover_ticks=dict.fromkeys(self.ids, 0),
            late_ticks=dict.fromkeys(self.ids, 0),
            agent_timeouts=dict.fromkeys(self.ids, 0),
        )
        self.rejects = RejectLog(log)
        self._recorder_alive = False  # under self.intake.cond
        self._config_payload = messages.encode_config(scenario.to_map())
        self._wake_key = keys.world_wake(run)
        self._state_key = keys.world_state(run)
        self.intake = CommandIntake(
            scenario,
            self.ids,
            self._wake_key,
            self.stats,
            self.rejects,
            self._record,
            check_limits=hardware is None,  # a flight's supervisor refuses them itself, with an event
        )
        self._hw_pubs: dict[str, zenoh.Publisher] = {}
        self._initial_state: bytes | None = None  # tick 0's world/state, served to late joiners
        self.plant: Plant
        if hardware is None:
            self.plant = SimulatedPlant(self.model, scenario.ticks)
        else:
            source, sink, limits, dry_run = hardware
            self.plant = HardwarePlant(
                self.model, scenario, source, sink, limits, self._publish_hardware, dry_run=dry_run
            )
        self._rec: QueuedWriter | None = None
        if record is not None:
            self._rec = QueuedWriter(
                RecordingWriter(record, scenario_toml=scenario.to_toml()), threaded=False
            )

    # ------------------------------------------------------------------------------------ callbacks

    def _record(
        self, key: str, payload: bytes, publish_time_ns: int | None = None, wake: bool = False
    ) -> None:
        if self._rec is not None:
            self._rec.put(key, payload, time.time_ns(), publish_time_ns, wake=wake)

    def _wake(self) -> None:
        """Wake the main loop from its wait on commands (a sample that never leaves this process)."""
        with contextlib.suppress(zenoh.ZError):  # the session is closing: nobody waits any more
            self.session.put(self._wake_key, b"", allowed_destination=zenoh.Locality.SESSION_LOCAL)

    def _watchdog(self, stop: threading.Event) -> None:
        """Wake the main loop once its deadline has passed (it blocks in a recv that has no timeout)."""
        fired_for: float | None = None
        while not stop.wait(WATCHDOG_S):
            deadline = self.intake.deadline
            if deadline is not None and deadline != fired_for and time.monotonic() >= deadline:
                fired_for = deadline
                self._wake()

    def _on_liveliness(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        try:
            _, kind, drone_id = keys.parse(key)
        except ValueError:
            return
        up = sample.kind == zenoh.SampleKind.PUT
        self._record(key, msgpack.packb({"alive": up}), sample_publish_time_ns(sample), wake=True)
        intake = self.intake
        with intake.cond:
            if kind == "drone/alive" and drone_id in intake.latest:
                if up:
                    intake.alive.add(drone_id)
                    intake.unresponsive.discard(drone_id)
                else:
                    intake.alive.discard(drone_id)
                log.info("agent %d %s", drone_id, "is alive" if up else "is gone")
            elif kind == "recorder/alive":
                self._recorder_alive = up
                log.info("recorder %s", "is alive" if up else "is gone")
            intake.membership_changed = True
            intake.cond.notify_all()
        if intake.deadline is not None:
            self._wake()

    def _on_ctl(self, sample: zenoh.Sample) -> None:
        """An operator's stop / estop (only the operator role may put it, the router sees to that)."""
        key = str(sample.key_expr)
        payload = sample.payload.to_bytes()
        self._record(key, payload, sample_publish_time_ns(sample))
        try:
            cmd = messages.decode_ctl(payload)
        except DecodeError as exc:
            self.rejects.reject(key, exc)
            return
        if isinstance(self.plant, HardwarePlant):
            self.plant.request(cmd, "operator (world/ctl)")

    def _publish_hardware(self, kind: str, payload: bytes) -> None:
        """Put a hardware-mode message on ``world/<kind>`` (events, poses, vehicles) and record it."""
        pub = self._hw_pubs.get(kind)
        if pub is not None:
            pub.put(payload)
        self._record(_HARDWARE_KEYS[kind](self.run), payload)

    def _on_config_query(self, query: zenoh.Query) -> None:
        query.reply(keys.config(self.run), self._config_payload)

    def _on_initial_query(self, query: zenoh.Query) -> None:
        initial = self._initial_state  # set once, before tick 0's state is published; None: not started
        if initial is not None:
            query.reply(keys.world_initial(self.run), initial)

    # ------------------------------------------------------------------------------------ the run

    def serve(self) -> int:
        """Declare everything, wait for the agents, run every tick; return an exit code."""
        s = self.session
        run = self.run
        stop_watchdog = threading.Event()
        watchdog = threading.Thread(
            target=self._watchdog, args=(stop_watchdog,), name="world-watchdog", daemon=True
        )
        with (
            s.declare_queryable(keys.config(run), self._on_config_query),
            s.declare_queryable(keys.world_initial(run), self._on_initial_query),
            s.declare_subscriber(keys.cmd_all(run), zenoh.handlers.FifoChannel(CMD_QUEUE)) as cmd_sub,
            s.liveliness().declare_subscriber(keys.drone_alive_all(run), self._on_liveliness, history=True),
            s.liveliness().declare_subscriber(keys.recorder_alive(run), self._on_liveliness, history=True),
            contextlib.ExitStack() as hardware,
        ):
            self.intake.rx = cmd_sub.handler  # recv on the handler, not the subscriber (pyo3 borrows)
            if self.plant.hardware:
                hardware.enter_context(s.declare_subscriber(keys.world_ctl(run), self._on_ctl))
                self._hw_pubs = {
                    kind: transport.block_publisher(s, key(run)) for kind, key in _HARDWARE_KEYS.items()
                }
            config_pub = transport.block_publisher(s, keys.config(run))
            state_pub = transport.block_publisher(s, keys.world_state(run))
            det_keys = {i: keys.detections(run, i) for i in self.ids}  # built once (5 us each)
            det_pubs = {i: (det_keys[i], transport.block_publisher(s, det_keys[i])) for i in self.ids}
            token = s.liveliness().declare_token(keys.world_alive(run))
            self._record(keys.world_alive(run), msgpack.packb({"alive": True}), wake=True)
            watchdog.start()
            emit_status("listening", run=run, drones=list(self.ids), ticks=self.scenario.ticks)
            reason = None
            try:
                self.model.prepare()  # a simulated plant's set-up (crazyflow: seconds) while the agents start
                if isinstance(self.plant, HardwarePlant):
                    try:
                        self.plant.start()
                    except HardwareError as exc:
                        log.error("hardware: %s", exc)
                        emit_status("failed", reason=f"hardware: {exc}", missing=[])
                        return EXIT_STARTUP
                if not self._wait_for_start():
                    return EXIT_STARTUP
                config_pub.put(self._config_payload)
                self._record(keys.config(run), self._config_payload, wake=True)
                emit_status("started", run=run)
                self._run_ticks(state_pub, det_pubs)
                reason = "flight over" if self.plant.hardware else "duration"
                return EXIT_OK
            except SystemExit:
                reason = "interrupted"
                raise
            finally:
                self.plant.close()  # a flight: whoever is still in the air lands
                # The recording is finished before the end is announced: whoever waits for "done" (or for
                # the token to go) may read it at once.
                self._close_recording()
                if reason is not None:
                    emit_status("done", reason=reason, **self._summary())
                stop_watchdog.set()
                # Let the last samples reach everyone before announcing the end, then keep routing
                # until agents and recorder have left (bounded): closing the router at once could
                # cut data still in flight to a recorder.
                time.sleep(LINGER_S)
                token.undeclare()
                self._wait_for_clients_to_leave(LEAVE_TIMEOUT_S)
                det = [pub for _, pub in det_pubs.values()]
                for pub in (config_pub, state_pub, *det, *self._hw_pubs.values()):
                    pub.undeclare()

    def _close_recording(self) -> None:
        if self._rec is None or self._rec.closed:
            return
        try:
            self._rec.close(written_by="world")
            log.info("recorded %d messages to %s", self._rec.writer.total, self._rec.writer.path)
        except RecordingError as exc:
            log.error("could not finish the recording: %s", exc)

    def _wait_for_clients_to_leave(self, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        cond = self.intake.cond
        with cond:
            while (self.intake.alive or self._recorder_alive) and (left := deadline - time.monotonic()) > 0:
                cond.wait(timeout=left)

    def _summary(self) -> dict:
        st = self.stats
        if isinstance(self.plant, HardwarePlant):
            return {
                "ticks": st.ticks,
                "rejected": self.rejects.total,
                "events": self.plant.events,
                "phase": self.plant.supervisor.phase,
                "phases": self.plant.supervisor.reached,
                "states": {str(k): v for k, v in self.plant.supervisor.states.items()},
                "vehicles": self.plant.vehicle_summary(),
            }
        return {
            "ticks": st.ticks,
            "rejected": self.rejects.total,
            "hover_ticks": {str(k): v for k, v in st.hover_ticks.items()},
            "stall_hover_ticks": {str(k): v for k, v in st.stall_hover_ticks.items()},
            "agent_hover_ticks": {str(k): v for k, v in st.agent_hover_ticks.items()},
            "stalled_ticks": st.stalled_ticks,
            "late_ticks": {str(k): v for k, v in st.late_ticks.items()},
            "agent_timeouts": {str(k): v for k, v in st.agent_timeouts.items()},
        }

    def _wait_for_start(self) -> bool:
        deadline = time.monotonic() + self.start_timeout
        last_report = 0.0
        cond = self.intake.cond
        with cond:
            while True:
                missing = [i for i in self.ids if i not in self.intake.alive]
                need_recorder = self.wait_recorder and not self._recorder_alive
                if not missing and not need_recorder:
                    return True
                now = time.monotonic()
                if now >= deadline:
                    who = []
                    if missing:
                        who.append("agents of drones " + ", ".join(map(str, missing)))
                    if need_recorder:
                        who.append("the recorder")
                    log.error(
                        "gave up after %.0f s waiting for %s (run %s)",
                        self.start_timeout,
                        " and ".join(who),
                        self.run,
                    )
                    emit_status("failed", reason="start timeout", missing=missing, recorder=not need_recorder)
                    return False
                if now - last_report > 5.0:
                    last_report = now
                    log.info(
                        "waiting for %d agent(s)%s",
                        len(missing),
                        " and the recorder" if need_recorder else "",
                    )
                cond.wait(timeout=min(0.5, deadline - now))

    def _publish_detections(self, tick: int, t: float, det_pubs: dict) -> dict[int, list]:
        seen, sensed = tick_detections(self.model, self.sensor, tick, t)  # seen: the truth, for the edges
        for i, (key, pub) in det_pubs.items():
            payload = messages.encode_detections(sensed[i])
            pub.put(payload)
            self._record(key, payload)
        if self._rec is not None:
            with stop_signals_deferred():  # a Ctrl-C mid-write would lose the sample being written
                self._rec.write_pending()  # on this thread, while the agents compute: no GIL contention
        return seen

    def _publish_state(
        self, tick: int, t: float, seen: dict, state_pub, hover: list[int], wait_us: float, plant: dict
    ) -> None:
        extra = {"hover": hover, "rejected": self.rejects.total, "wait_us": wait_us}
        if self.intake.stalled:
            extra["stalled"] = True  # only then: every other state stays as it was
        extra.update(plant)  # a flight's phase and decisions; nothing from the simulator
        state = WorldState(
            tick,
            t,
            tuple(self.model.pose_rows()),
            tuple(WorldModel.edges(seen)),
            extra,
        )
        payload = messages.encode_world_state(state)
        if tick == 0:
            self._initial_state = payload
        state_pub.put(payload)
        self._record(self._state_key, payload)

    def _progress(self, tick: int, t: float, wall0: float, last: list[float]) -> None:
        now = time.monotonic()
        if now - last[0] >= self.progress_every:
            last[0] = now
            emit_status("tick", tick=tick, t=t, wall=now - wall0)

    def _run_ticks(self, state_pub, det_pubs) -> None:
        """Every tick: the plant's poses, detections out, commands in (as the clock mode says), the
        plant's decision, state out, the plant acts (the simulator integrates)."""
        intake, plant = self.intake, self.plant
        collect = intake.collect_lockstep if self.scenario.mode == "lockstep" else intake.collect_realtime
        dt = self.scenario.dt
        wall0 = time.monotonic()
        last = [0.0]
        tick = 0
        while not plant.finished(tick):
            t = tick * dt
            intake.current_tick = tick
            intake.tick_sent.append(time.monotonic())
            sent = time.perf_counter()
            plant.refresh(tick, t)
            seen = self._publish_detections(tick, t, det_pubs)
            intake.stalled = False
            commands = collect(tick, wall0)
            wait_us = (time.perf_counter() - sent) * 1e6 if self.scenario.mode == "lockstep" else 0.0
            hover = [i for i in self.ids if i not in commands]
            by_cause = self.stats.stall_hover_ticks if intake.stalled else self.stats.agent_hover_ticks
            for i in hover:
                self.stats.hover_ticks[i] += 1
                by_cause[i] += 1
            self.stats.stalled_ticks += intake.stalled
            extra = plant.decide(tick, t, commands, intake.latest)
            self._publish_state(tick, t, seen, state_pub, hover, wait_us, extra)
            plant.apply(commands)
            self.stats.ticks = tick + 1
            self._progress(tick, t, wall0, last)
            tick += 1
