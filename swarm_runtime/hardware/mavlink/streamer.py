"""The setpoint stream: each vehicle's latest command sent at a fixed rate on a thread of its own,
independent of the world's tick jitter.

The world's tick (through the supervisor) only *updates* a drone's target (:meth:`SetpointStreamer.update`);
this thread sends every target at ``rate`` Hz, paced on monotonic deadlines (``Event.wait`` to the next
one, no busy wait; a round that falls behind by more than a period starts afresh instead of bursting). A
target the world has not updated for ``stall_timeout`` s is not sent: the world itself has stalled, and
the autopilot's own failsafe (PX4 ``COM_OF_LOSS_T``, ArduPilot ``GUID_TIMEOUT``) is left to take over
rather than the vehicle flying on a command nobody is computing any more.

What is sent each round is computed by the owner (``make(drone, now)`` -> a send callable or None: the
height hold needs the newest height at the moment of sending), so this module knows nothing of MAVLink.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable

log = logging.getLogger("swarm.hardware.mavlink")

__all__ = ["SetpointStreamer"]


class SetpointStreamer:
    """A fixed-rate sender of every drone's latest target.

    Parameters
    ----------
    drones : iterable of int
    make : callable
        ``make(drone, now)`` returns a zero-argument callable that sends the drone's setpoint now, or
        None when nothing is to be sent to it (landing, released, no target yet). Called with no lock
        held; it takes the owner's.
    rate : float
        Hz.
    stall_timeout : float
        s without an :meth:`update` after which a drone's stream stops (the world has stalled).
    """

    def __init__(
        self,
        drones,
        make: Callable[[int, float], Callable[[], None] | None],
        *,
        rate: float = 50.0,
        stall_timeout: float = 0.5,
    ) -> None:
        self.period = 1.0 / rate
        self.stall_timeout = stall_timeout
        self._make = make
        self._updated = dict.fromkeys(drones, -math.inf)
        self._stalled: set[int] = set()
        self._lock = threading.Lock()
        self.round_lock = threading.Lock()  # held for a whole round: a land waits for the round in flight
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.rounds = 0
        self.late_rounds = 0

    def update(self, drone: int, now: float | None = None) -> None:
        """The world has just set drone ``drone``'s target: keep streaming it."""
        with self._lock:
            self._updated[drone] = time.monotonic() if now is None else now

    def start(self) -> None:
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="mavlink-setpoints", daemon=True)
            self._thread.start()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None

    def _run(self) -> None:
        deadline = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            with self._lock:
                fresh = [d for d, t in self._updated.items() if now - t <= self.stall_timeout]
                stale = [
                    d for d, t in self._updated.items() if math.isfinite(t) and now - t > self.stall_timeout
                ]
            for d in stale:
                if d not in self._stalled:
                    self._stalled.add(d)
                    log.warning(
                        "drone %d: no command from the world for %.2f s (> %g s): setpoints stopped, the "
                        "autopilot's own failsafe takes over",
                        d,
                        now - self._updated[d],
                        self.stall_timeout,
                    )
            with self.round_lock:
                for d in fresh:
                    self._stalled.discard(d)
                    send = self._make(d, now)
                    if send is not None:
                        send()
            self.rounds += 1
            deadline += self.period
            delay = deadline - time.monotonic()
            if delay < -self.period:
                self.late_rounds += 1
                deadline = time.monotonic()  # fell behind (a stopped process): no burst to catch up
            elif delay > 0:
                self._stop.wait(delay)
