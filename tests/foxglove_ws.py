"""A minimal Foxglove WebSocket protocol client for tests, on the ``websockets`` package.

It speaks what the Foxglove app speaks: it offers the subprotocols ``foxglove.sdk.v1`` and
``foxglove.websocket.v1``, reads ``serverInfo`` and ``advertise`` (JSON text frames), sends
``subscribe``, and splits binary message frames (opcode 0x01, u32 subscription id, u64 log time, both
little-endian, then the payload).
"""

from __future__ import annotations

import json
import socket
import struct
import time
from collections.abc import Callable
from typing import Any
from urllib.parse import urlparse

from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
MESSAGE_DATA = 0x01


class FoxgloveClient:
    """One connection to a Foxglove WebSocket server.

    Parameters
    ----------
    url : str
        ``ws://host:port``.
    rcvbuf : int, optional
        A small kernel receive buffer (bytes), to make a client that stops reading back-pressure the
        server quickly.
    max_queue : int, optional
        Frames ``websockets`` buffers before it stops reading the socket.
    """

    def __init__(
        self, url: str, *, rcvbuf: int | None = None, max_queue: int = 16, timeout: float = 10.0
    ) -> None:
        sock = None
        if rcvbuf is not None:
            u = urlparse(url)
            sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
            sock.settimeout(timeout)
            sock.connect((u.hostname, u.port))
        self.ws = connect(
            url,
            sock=sock,
            subprotocols=SUBPROTOCOLS,
            compression=None,
            max_size=None,
            max_queue=max_queue,
            open_timeout=timeout,
            close_timeout=2.0,
            proxy=None,
            legacy=True,  # a plain connection object, closed by close()
        )
        self.subprotocol = self.ws.subprotocol
        self.server_info: dict[str, Any] | None = None
        self.channels: dict[int, dict[str, Any]] = {}  # advertised now
        self.advertised: dict[int, dict[str, Any]] = {}  # ever advertised (the server unadvertises at exit)
        self.subscriptions: dict[int, dict[str, Any]] = {}
        self.frames: list[tuple[int, int, bytes]] = []
        self.closed = False

    def topic(self, name: str) -> dict[str, Any] | None:
        """The channel of topic ``name`` that was advertised last, if any."""
        return next((c for c in reversed(self.advertised.values()) if c["topic"] == name), None)

    def _handle(self, msg: str | bytes) -> None:
        if isinstance(msg, str):
            obj = json.loads(msg)
            op = obj.get("op")
            if op == "serverInfo":
                self.server_info = obj
            elif op == "advertise":
                for ch in obj["channels"]:
                    self.channels[int(ch["id"])] = self.advertised[int(ch["id"])] = ch
            elif op == "unadvertise":
                for cid in obj["channelIds"]:
                    self.channels.pop(int(cid), None)
        elif msg and msg[0] == MESSAGE_DATA:
            sub, log_time = struct.unpack_from("<IQ", msg, 1)
            self.frames.append((sub, log_time, bytes(msg[13:])))

    def pump(self, until: Callable[[], Any] | None, timeout: float) -> bool:
        """Read frames until ``until()`` is true (True), the server closes (``closed``) or ``timeout`` s."""
        deadline = time.monotonic() + timeout
        while not self.closed:
            if until is not None and until():
                return True
            left = deadline - time.monotonic()
            if left <= 0:
                return False
            try:
                self._handle(self.ws.recv(timeout=min(left, 0.5)))
            except TimeoutError:
                continue
            except ConnectionClosed:
                self.closed = True
        return bool(until is not None and until())

    def subscribe(self, topics: list[str]) -> dict[str, int]:
        """Subscribe to ``topics`` (advertised already); topic -> subscription id."""
        subs = []
        out = {}
        for topic in topics:
            ch = self.topic(topic)
            assert ch is not None, (
                f"{topic} is not advertised: {sorted(c['topic'] for c in self.channels.values())}"
            )
            sid = len(self.subscriptions) + 1
            self.subscriptions[sid] = ch
            subs.append({"id": sid, "channelId": ch["id"]})
            out[topic] = sid
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
        return out

    def messages(self, topic: str) -> list[tuple[int, bytes]]:
        """(log time, payload) of every frame received on ``topic``'s subscription, in order."""
        return [(t, p) for sid, t, p in self.frames if self.subscriptions[sid]["topic"] == topic]

    def close(self) -> None:
        self.ws.close()
