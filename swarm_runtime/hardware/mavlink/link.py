"""One MAVLink connection, with every send counted below pymavlink.

pymavlink's UDP connection (``mavutil.mavudp``) sets its socket non-blocking and its ``write()`` catches
``socket.error`` and returns: a send that fails (``EAGAIN``, ``ENOBUFS``...) is invisible to the caller
(an ``except OSError`` around ``..._send()`` never fires; /work notes, hardware.md). So the connection's
socket is wrapped (:class:`CountingPort`): each ``sendto`` / ``send`` / ``write`` records its outcome
(``"ok"``, a short write, or the errno's name) before pymavlink swallows it, and :meth:`Link.send` says
what became of one message. A UDP server endpoint (``udpin``) that has heard nobody yet sends nothing:
``"no peer yet"``.
"""

from __future__ import annotations

import contextlib
import errno
import os
import threading
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

os.environ.setdefault("MAVLINK20", "1")  # ODOMETRY (id 331) is MAVLink 2 only

from pymavlink import mavutil  # noqa: E402

if mavutil.mavlink.WIRE_PROTOCOL_VERSION != "2.0":
    # pymavlink was imported before MAVLINK20 was set (by a module that did not ask for MAVLink 2): its
    # dialect is MAVLink 1, which has no ODOMETRY and no COMMAND_ACK target fields. Connections opened from
    # now on take the dialect current at their opening: make it MAVLink 2.
    mavutil.set_dialect(mavutil.current_dialect)

from ..base import HardwareError, SendStats  # noqa: E402
from ..conversions import NedOrigin  # noqa: E402

mavlink = mavutil.mavlink

__all__ = ["CountingPort", "Link", "SendCounter", "VehicleLink", "open_link"]

#: The outcome of a message no socket call was made for (a ``udpin`` endpoint nobody has written to).
NO_PEER = "no peer yet"


@dataclass(frozen=True)
class VehicleLink:
    """One vehicle: the drone it is, its system id, the endpoint that reaches it, its NED origin."""

    drone: int
    system_id: int
    endpoint: str
    origin: NedOrigin = NedOrigin()


def _reason(exc: OSError) -> str:
    if exc.errno is not None and exc.errno in errno.errorcode:
        return errno.errorcode[exc.errno]
    return type(exc).__name__


class CountingPort:
    """A socket (or serial port) proxy that records the outcome of the newest send call; everything else
    passes through to the real one."""

    def __init__(self, port: Any) -> None:
        self._port = port
        self.outcome: str | None = None

    def _record(self, call: Callable[..., Any], buf: Any, *args: Any) -> Any:
        try:
            n = call(buf, *args)
        except OSError as exc:
            self.outcome = _reason(exc)
            raise
        length = len(buf)
        self.outcome = "ok" if n is None or n == length else f"short write ({n} of {length} bytes)"
        return n

    def sendto(self, buf: Any, *args: Any) -> Any:
        return self._record(self._port.sendto, buf, *args)

    def send(self, buf: Any, *args: Any) -> Any:
        return self._record(self._port.send, buf, *args)

    def write(self, buf: Any, *args: Any) -> Any:
        return self._record(self._port.write, buf, *args)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._port, name)


class Link:
    """An open connection to one endpoint (one or more vehicles behind it), its send lock, and the
    outcome of every send.

    Parameters
    ----------
    conn : pymavlink connection
    endpoint : str
    """

    def __init__(self, conn: Any, endpoint: str) -> None:
        self.conn = conn
        self.endpoint = endpoint
        self.lock = threading.Lock()
        port = getattr(conn, "port", None)
        self.port: CountingPort | None = None
        if port is not None and any(hasattr(port, m) for m in ("sendto", "send", "write")):
            self.port = CountingPort(port)
            conn.port = self.port

    def send(self, fn: str, *args: Any) -> str:
        """Call ``conn.mav.<fn>(*args)`` under the send lock; return ``"ok"`` or why it did not leave."""
        with self.lock:
            if self.port is not None:
                self.port.outcome = None
            try:
                getattr(self.conn.mav, fn)(*args)
            except OSError as exc:  # a connection whose write raises (serial)
                return _reason(exc)
            except (ValueError, AttributeError) as exc:  # closed underneath us
                return f"link closed ({type(exc).__name__})"
            if self.port is None:
                return "ok"
            return self.port.outcome or NO_PEER

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self.conn.close()


def open_link(endpoint: str, source_system: int) -> Link:
    """Open ``endpoint`` as a ground station (component MISSIONPLANNER, as MAVSDK and QGC are).

    Raises
    ------
    HardwareError
        It cannot be opened.
    """
    try:
        conn = mavutil.mavlink_connection(
            endpoint, source_system=source_system, source_component=mavlink.MAV_COMP_ID_MISSIONPLANNER
        )
    except (OSError, ValueError) as exc:
        raise HardwareError(f"mavlink: cannot open {endpoint}: {exc}") from None
    return Link(conn, endpoint)


class SendCounter:
    """What actually left for one vehicle: setpoints sent whole, failed sends by why, the largest gap
    between two good ones (not thread-safe: the owner locks)."""

    def __init__(self) -> None:
        self.sent = 0
        self.failed = 0
        self.consecutive = 0
        self.max_gap = 0.0
        self.last: float | None = None
        self.failures: Counter[str] = Counter()

    def record(self, outcome: str, now: float) -> None:
        if outcome == "ok":
            if self.last is not None:
                self.max_gap = max(self.max_gap, now - self.last)
            self.sent, self.consecutive, self.last = self.sent + 1, 0, now
        else:
            self.failed += 1
            self.consecutive += 1
            self.failures[outcome] += 1

    def snapshot(self, drone: int) -> SendStats:
        return SendStats(drone, self.sent, self.failed, self.consecutive, self.max_gap, self.last,
                         dict(self.failures))  # fmt: skip
