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
"""

from __future__ import annotations

import contextlib
import logging
import math
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import msgpack
import zenoh

from swarm_runtime.bag.recorder import sample_publish_time_ns
from swarm_runtime.bag.recording import QueuedWriter, RecordingWriter
from swarm_runtime.errors import DecodeError, RecordingError
from swarm_runtime.process import RejectLog, emit_status
from swarm_runtime.scenario import Scenario
from swarm_runtime.wire import keys, messages, transport
from swarm_runtime.wire.messages import WorldState

from .hover import world_stalled
from .model import HOVER, Command3, WorldModel
from .sensor import SensorModel, tick_detections

log = logging.getLogger("world")

#: Pause between the last tick and withdrawing the world's token, s.
LINGER_S = 0.2
#: Bound on the wait for agents and recorder to leave after the token is withdrawn, s.
LEAVE_TIMEOUT_S = 5.0
#: How often the watchdog looks at the main loop's deadline, s (the slack of agent_timeout).
WATCHDOG_S = 0.05
#: Depth of the command channel; the main loop drains it every tick (a full one would block Zenoh).
CMD_QUEUE = 1 << 14

#: Exit codes.
EXIT_OK, EXIT_USAGE, EXIT_STARTUP, EXIT_ERROR = 0, 2, 3, 1


@dataclass
class _Latest:
    """The latest good command of one drone."""

    tick: int = -1
    u: Command3 = HOVER
    received: float = -1.0  # time.monotonic() at receipt
    # time.monotonic() when the world published the detections this command answers: the command is
    # as old as the information it was computed from (realtime staleness is measured from here).
    issued: float = -1.0


@dataclass
class RunStats:
    """What the world counts over a run (reported in the final status line and in world/state)."""

    ticks: int = 0
    rejected: int = 0
    hover_ticks: dict[int, int] = field(default_factory=dict)
    # realtime hovers by cause (world_server.hover): the world itself late by > stale_after, or the agent
    stall_hover_ticks: dict[int, int] = field(default_factory=dict)
    agent_hover_ticks: dict[int, int] = field(default_factory=dict)
    stalled_ticks: int = 0
    late_ticks: dict[int, int] = field(default_factory=dict)
    agent_timeouts: dict[int, int] = field(default_factory=dict)
    wait_us: list[float] = field(default_factory=list)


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
    ) -> None:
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
        # Guards what the liveliness callback shares with the main loop (_alive, _unresponsive, ...).
        self._cond = threading.Condition()
        self._latest = {i: _Latest() for i in self.ids}  # main thread only
        self._alive: set[int] = set()
        self._recorder_alive = False
        # Drones whose agent missed a lockstep deadline: not waited for until they answer again.
        self._unresponsive: set[int] = set()
        self._config_payload = messages.encode_config(scenario.to_map())
        # The agents' QP keeps |v| <= v_max up to its tolerance; allow that, nothing more.
        self._speed_limit = scenario.cbf.v_max * (1.0 + 1e-6) + 1e-9
        self._omega_limit = scenario.cbf.omega_max * (1.0 + 1e-6) + 1e-9
        self._current_tick = 0
        # time.monotonic() at which each tick's detections went out (index = tick).
        self._tick_sent: list[float] = []
        self._wake_key = keys.world_wake(run)
        self._membership_changed = False
        # The main loop's deadline while it blocks on commands (None: not waiting); read by the watchdog.
        self._deadline: float | None = None
        self._cmd_rx: zenoh.handlers.Handler | None = None
        self._initial_state: bytes | None = None  # tick 0's world/state, served to late joiners
        self._stalled = False  # this tick, realtime: the world itself was late by more than stale_after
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

    def _handle_cmd(self, sample: zenoh.Sample) -> int | None:
        """Record, check and apply one command sample (main thread); return the drone it updated."""
        key = str(sample.key_expr)
        if key == self._wake_key:
            return None
        payload = sample.payload.to_bytes()
        self._record(key, payload, sample_publish_time_ns(sample))
        try:
            _, kind, drone_id = keys.parse(key)
            if kind != "cmd" or drone_id not in self._latest:
                raise DecodeError("cmd", f"no drone {drone_id} in this run")
            cmd = messages.decode_cmd(payload)
        except (DecodeError, ValueError) as exc:
            self.rejects.reject(key, exc)
            return None
        vx, vy, omega = cmd.u
        if math.hypot(vx, vy) > self._speed_limit or abs(omega) > self._omega_limit:
            # A drone cannot fly faster than its limits, and the CBF's worst case assumes none does:
            # a command beyond them (a compromised or broken agent) is not applied.
            self.rejects.reject(key, f"u = {cmd.u} exceeds the speed limits v_max / omega_max")
            return None
        if cmd.tick > self._current_tick:
            self.rejects.reject(key, f"tick {cmd.tick} is ahead of the world's tick {self._current_tick}")
            return None
        latest = self._latest[drone_id]
        if cmd.tick < latest.tick:
            return None  # an old answer overtaken by a newer one
        now = time.monotonic()
        issued = self._tick_sent[cmd.tick] if cmd.tick < len(self._tick_sent) else now
        latest.tick, latest.u, latest.received, latest.issued = cmd.tick, cmd.u, now, issued
        if drone_id in self._unresponsive:
            with self._cond:
                self._unresponsive.discard(drone_id)
        return drone_id

    def _drain_cmds(self) -> None:
        """Handle every command already queued, without waiting."""
        rx = self._cmd_rx
        assert rx is not None
        while (sample := rx.try_recv()) is not None:
            self._handle_cmd(sample)

    def _wake(self) -> None:
        """Wake the main loop from its wait on commands (a sample that never leaves this process)."""
        with contextlib.suppress(zenoh.ZError):  # the session is closing: nobody waits any more
            self.session.put(self._wake_key, b"", allowed_destination=zenoh.Locality.SESSION_LOCAL)

    def _watchdog(self, stop: threading.Event) -> None:
        """Wake the main loop once its deadline has passed (it blocks in a recv that has no timeout)."""
        fired_for: float | None = None
        while not stop.wait(WATCHDOG_S):
            deadline = self._deadline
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
        with self._cond:
            if kind == "drone/alive" and drone_id in self._latest:
                if up:
                    self._alive.add(drone_id)
                    self._unresponsive.discard(drone_id)
                else:
                    self._alive.discard(drone_id)
                log.info("agent %d %s", drone_id, "is alive" if up else "is gone")
            elif kind == "recorder/alive":
                self._recorder_alive = up
                log.info("recorder %s", "is alive" if up else "is gone")
            self._membership_changed = True
            self._cond.notify_all()
        if self._deadline is not None:
            self._wake()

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
        ):
            self._cmd_rx = cmd_sub.handler  # recv on the handler, not the subscriber (pyo3 borrows)
            config_pub = transport.block_publisher(s, keys.config(run))
            state_pub = transport.block_publisher(s, keys.world_state(run))
            det_pubs = {i: transport.block_publisher(s, keys.detections(run, i)) for i in self.ids}
            token = s.liveliness().declare_token(keys.world_alive(run))
            self._record(keys.world_alive(run), msgpack.packb({"alive": True}), wake=True)
            watchdog.start()
            emit_status("listening", run=run, drones=list(self.ids), ticks=self.scenario.ticks)
            reason = None
            try:
                if not self._wait_for_start():
                    return EXIT_STARTUP
                config_pub.put(self._config_payload)
                self._record(keys.config(run), self._config_payload, wake=True)
                emit_status("started", run=run)
                self._run_ticks(state_pub, det_pubs)
                reason = "duration"
                return EXIT_OK
            except SystemExit:
                reason = "interrupted"
                raise
            finally:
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
                for pub in (config_pub, state_pub, *det_pubs.values()):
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
        with self._cond:
            while (self._alive or self._recorder_alive) and (left := deadline - time.monotonic()) > 0:
                self._cond.wait(timeout=left)

    def _summary(self) -> dict:
        st = self.stats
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
        with self._cond:
            while True:
                missing = [i for i in self.ids if i not in self._alive]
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
                self._cond.wait(timeout=min(0.5, deadline - now))

    def _publish_detections(self, tick: int, t: float, det_pubs: dict) -> dict[int, list]:
        seen, sensed = tick_detections(self.model, self.sensor, tick, t)  # seen: the truth, for the edges
        run = self.run
        for i in self.ids:
            payload = messages.encode_detections(sensed[i])
            det_pubs[i].put(payload)
            self._record(keys.detections(run, i), payload)
        if self._rec is not None:
            self._rec.write_pending()  # on this thread, while the agents compute: no GIL contention
        return seen

    def _publish_state(
        self, tick: int, t: float, seen: dict, state_pub, hover: list[int], wait_us: float
    ) -> None:
        extra = {"hover": hover, "rejected": self.rejects.total, "wait_us": wait_us}
        if self._stalled:
            extra["stalled"] = True  # only then: every other state stays as it was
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
        self._record(keys.world_state(self.run), payload)

    def _progress(self, tick: int, t: float, wall0: float, last: list[float]) -> None:
        now = time.monotonic()
        if now - last[0] >= self.progress_every:
            last[0] = now
            emit_status("tick", tick=tick, t=t, wall=now - wall0)

    def _pending(self, tick: int) -> list[int]:
        """Live, responsive agents whose command for ``tick`` has not arrived (call with the lock held)."""
        return [
            i
            for i in self.ids
            if i in self._alive and i not in self._unresponsive and self._latest[i].tick < tick
        ]

    def _run_ticks(self, state_pub, det_pubs) -> None:
        """Every tick: detections out, commands in (as the clock mode says), state out, integrate."""
        collect = self._collect_lockstep if self.scenario.mode == "lockstep" else self._collect_realtime
        dt = self.scenario.dt
        wall0 = time.monotonic()
        last = [0.0]
        for tick in range(self.scenario.ticks):
            t = tick * dt
            self._current_tick = tick
            self._tick_sent.append(time.monotonic())
            sent = time.perf_counter()
            seen = self._publish_detections(tick, t, det_pubs)
            self._stalled = False
            commands = collect(tick, wall0)
            wait_us = (time.perf_counter() - sent) * 1e6 if self.scenario.mode == "lockstep" else 0.0
            hover = [i for i in self.ids if i not in commands]
            by_cause = self.stats.stall_hover_ticks if self._stalled else self.stats.agent_hover_ticks
            for i in hover:
                self.stats.hover_ticks[i] += 1
                by_cause[i] += 1
            self.stats.stalled_ticks += self._stalled
            self._publish_state(tick, t, seen, state_pub, hover, wait_us)
            self.model.step(commands)
            self.stats.ticks = tick + 1
            self._progress(tick, t, wall0, last)

    def _collect_lockstep(self, tick: int, _wall0: float) -> dict[int, Command3]:
        """Wait for tick ``tick``'s command of every live, responsive agent (bounded by agent_timeout)."""
        timeout = self.scenario.world.agent_timeout
        deadline = time.monotonic() + timeout
        rx = self._cmd_rx
        assert rx is not None
        with self._cond:
            pending = set(self._pending(tick))
            self._membership_changed = False
        while pending:
            if time.monotonic() >= deadline:
                break
            self._deadline = deadline
            try:
                sample = rx.recv()  # Zenoh's channel, GIL released; a wake-up bounds it
            finally:
                self._deadline = None
            drone = self._handle_cmd(sample)
            if drone is not None:
                pending.discard(drone)
            if self._membership_changed or drone is None:
                with self._cond:
                    pending = set(self._pending(tick))
                    self._membership_changed = False
        with self._cond:
            for i in self._pending(tick):
                log.warning("agent %d silent for %.1f s at tick %d: its drone hovers", i, timeout, tick)
                self._unresponsive.add(i)
                self.stats.agent_timeouts[i] += 1
        return {i: self._latest[i].u for i in self.ids if self._latest[i].tick == tick}

    def _collect_realtime(self, tick: int, wall0: float) -> dict[int, Command3]:
        """Sleep to the end of the tick's period (no busy wait), take the commands that came, then each
        drone's latest command unless the detections it answers are older than stale_after (then hover)."""
        stale_after = self.scenario.world.stale_after
        time.sleep(max(0.0, wall0 + (tick + 1) * self.scenario.dt - time.monotonic()))
        self._drain_cmds()
        now = time.monotonic()
        self._stalled = world_stalled(now, self._tick_sent, tick, self.scenario.dt, stale_after)
        commands: dict[int, Command3] = {}
        for i in self.ids:
            latest = self._latest[i]
            if latest.tick < tick:
                self.stats.late_ticks[i] += 1
            if latest.issued >= 0 and now - latest.issued <= stale_after:
                commands[i] = latest.u
        return commands
