"""Motion capture as a pose source, through ``motioncapture`` (libmotioncapture: vicon, optitrack,
qualisys, vrpn, mock), or the fake vehicles' own stream of their true poses (``system = "fake"``,
:mod:`~swarm_runtime.hardware.fake_mocap`, for rehearsals on loopback).

One daemon thread blocks in ``waitForNextFrame`` (which releases the GIL) and, for each mapped rigid body
in the frame, turns its position and quaternion into a room pose through the hardware file's
mocap-to-room transform (:func:`~swarm_runtime.hardware.conversions.mocap_to_room`); the sample keeps the
full room-frame orientation for a Crazyflie's external pose. An occluded or untracked body is missing
from the frame: its drone keeps its last sample, which ages (``stamp`` is when it was received; the
supervisor decides when it is stale). libmotioncapture exposes no timestamps or latency to Python.
Each frame's fresh samples also go to :attr:`MocapSource.on_frame` when set (the world sets the MAVLink
sink's ``forward_poses`` there when it forwards mocap, so that poses leave at the mocap rate).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any

from .base import HardwareError, PoseSample
from .conversions import RoomTransform, mocap_rotation_to_room, mocap_to_room

if TYPE_CHECKING:
    from .config_types import HardwareConfig

log = logging.getLogger("swarm.hardware.mocap")

__all__ = ["MocapSource"]


class MocapSource:
    """A :class:`~swarm_runtime.hardware.base.PoseSource` reading a motion-capture system.

    Parameters
    ----------
    bodies : mapping of int to str
        Drone id -> rigid body name.
    system : str
        The motioncapture backend (``"optitrack"``, ``"mock"``...).
    options : mapping of str to str
        Its options (``{"hostname": ...}``).
    transform : RoomTransform, optional
        Where the mocap frame sits in the room (default: the room's own frame).
    connect : callable, optional
        ``connect(system, options)`` returning an object with ``waitForNextFrame()`` and
        ``rigidBodies``; ``motioncapture.connect`` by default (tests may pass a fake).
    """

    name = "mocap"

    def __init__(
        self,
        bodies: Mapping[int, str],
        system: str,
        options: Mapping[str, str] | None = None,
        transform: RoomTransform | None = None,
        *,
        connect: Callable[[str, dict[str, str]], Any] | None = None,
    ) -> None:
        self.bodies = dict(bodies)
        self.system = system
        self.options = dict(options or {})
        self.transform = transform or RoomTransform()
        self._connect = connect
        self._drone_of = {body: drone for drone, body in self.bodies.items()}
        self._samples: dict[int, PoseSample] = {}
        self._seen: dict[str, float] = {}  # every body name seen -> when last
        self._frames = 0
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._mc: Any = None
        self._error: str | None = None
        #: Called from the reader thread with each frame's fresh samples (e.g. the MAVLink sink's
        #: ``forward_poses``, which is safe from any thread), so that they leave at the mocap rate.
        self.on_frame: Callable[[dict[int, PoseSample]], None] | None = None

    @classmethod
    def from_config(cls, hw: HardwareConfig) -> MocapSource:
        """The source of a hardware file."""
        assert hw.source.system is not None  # the validator saw to it
        connect = None
        if hw.source.system == "fake":  # the fake vehicles' stream of their true poses
            from .fake_mocap import connect
        return cls(
            {d.id: d.body for d in hw.drones if d.body is not None},
            hw.source.system,
            hw.source.options_map,
            hw.mocap_to_room,
            connect=connect,
        )

    def start(self) -> None:
        """Connect to the mocap system and start reading (idempotent)."""
        if self._thread is not None:
            return
        connect = self._connect
        if connect is None:
            try:
                import motioncapture
            except ImportError as exc:
                raise HardwareError(f"mocap: the motioncapture package is not importable: {exc}") from None
            connect = motioncapture.connect
        try:
            self._mc = connect(self.system, dict(self.options))
        except Exception as exc:  # the binding raises RuntimeError (and others) for a bad host
            raise HardwareError(f"mocap: cannot connect to {self.system} {self.options}: {exc}") from None
        self._thread = threading.Thread(target=self._read, name=f"mocap-{self.system}", daemon=True)
        self._thread.start()

    def latest(self) -> dict[int, PoseSample]:
        with self._lock:
            return dict(self._samples)

    def bodies_seen(self) -> dict[str, float]:
        """Every rigid body name seen so far (mapped or not) -> s since it was last in a frame."""
        now = time.monotonic()
        with self._lock:
            return {name: now - t for name, t in self._seen.items()}

    @property
    def frames(self) -> int:
        """Frames read so far."""
        with self._lock:
            return self._frames

    @property
    def error(self) -> str | None:
        """Why the reader stopped, if it failed."""
        return self._error

    def close(self) -> None:
        """Stop reading (idempotent); the thread ends after the frame it waits for."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            if self._thread.is_alive():
                log.warning("mocap reader still waiting for a frame; left to die with the process")
            else:
                closer = getattr(self._mc, "close", None)  # the fake stream's socket
                if callable(closer):
                    closer()
            self._thread = None
        self._mc = None

    def _read(self) -> None:
        mc = self._mc
        while not self._stop.is_set():
            try:
                mc.waitForNextFrame()
                bodies = dict(mc.rigidBodies)
            except Exception as exc:
                self._error = str(exc)
                log.error("mocap reader stopped: %s", exc)
                return
            now = time.monotonic()
            samples = {}
            for name, body in bodies.items():
                drone = self._drone_of.get(name)
                if drone is None:
                    continue
                p, r = body.position, body.rotation
                position = (float(p[0]), float(p[1]), float(p[2]))
                rotation = (float(r.w), float(r.x), float(r.y), float(r.z))
                if not all(math.isfinite(v) for v in (*position, *rotation)) or not any(rotation):
                    continue  # a lost body some systems report as NaN / zero quaternion
                x, y, theta, z = mocap_to_room(self.transform, position, rotation)
                orientation = mocap_rotation_to_room(self.transform, rotation)
                norm = math.sqrt(sum(c * c for c in orientation))
                orientation = tuple(c / norm for c in orientation)
                samples[drone] = PoseSample(drone, x, y, theta, z, now, "mocap", orientation)  # type: ignore[arg-type]
            with self._lock:
                self._frames += 1
                for name in bodies:
                    self._seen[name] = now
                self._samples.update(samples)
            on_frame = self.on_frame
            if on_frame is not None and samples:
                try:
                    on_frame(samples)
                except Exception as exc:  # noqa: BLE001 - a failed forward must not stop the reader
                    log.error("mocap: forwarding a frame: %s", exc)
