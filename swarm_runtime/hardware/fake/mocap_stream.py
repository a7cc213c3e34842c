"""The fake vehicles as a motion-capture system: each vehicle's TRUE pose, at a mocap rate, over UDP.

With a hardware file whose source is ``kind = "mocap"``, ``system = "fake"`` (``px4-mocap-fake``), the fakes'
process runs one :class:`MocapStreamer`: every ``1 / rate`` s one datagram
(:func:`~swarm_runtime.hardware.fake_mocap.encode_frame`) with each vehicle's true position and heading in
the room frame (z up), under its drone's rigid-body name, to ``127.0.0.1:PORT``, where the world's
:class:`~swarm_runtime.hardware.mocap.MocapSource` reads it. The truth, not the estimate: a vehicle whose
estimate drifts is seen where it really is, as a real mocap sees it. Sends that fail (nobody listening yet)
are counted, not raised.
"""

from __future__ import annotations

import math
import socket
import threading
import time
from collections.abc import Mapping, Sequence

from swarm_runtime.hardware.fake_mocap import encode_frame

from .protocol import FakeVehicle

__all__ = ["DEFAULT_RATE", "MocapStreamer"]

#: Hz of the fake mocap stream (a lab's OptiTrack / Vicon runs at 100-240 Hz).
DEFAULT_RATE = 100.0


class MocapStreamer:
    """Streams ``vehicles``' true poses as the rigid bodies ``bodies[drone]`` to ``host:port``.

    Parameters
    ----------
    vehicles : sequence of FakeVehicle
        The vehicles (read under each one's lock).
    bodies : mapping of int to str
        Drone id -> rigid body name (a drone without one is not streamed).
    port : int
        The world's mocap port.
    rate : float
        Frames per second.
    """

    def __init__(
        self,
        vehicles: Sequence[FakeVehicle],
        bodies: Mapping[int, str],
        port: int,
        *,
        host: str = "127.0.0.1",
        rate: float = DEFAULT_RATE,
    ) -> None:
        if not rate > 0:
            raise ValueError(f"rate must be > 0, got {rate}")
        self.vehicles = [v for v in vehicles if v.drone in bodies]
        self.bodies = dict(bodies)
        self.address = (host, port)
        self.rate = rate
        self.frames = 0
        self.send_errors = 0
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def frame(self) -> dict[str, tuple[float, ...]]:
        """Each vehicle's true pose now: body -> (x, y, z, qw, qx, qy, qz), room frame, z up."""
        out = {}
        for v in self.vehicles:
            x, y, theta, z = v.true_pose()
            out[self.bodies[v.drone]] = (x, y, z + 0.0, math.cos(theta / 2), 0.0, 0.0, math.sin(theta / 2))
        return out

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="fake-mocap", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        self._sock.close()

    def status(self) -> dict[str, object]:
        return {"to": f"{self.address[0]}:{self.address[1]}", "rate": self.rate, "frames": self.frames,
                "send_errors": self.send_errors}  # fmt: skip

    def _run(self) -> None:
        period = 1.0 / self.rate
        next_t = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            try:
                self._sock.sendto(encode_frame(now, self.frame()), self.address)
                self.frames += 1
            except OSError:
                self.send_errors += 1
            next_t += period
            delay = next_t - time.monotonic()
            if delay < -0.5:  # a stopped process: no burst to catch up
                next_t = time.monotonic()
            elif delay > 0:
                self._stop.wait(delay)
