"""A stand-in motion-capture system for rehearsals: ``[source] system = "fake"`` (see ``px4-mocap-fake``).

The fake vehicles (``swarm hardware fake``) play the mocap system too: their process sends each vehicle's
TRUE pose (not its estimate) at a mocap rate as one UDP datagram per frame to ``127.0.0.1:PORT``, and
:func:`connect` here is what :class:`~swarm_runtime.hardware.mocap.MocapSource` uses instead of
``motioncapture.connect``: an object with motioncapture's ``waitForNextFrame()`` and ``rigidBodies``, so
that the rest of the mocap path (body mapping, mocap-to-room transform, staleness, forwarding) is the one a
lab uses. The world binds the port (it is the receiver, as a mocap client); the fakes only send.

A datagram is UTF-8 JSON: ``{"t": <sender's monotonic s>, "bodies": {NAME: [x, y, z, qw, qx, qy, qz]}}``,
position in m and orientation as a unit quaternion, z-up, in the mocap frame (the fakes send room
coordinates, so the file's ``[mocap_to_room]`` is the identity). A malformed datagram is logged and dropped.
"""

from __future__ import annotations

import json
import logging
import math
import socket
from collections.abc import Mapping
from dataclasses import dataclass

from .base import HardwareError

log = logging.getLogger("swarm.hardware.fake_mocap")

__all__ = ["FAKE_MOCAP_HOSTS", "FakeMocapConnection", "connect", "decode_frame", "encode_frame"]

#: The hosts a fake mocap stream may use: it never leaves the machine.
FAKE_MOCAP_HOSTS = ("127.0.0.1", "localhost")
#: s that ``waitForNextFrame`` waits before returning an empty frame (so that the reader can stop).
WAIT_S = 0.25


@dataclass(frozen=True)
class Rotation:
    """motioncapture's quaternion, by name."""

    w: float
    x: float
    y: float
    z: float


@dataclass(frozen=True)
class RigidBody:
    """motioncapture's rigid body: ``position`` (x, y, z) and ``rotation``."""

    name: str
    position: tuple[float, float, float]
    rotation: Rotation


def encode_frame(t: float, bodies: Mapping[str, tuple[float, ...]]) -> bytes:
    """One frame's datagram: ``bodies`` maps a name to ``(x, y, z, qw, qx, qy, qz)``."""
    return json.dumps({"t": t, "bodies": {k: [float(c) for c in v] for k, v in bodies.items()}}).encode()


def decode_frame(data: bytes) -> dict[str, RigidBody]:
    """The rigid bodies of one datagram.

    Raises
    ------
    ValueError
        Not a frame (not JSON, no ``bodies`` table, a body without 7 finite numbers).
    """
    frame = json.loads(data.decode("utf-8"))
    bodies = frame.get("bodies") if isinstance(frame, dict) else None
    if not isinstance(bodies, dict):
        raise ValueError("no 'bodies' table")
    out = {}
    for name, v in bodies.items():
        if not isinstance(v, list) or len(v) != 7 or not all(isinstance(c, (int, float)) for c in v):
            raise ValueError(f"body {name!r}: expected [x, y, z, qw, qx, qy, qz]")
        if not all(math.isfinite(c) for c in v):
            raise ValueError(f"body {name!r}: not finite")
        out[str(name)] = RigidBody(str(name), (v[0], v[1], v[2]), Rotation(v[3], v[4], v[5], v[6]))
    return out


class FakeMocapConnection:
    """motioncapture's connection, over the fakes' datagrams: binds ``host:port``.

    ``waitForNextFrame`` blocks until a datagram arrives (``rigidBodies`` is then its bodies) or for
    :data:`WAIT_S` (``rigidBodies`` is then empty: nothing was seen, every body keeps its last sample).
    """

    def __init__(self, host: str, port: int) -> None:
        self.host, self.port = host, port
        self.rigidBodies: dict[str, RigidBody] = {}
        self.datagrams = 0
        self.dropped = 0
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._sock.bind((host, port))
        except OSError as exc:
            self._sock.close()
            raise HardwareError(f"fake mocap: cannot bind {host}:{port}: {exc}") from None
        self._sock.settimeout(WAIT_S)

    def waitForNextFrame(self) -> None:  # noqa: N802 - motioncapture's name
        while True:
            try:
                data = self._sock.recv(65536)
            except TimeoutError:
                self.rigidBodies = {}
                return
            try:
                self.rigidBodies = decode_frame(data)
            except (ValueError, UnicodeDecodeError) as exc:
                self.dropped += 1
                log.warning("fake mocap: malformed datagram dropped: %s", exc)
                continue
            self.datagrams += 1
            return

    def close(self) -> None:
        self._sock.close()


def connect(system: str, options: Mapping[str, str]) -> FakeMocapConnection:
    """``motioncapture.connect`` for ``system = "fake"``: options ``port`` (required), ``host``."""
    if system != "fake":
        raise HardwareError(f"fake mocap: system must be 'fake', got {system!r}")
    host = options.get("host", "127.0.0.1")
    if host not in FAKE_MOCAP_HOSTS:
        raise HardwareError(f"fake mocap: loopback only, not {host!r}")
    try:
        port = int(options["port"])
    except (KeyError, ValueError):
        raise HardwareError(
            f"fake mocap: options.port must be a port number, got {options.get('port')!r}"
        ) from None
    return FakeMocapConnection(host, port)
