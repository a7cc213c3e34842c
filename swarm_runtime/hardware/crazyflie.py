"""Crazyflies as a command sink, through ``cflib`` (Bitcraze, GPL-3: an optional extra,
``pip install 'swarm-runtime[crazyflie]'``). This is the only module that imports cflib, and only when a
sink is started.

Per drone, a link (``SyncCrazyflie(uri, cf=...)``, after ``cflib.crtp.init_drivers()``):

- velocity: ``commander.send_hover_setpoint(vx, vy, yawrate, z)``: body-frame vx, vy (m/s), yaw rate in
  deg/s counter-clockwise (the sign read from cflib and the firmware:
  :func:`~swarm_runtime.hardware.conversions.body_to_crazyflie_hover`) and the absolute takeoff height;
- takeoff: ``supervisor.send_arming_request(True)``, then ``high_level_commander.takeoff(altitude,
  duration)``; while it climbs, :meth:`CrazyflieSink.hover` sends nothing (a streamed setpoint would
  override the high-level commander), then hover setpoints hold the height;
- land: ``commander.send_notify_setpoint_stop()`` (hands control back to the high-level commander), then
  ``high_level_commander.land(0, t)``; later setpoints to that drone are dropped;
- estop: ``supervisor.send_emergency_stop()`` (motors off now; the drone must be restarted);
- with a mocap source: each fresh mocap pose goes to the drone's estimator
  (``extpos.send_extpose(x, y, z, qx, qy, qz, qw)`` in the room frame, or ``send_extpos`` without an
  orientation), and at start the Kalman estimator is selected (``stabilizer.estimator = 2``); it is reset
  (``kalman.resetEstimation``) just before takeoff, once poses flow.

When setpoints stop (the world died, or the radio link is lost), the firmware's commander watchdog
(``supervisor.c``: ``COMMANDER_WDT_TIMEOUT_STABILIZE`` 500 ms, ``COMMANDER_WDT_TIMEOUT_SHUTDOWN``
2000 ms) takes over: after 0.5 s without a setpoint it levels out (zero roll and pitch, yaw rate 0,
height held: it drifts with the air), after 2 s it cuts the motors and locks (restart needed). The
high-level commander never times out, so a drone that was handed back to it (landing) finishes its
landing on its own. There is no host-side fallback: the supervisor lands a drone before either happens,
and the watchdog is what is left if the world itself dies.

Link state: a link is up while it is open, not reported lost, and a packet has arrived within
``link_timeout`` (the radio driver polls the drone continuously, so packets flow even when nothing is
sent).

Tests pass ``cf_factory``, a callable returning a fake of cflib's ``Crazyflie`` object; the drivers are
then not initialised and no radio is touched.
"""

from __future__ import annotations

import logging
import math
import pathlib
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from typing import TYPE_CHECKING, Any

from .base import HardwareError, PoseSample
from .conversions import body_to_crazyflie_hover

if TYPE_CHECKING:
    from .config import HardwareConfig

log = logging.getLogger("swarm.hardware.crazyflie")

__all__ = ["KALMAN_ESTIMATOR", "LAND_SPEED", "CrazyflieSink"]

KALMAN_ESTIMATOR = "2"  # stabilizer.estimator: 1 complementary, 2 Kalman (the one that fuses extpos)
LAND_SPEED = 0.3  # m/s of the high-level landing
_CACHE = pathlib.Path.home() / ".cache" / "swarm-runtime" / "cflib"


class _Link:
    def __init__(self, drone: int, uri: str) -> None:
        self.drone = drone
        self.uri = uri
        self.scf: Any = None
        self.cf: Any = None
        self.last_packet = -math.inf
        self.lost = False
        self.landing = False
        self.takeoff_until = -math.inf
        self.altitude: float | None = None
        self.height = math.nan
        self.last_forwarded = -math.inf


