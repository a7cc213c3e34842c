"""The fake vehicle's UDP link: one socket, bound exclusively, answering every client that writes to it.

``udpin:H:P`` binds H:P *without* ``SO_REUSEADDR``. pymavlink's ``udpin:`` sets it, and on Linux a second
socket bound to the same address and port with it is accepted silently and, being the newest, receives
every unicast datagram sent there: the first process hears nothing more, while it still sends its
telemetry to the clients it already knows (measured here, kernel 6.18). So a second fake on the same
port is refused here with :class:`PortInUseError` (``swarm hardware fake`` exits 2).
"""

from __future__ import annotations

import errno
import socket
import time
from collections import Counter

from swarm_runtime.hardware.base import HardwareError

__all__ = ["CLIENT_TIMEOUT", "PortInUseError", "UdpLink", "Writer"]

#: s after its last datagram that a client still gets the telemetry (the newest one always does).
CLIENT_TIMEOUT = 5.0


class PortInUseError(HardwareError):
    """The fake's port is bound by another process (another fake on the same hardware file?)."""


class UdpLink:
    """A UDP socket for one fake: ``udpin:H:P`` (bound exclusively, answers its clients) or ``udpout:H:P``.

    Raises
    ------
    PortInUseError
        ``udpin`` on a port another socket holds.
    HardwareError
        Any other endpoint or socket error.
    """

    def __init__(self, endpoint: str) -> None:
        kind, _, rest = endpoint.partition(":")
        host, _, port = rest.rpartition(":")
        if kind not in ("udpin", "udpout") or not port.isdigit():
            raise HardwareError(f"a fake vehicle needs udpin:HOST:PORT or udpout:HOST:PORT, got {endpoint!r}")
        self.endpoint = endpoint
        self.server = kind == "udpin"
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.peer: tuple[str, int] | None = None
        try:
            if self.server:
                self.sock.bind((host, int(port)))  # no SO_REUSEADDR: one process per port
            else:
                self.peer = (socket.gethostbyname(host), int(port))
        except OSError as exc:
            self.sock.close()
            if exc.errno == errno.EADDRINUSE:
                raise PortInUseError(
                    f"{endpoint}: port {port} is already in use by another process (another "
                    "`swarm hardware fake` on the same hardware file?)"
                ) from None
            raise HardwareError(f"cannot open {endpoint}: {exc}") from None
        self.sock.setblocking(False)
        self.clients: dict[tuple[str, int], float] = {}
        self.sent = 0
        self.send_errors: Counter[str] = Counter()

    def recv(self) -> tuple[bytes, tuple[str, int]] | None:
        """One datagram and its sender, or None."""
        try:
            data, addr = self.sock.recvfrom(65536)
        except (BlockingIOError, InterruptedError):
            return None
        except ConnectionRefusedError:  # udpout: the peer's port is closed (an ICMP from our last send)
            return None
        if self.server:
            self.clients[addr] = time.monotonic()
        return data, addr

    def send(self, buf: bytes, to: tuple[str, int] | None = None) -> None:
        """Send to ``to``, else to every live client (udpin) or the peer (udpout); count failures."""
        if to is not None:
            targets = [to]
        elif self.server:
            now = time.monotonic()
            targets = [a for a, t in self.clients.items() if now - t < CLIENT_TIMEOUT]
            if (
                not targets and self.clients
            ):  # all quiet: keep talking to the newest (as PX4 keeps its remote)
                targets = [max(self.clients, key=self.clients.__getitem__)]
        else:
            targets = [self.peer] if self.peer is not None else []
        for addr in targets:
            try:
                self.sock.sendto(buf, addr)
                self.sent += 1
            except OSError as exc:  # nobody listening yet (udpout), a full buffer...: counted, not raised
                self.send_errors[errno.errorcode.get(exc.errno or 0, str(exc.errno))] += 1

    def close(self) -> None:
        """Close the socket (idempotent); the counters stay."""
        self.sock.close()


class Writer:
    """pymavlink's ``file`` for our MAVLink object: writes go through the link (to ``reply_to`` if set)."""

    def __init__(self, link: UdpLink) -> None:
        self.link = link
        self.reply_to: tuple[str, int] | None = None

    def write(self, buf: bytes) -> None:
        self.link.send(buf, self.reply_to)
