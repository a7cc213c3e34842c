"""The world's command intake: each cmd sample decoded, checked and applied to its drone's latest command,
the ``FifoChannel`` drained, and a tick's commands collected as the clock mode says.

``lockstep`` waits for tick k's command of every live, responsive agent (bounded by ``agent_timeout``);
``realtime`` sleeps to the end of the tick's period, drains what came, and holds each drone's latest command
(zero-order hold), replaced by hover once the detections it answers are older than ``stale_after``.
Commands are taken on the main thread from a ``FifoChannel``: the tick loop itself blocks in Zenoh's channel;
a wait is bounded by a session-local wake-up sample on the same channel (put by the server's watchdog at
the deadline, and by its liveliness callback when an agent comes or goes).

Agents' membership (who is alive, who missed a lockstep deadline) is shared with the server's liveliness
callback under :attr:`CommandIntake.cond`.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

import zenoh

from swarm_runtime.bag.recorder import sample_publish_time_ns
from swarm_runtime.errors import DecodeError
from swarm_runtime.process import RejectLog
from swarm_runtime.scenario import Scenario
from swarm_runtime.wire import keys, messages

from .hover import world_stalled
from .model import HOVER, Command3

log = logging.getLogger("world")

#: Depth of the command channel; the main loop drains it every tick (a full one would block Zenoh).
CMD_QUEUE = 1 << 14


@dataclass
class LatestCommand:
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


class CommandIntake:
    """The commands of one run, as they come in.

    Parameters
    ----------
    scenario : Scenario
        The resolved scenario (clock mode, dt, stale_after, agent_timeout, speed limits).
    ids : iterable of int
        The drone ids.
    wake_key : str
        The session-local wake-up key (ignored as a command).
    stats : RunStats
        The world's counters (late ticks, agent timeouts).
    rejects : RejectLog
        Where refused samples are counted and logged.
    record : callable
        ``record(key, payload, publish_time_ns)``: the world's recording of every sample received.
    check_limits : bool
        Refuse a command over ``cbf.v_max`` / ``cbf.omega_max`` here (the simulator). A hardware flight
        passes it on: its supervisor refuses it, with an event.
    """

    def __init__(
        self,
        scenario: Scenario,
        ids: Iterable[int],
        wake_key: str,
        stats: RunStats,
        rejects: RejectLog,
        record: Callable[[str, bytes, int | None], None],
        *,
        check_limits: bool = True,
    ) -> None:
        self.scenario = scenario
        self.ids = tuple(ids)
        self.wake_key = wake_key
        self.stats = stats
        self.rejects = rejects
        self._record = record
        self.check_limits = check_limits
        self.latest = {i: LatestCommand() for i in self.ids}  # main thread only
        # cmd key -> drone id, filled as each drone's key first parses (keys.parse: 8 us a sample)
        self._cmd_keys: dict[str, int] = {}
        # Guards what the liveliness callback shares with the main loop (alive, unresponsive, ...).
        self.cond = threading.Condition()
        self.alive: set[int] = set()
        # Drones whose agent missed a lockstep deadline: not waited for until they answer again.
        self.unresponsive: set[int] = set()
        self.membership_changed = False
        # The agents' QP keeps |v| <= v_max up to its tolerance; allow that, nothing more.
        self._speed_limit = scenario.cbf.v_max * (1.0 + 1e-6) + 1e-9
        self._omega_limit = scenario.cbf.omega_max * (1.0 + 1e-6) + 1e-9
        self.current_tick = 0
        # time.monotonic() at which each tick's detections went out (index = tick).
        self.tick_sent: list[float] = []
        # The main loop's deadline while it blocks on commands (None: not waiting); read by the watchdog.
        self.deadline: float | None = None
        self.rx: zenoh.handlers.Handler | None = None
        # This tick, realtime: the world itself was late by more than stale_after (reset by the loop).
        self.stalled = False

    def handle(self, sample: zenoh.Sample) -> int | None:
        """Record, check and apply one command sample (main thread); return the drone it updated."""
        key = str(sample.key_expr)
        if key == self.wake_key:
            return None
        payload = sample.payload.to_bytes()
        self._record(key, payload, sample_publish_time_ns(sample))
        try:
            drone_id = self._cmd_keys.get(key)
            if drone_id is None:
                _, kind, drone_id = keys.parse(key)
                if kind != "cmd" or drone_id not in self.latest:
                    raise DecodeError("cmd", f"no drone {drone_id} in this run")
                self._cmd_keys[key] = drone_id  # only this run's drones' cmd keys: at most N entries
            cmd = messages.decode_cmd(payload)
        except (DecodeError, ValueError) as exc:
            self.rejects.reject(key, exc)
            return None
        vx, vy, omega = cmd.u
        if self.check_limits and (math.hypot(vx, vy) > self._speed_limit or abs(omega) > self._omega_limit):
            # A drone cannot fly faster than its limits, and the CBF's worst case assumes none does:
            # a command beyond them (a compromised or broken agent) is not applied.
            self.rejects.reject(key, f"u = {cmd.u} exceeds the speed limits v_max / omega_max")
            return None
        if cmd.tick > self.current_tick:
            self.rejects.reject(key, f"tick {cmd.tick} is ahead of the world's tick {self.current_tick}")
            return None
        latest = self.latest[drone_id]
        if cmd.tick < latest.tick:
            return None  # an old answer overtaken by a newer one
        now = time.monotonic()
        issued = self.tick_sent[cmd.tick] if cmd.tick < len(self.tick_sent) else now
        latest.tick, latest.u, latest.received, latest.issued = cmd.tick, cmd.u, now, issued
        if drone_id in self.unresponsive:
            with self.cond:
                self.unresponsive.discard(drone_id)
        return drone_id

    def drain(self) -> None:
        """Handle every command already queued, without waiting."""
        rx = self.rx
        assert rx is not None
        while (sample := rx.try_recv()) is not None:
            self.handle(sample)

    def pending(self, tick: int) -> list[int]:
        """Live, responsive agents whose command for ``tick`` has not arrived (call with the lock held)."""
        return [
            i
            for i in self.ids
            if i in self.alive and i not in self.unresponsive and self.latest[i].tick < tick
        ]

    def collect_lockstep(self, tick: int, _wall0: float) -> dict[int, Command3]:
        """Wait for tick ``tick``'s command of every live, responsive agent (bounded by agent_timeout)."""
        timeout = self.scenario.world.agent_timeout
        deadline = time.monotonic() + timeout
        rx = self.rx
        assert rx is not None
        with self.cond:
            pending = set(self.pending(tick))
            self.membership_changed = False
        while pending:
            if time.monotonic() >= deadline:
                break
            self.deadline = deadline
            try:
                sample = rx.recv()  # Zenoh's channel, GIL released; a wake-up bounds it
            finally:
                self.deadline = None
            drone = self.handle(sample)
            if drone is not None:
                pending.discard(drone)
            if self.membership_changed or drone is None:
                with self.cond:
                    pending = set(self.pending(tick))
                    self.membership_changed = False
        with self.cond:
            for i in self.pending(tick):
                log.warning("agent %d silent for %.1f s at tick %d: its drone hovers", i, timeout, tick)
                self.unresponsive.add(i)
                self.stats.agent_timeouts[i] += 1
        return {i: self.latest[i].u for i in self.ids if self.latest[i].tick == tick}

    def collect_realtime(self, tick: int, wall0: float) -> dict[int, Command3]:
        """Sleep to the end of the tick's period (no busy wait), take the commands that came, then each
        drone's latest command unless the detections it answers are older than stale_after (then hover)."""
        stale_after = self.scenario.world.stale_after
        time.sleep(max(0.0, wall0 + (tick + 1) * self.scenario.dt - time.monotonic()))
        self.drain()
        now = time.monotonic()
        self.stalled = world_stalled(now, self.tick_sent, tick, self.scenario.dt, stale_after)
        commands: dict[int, Command3] = {}
        for i in self.ids:
            latest = self.latest[i]
            if latest.tick < tick:
                self.stats.late_ticks[i] += 1
            if latest.issued >= 0 and now - latest.issued <= stale_after:
                commands[i] = latest.u
        return commands