class CrazyflieSink:
    """A :class:`~swarm_runtime.hardware.base.CommandSink` for Crazyflies.

    Parameters
    ----------
    links : mapping of int to str
        Drone id -> link URI (``radio://0/80/2M/E7E7E7E7E7``...).
    extpos : bool
        Forward mocap poses to each drone's estimator.
    link_timeout : float
        s without a packet from a drone after which its link counts as down.
    cf_factory : callable, optional
        Returns a new ``Crazyflie``-like object for a link; default cflib's ``Crazyflie`` with a TOC
        cache. Given one, ``cflib.crtp.init_drivers`` is not called.
    """

    name = "crazyflie"

    def __init__(
        self,
        links: Mapping[int, str],
        *,
        extpos: bool = True,
        link_timeout: float = 0.5,
        cf_factory: Callable[[], Any] | None = None,
    ) -> None:
        self._links = {drone: _Link(drone, uri) for drone, uri in links.items()}
        self.extpos = extpos
        self.link_timeout = link_timeout
        self._factory = cf_factory
        self._lock = threading.Lock()
        self._started = False

    @classmethod
    def from_config(cls, hw: HardwareConfig) -> CrazyflieSink:
        """The sink of a hardware file."""
        return cls(
            {d.id: d.uri for d in hw.drones if d.uri is not None},
            extpos=hw.sink.extpos,
            link_timeout=hw.supervisor.link_timeout,
        )

    # -------------------------------------------------------------------------------------- lifecycle

    def start(self) -> None:
        """Open every link (blocking until each is connected); raise :class:`HardwareError` naming the
        first that fails (the links already open are closed again)."""
        if self._started:
            return
        try:
            import cflib.crtp
            from cflib.crazyflie import Crazyflie
            from cflib.crazyflie.syncCrazyflie import SyncCrazyflie
        except ImportError as exc:
            raise HardwareError(
                f"crazyflie: cflib is not installed ({exc}); pip install 'swarm-runtime[crazyflie]'"
            ) from None

        factory = self._factory
        if factory is None:
            cflib.crtp.init_drivers()
            _CACHE.mkdir(parents=True, exist_ok=True)

            def factory() -> Any:
                return Crazyflie(rw_cache=str(_CACHE))

        for link in self._links.values():
            cf = factory()
            scf = SyncCrazyflie(link.uri, cf=cf)
            try:
                scf.open_link()
            except Exception as exc:  # cflib raises a bare Exception with the driver's message
                self.close()
                raise HardwareError(f"crazyflie: drone {link.drone}: cannot open {link.uri}: {exc}") from None
            link.scf, link.cf = scf, cf
            link.last_packet = time.monotonic()
            cf.packet_received.add_callback(self._on_packet(link))
            cf.connection_lost.add_callback(self._on_lost(link))
            cf.disconnected.add_callback(self._on_lost(link))
            if self.extpos:
                cf.param.set_value("stabilizer.estimator", KALMAN_ESTIMATOR)
        self._started = True

    def close(self) -> None:
        """Close every link (idempotent). Does not land anyone."""
        for link in self._links.values():
            if link.scf is not None:
                try:
                    link.scf.close_link()
                except Exception as exc:
                    log.warning("drone %d: closing %s: %s", link.drone, link.uri, exc)
                link.scf = None
        self._started = False

    def _on_packet(self, link: _Link) -> Callable[..., None]:
        def callback(*_: Any) -> None:
            link.last_packet = time.monotonic()

        return callback

    def _on_lost(self, link: _Link) -> Callable[..., None]:
        def callback(*args: Any) -> None:
            link.lost = True
            log.warning("drone %d: link %s lost %s", link.drone, link.uri, args[1:] if len(args) > 1 else "")

        return callback

    # ------------------------------------------------------------------------------------ command sink

    def _cf(self, drone: int) -> tuple[_Link, Any]:
        link = self._links[drone]
        if link.cf is None:
            raise HardwareError(f"crazyflie: drone {drone}'s link is not open")
        return link, link.cf

    def links_up(self) -> dict[int, bool]:
        now = time.monotonic()
        return {
            d: link.cf is not None and not link.lost and now - link.last_packet < self.link_timeout
            for d, link in self._links.items()
        }

    def forward_poses(self, poses: Mapping[int, PoseSample]) -> None:
        """Each fresh mocap pose to its drone's estimator (a sample already sent is not sent again: an
        ageing pose must not look new to the Kalman filter)."""
        for drone, pose in poses.items():
            link = self._links.get(drone)
            if link is None or link.cf is None:
                continue
            if math.isfinite(pose.z):
                link.height = pose.z
            if not self.extpos or pose.source != "mocap" or pose.stamp <= link.last_forwarded:
                continue
            link.last_forwarded = pose.stamp
            if pose.orientation is not None:
                w, qx, qy, qz = pose.orientation
                link.cf.extpos.send_extpose(pose.x, pose.y, pose.z, qx, qy, qz, w)
            else:
                link.cf.extpos.send_extpos(pose.x, pose.y, pose.z)

    def arm_and_takeoff(self, drones: Iterable[int], altitude: float, duration: float) -> None:
        """Reset the estimator (with extpos), arm, and start a high-level takeoff to ``altitude`` m over
        ``duration`` s; returns at once (blocks 0.2 s for the estimator reset). A drone landed or stopped
        meanwhile (the caller may run this on a thread of its own) is not armed."""
        drones = list(drones)
        for d in drones:
            self._cf(d)[0].landing = False
        if self.extpos:
            for d in drones:
                self._cf(d)[1].param.set_value("kalman.resetEstimation", "1")
            time.sleep(0.1)
            for d in drones:
                self._cf(d)[1].param.set_value("kalman.resetEstimation", "0")
            time.sleep(0.1)
        now = time.monotonic()
        for d in drones:
            link, cf = self._cf(d)
            if link.landing:  # landed or stopped while the estimator settled: it stays down
                log.warning("drone %d was landed or stopped during its takeoff: not armed", d)
                continue
            link.altitude = altitude
            link.takeoff_until = now + duration
            cf.supervisor.send_arming_request(True)
            cf.high_level_commander.takeoff(altitude, duration)

    def send_velocity(self, drone: int, vx: float, vy: float, omega: float) -> None:
        """One hover setpoint (body vx, vy in m/s, yaw rate in deg/s CCW, the takeoff height)."""
        link, cf = self._cf(drone)
        if link.landing or link.altitude is None:
            return
        hvx, hvy, yawrate = body_to_crazyflie_hover(vx, vy, omega)
        cf.commander.send_hover_setpoint(hvx, hvy, yawrate, link.altitude)

    def hover(self, drone: int) -> None:
        """A zero hover setpoint at the takeoff height; nothing while the high-level takeoff climbs."""
        link, _ = self._cf(drone)
        if time.monotonic() < link.takeoff_until:
            return
        self.send_velocity(drone, 0.0, 0.0, 0.0)

    def land(self, drone: int) -> None:
        """Hand back to the high-level commander and land in place (at :data:`LAND_SPEED`)."""
        link, cf = self._cf(drone)
        link.landing = True
        height = link.height if math.isfinite(link.height) else (link.altitude or 1.0)
        cf.commander.send_notify_setpoint_stop()
        cf.high_level_commander.land(0.0, max(height / LAND_SPEED, 1.0))

    def estop(self, drone: int) -> None:
        """Motors off now (``supervisor.send_emergency_stop``)."""
        link, cf = self._cf(drone)
        link.landing = True
        cf.supervisor.send_emergency_stop()
