"""Commands known to arrive: each COMMAND_LONG kept until its COMMAND_ACK comes, re-sent as MAVSDK does
(``mavlink_command_sender.cpp``: a 0.5 s timeout, 3 retries, then it gives up), with ``confirmation``
incremented on each re-send as the MAVLink command protocol asks (MAVSDK leaves it at 0; PX4 does not
de-duplicate on it, so a re-sent land or disarm is simply handled again).

Pure bookkeeping (the caller sends, passes the clock and holds the lock): :meth:`CommandTracker.start`
registers a command, :meth:`due` lists the re-sends whose time has come (and gives up on the ones out of
tries), :meth:`on_ack` settles one. The land and force-disarm of each drone are reported as
:class:`~swarm_runtime.hardware.base.CommandAck` (:meth:`acks`): what ``swarm stop`` / ``swarm estop``
answer with.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

from ..base import CommandAck
from .link import mavlink

log = logging.getLogger("swarm.hardware.mavlink")

__all__ = ["ACK_RETRIES", "ACK_TIMEOUT", "CommandTracker"]

#: s to wait for a COMMAND_ACK before re-sending (MAVSDK's default timeout).
ACK_TIMEOUT = 0.5
#: Re-sends after the first (MAVSDK's); then the command counts as unanswered.
ACK_RETRIES = 3


def result_name(result: int) -> str:
    """``MAV_RESULT_*`` by name."""
    enum = mavlink.enums["MAV_RESULT"]
    return enum[result].name if result in enum else str(result)


@dataclass
class _Pending:
    name: str  # "land", "estop", or the command id as text
    params: tuple[float, ...]
    tries: int
    next_due: float
    first_sent: float


class CommandTracker:
    """The commands in flight to each drone and the newest answer to each (a drone's land and estop are
    also kept as :class:`CommandAck`)."""

    def __init__(self, timeout: float = ACK_TIMEOUT, retries: int = ACK_RETRIES) -> None:
        self.timeout = timeout
        self.retries = retries
        self._pending: dict[tuple[int, int], _Pending] = {}
        self._results: dict[tuple[int, int], tuple[int, float]] = {}  # (drone, command) -> (result, when)
        self._acks: dict[int, CommandAck] = {}

    def start(self, drone: int, command: int, params: tuple[float, ...], now: float, name: str = "") -> bool:
        """Register a command about to be sent for the first time; False if the same one is already in
        flight (it keeps its own re-sends: sending it anew would restart its count)."""
        key = (drone, command)
        if key in self._pending:
            return False
        self._results.pop(key, None)
        self._pending[key] = _Pending(name or str(command), params, 1, now + self.timeout, now)
        if name in ("land", "estop"):
            self._acks[drone] = CommandAck(drone, name, "pending", 1)
        return True

    def cancel(self, drone: int, command: int) -> None:
        """Stop re-sending a command (an estop overtakes a landing)."""
        self._pending.pop((drone, command), None)

    def pending(self, drone: int, command: int) -> bool:
        return (drone, command) in self._pending

    def result(self, drone: int, command: int) -> int | None:
        """The newest ``MAV_RESULT`` of a command to drone ``drone`` (None: none yet)."""
        got = self._results.get((drone, command))
        return got[0] if got is not None else None

    def clear(self, drone: int, command: int) -> None:
        self._results.pop((drone, command), None)

    def due(
        self, now: float, drones: set[int] | None = None
    ) -> list[tuple[int, int, tuple[float, ...], int]]:
        """The re-sends due now (to ``drones``, default all), as ``(drone, command, params,
        confirmation)``; the commands out of tries are settled as unanswered."""
        out = []
        for key, p in list(self._pending.items()):
            drone, command = key
            if now < p.next_due or (drones is not None and drone not in drones):
                continue
            if p.tries > self.retries:
                del self._pending[key]
                waited = now - p.first_sent
                detail = f"no COMMAND_ACK after {p.tries} sends over {waited:.1f} s"
                log.warning("drone %d never acknowledged %s: %s", drone, p.name, detail)
                if p.name in ("land", "estop"):
                    self._acks[drone] = CommandAck(drone, p.name, "unanswered", p.tries, detail, now)
                continue
            out.append((drone, command, p.params, min(p.tries, 255)))
            p.tries += 1
            p.next_due = now + self.timeout
            if p.name in ("land", "estop"):
                self._acks[drone] = CommandAck(drone, p.name, "pending", p.tries)
        return out

    def on_ack(self, drone: int, command: int, result: int, now: float) -> None:
        """A COMMAND_ACK from drone ``drone``."""
        self._results[(drone, command)] = (result, now)
        if result == mavlink.MAV_RESULT_IN_PROGRESS:
            return
        p = self._pending.pop((drone, command), None)
        if result != mavlink.MAV_RESULT_ACCEPTED:
            log.warning("drone %d: command %d result %s", drone, command, result_name(result))
        if p is not None and p.name in ("land", "estop"):
            ok = result == mavlink.MAV_RESULT_ACCEPTED
            self._acks[drone] = CommandAck(
                drone,
                p.name,
                "accepted" if ok else "refused",
                p.tries,
                "" if ok else result_name(result),
                now,
            )

    def acks(self) -> dict[int, CommandAck]:
        return dict(self._acks)
