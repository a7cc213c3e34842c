"""Crazyflies as a command sink, through ``cflib`` (Bitcraze, GPL-3: an optional extra,
``pip install 'swarm-runtime[crazyflie]'``). This package is the only one that imports cflib (this module, and only when a
sink is started); :mod:`.status` (what a drone reports, decoded) and :mod:`.links` (many links opened
at once) are pure.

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
- release (the supervisor takes the drone for lost: it locked, crashed or tumbled): nothing more is sent
  to it but an emergency stop;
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

Links are opened all at once, one thread per link against one deadline (:mod:`.links`), so
that ten drones connect in the time of the slowest; one that fails names its drone, and the others are
closed again.

Link state: a link is up while it is open, not reported lost (cflib's ``connection_lost`` /
``disconnected``, which its radio driver fires on "Too many packets lost"), and a packet has arrived
within ``link_timeout`` (the radio driver polls the drone continuously, so packets flow even when
nothing is sent). cflib's link-quality callback is no sign of life: it is computed from every radio
exchange, answered or not.

What each drone reports (:meth:`CrazyflieSink.vehicle_status`): one log block per drone
(:data:`~.status.STATUS_VARIABLES`: ``supervisor.info``, ``pm.vbat``, ``pm.state`` at 10 Hz),
decoded by :mod:`.status` into a :class:`~swarm_runtime.hardware.base.VehicleStatus` (mode from the supervisor bits,
armed, landed from ``is_flying``, the tumbled / crashed / locked bits as failsafe text, the battery per
cell and its percentage on a LiPo curve). Once the block has reported, a drone
whose reports stop for ``link_timeout`` while packets still flow counts as link down too.

What left for it (:meth:`CrazyflieSink.send_stats`): every hover setpoint is counted sent, or failed
with its reason (the link closed or lost: cflib's ``send_packet`` then drops the packet without a word;
an exception from cflib). The largest gap is measured within a stretch of streamed setpoints (takeoff and
landing hand the drone to the high-level commander, which streams nothing and needs nothing).

What the link confirms of a land or an estop (:meth:`CrazyflieSink.acks`): see
:class:`~.status.AckWatch`.

Tests pass ``cf_factory``, a callable returning a fake of cflib's ``Crazyflie`` object; the drivers are
then not initialised and no radio is touched.
"""

from __future__ import annotations

import logging
import math
import pathlib
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterable, Mapping
from typing import TYPE_CHECKING, Any

from ..base import CommandAck, HardwareError, PoseSample, SendStats, VehicleStatus
from ..conversions import body_to_crazyflie_hover
from .links import open_in_parallel
from .status import STATUS_PERIOD_MS, STATUS_VARIABLES, AckWatch, CrazyflieStatus

if TYPE_CHECKING:
    from ..config import HardwareConfig

log = logging.getLogger("swarm.hardware.crazyflie")

__all__ = ["ACK_TIMEOUT", "KALMAN_ESTIMATOR", "LAND_SPEED", "OPEN_TIMEOUT", "CrazyflieSink"]

KALMAN_ESTIMATOR = "2"  # stabilizer.estimator: 1 complementary, 2 Kalman (the one that fuses extpos)
LAND_SPEED = 0.3  # m/s of the high-level landing
OPEN_TIMEOUT = 30.0  # s for every link to open (a TOC download over the radio takes seconds uncached)
ACK_TIMEOUT = 1.0  # s for the link to confirm a land or an estop (ten status reports)
_CACHE = pathlib.Path.home() / ".cache" / "swarm-runtime" / "cflib"


class _Link:
    def __init__(self, drone: int, uri: str) -> None:
        self.drone = drone
        self.uri = uri
        self.scf: Any = None
        self.cf: Any = None
        self.last_packet = -math.inf
        self.lost = False
        self.closing = False  # our own close: its disconnected callback is no loss
        self.landing = False
        self.released = False
        self.takeoff_until = -math.inf
        self.altitude: float | None = None
        self.height = math.nan
        self.last_forwarded = -math.inf
        self.status = CrazyflieStatus(drone)
        self.log_conf: Any = None
        self.ack: AckWatch | None = None
        # what left for it
        self.sent = 0
        self.failed = 0
        self.consecutive_failed = 0
        self.max_gap = 0.0
        self.last_sent: float | None = None
        self.stream_last: float | None = None  # the previous setpoint of the current stretch
        self.failures: Counter[str] = Counter()


class CrazyflieSink:
    """A :class:`~swarm_runtime.hardware.base.CommandSink` for Crazyflies.

    Parameters
    ----------
    links : mapping of int to str
        Drone id -> link URI (``radio://0/80/2M/E7E7E7E7E7``...).
    extpos : bool
        Forward mocap poses to each drone's estimator.
    link_timeout : float
        s without a packet (or, once its status block has reported, without a report) from a drone
        after which its link counts as down.
    open_timeout : float
        s for every link to open (they open in parallel).
    ack_timeout : float
        s for the link to confirm a land or an estop.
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
        open_timeout: float = OPEN_TIMEOUT,
        ack_timeout: float = ACK_TIMEOUT,
        cf_factory: Callable[[], Any] | None = None,
    ) -> None:
        self._links = {drone: _Link(drone, uri) for drone, uri in links.items()}
        self.extpos = extpos
        self.link_timeout = link_timeout
        self.open_timeout = open_timeout
        self.ack_timeout = ack_timeout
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
        """Open every link at once (blocking until each is connected, at most ``open_timeout`` s); raise
        :class:`HardwareError` naming every drone whose link failed (the links already open are closed
        again). Then start each drone's status log block."""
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

        # The Crazyflie objects are made here, in drone order (cheap); only the opening is parallel.
        made = {d: factory() for d in self._links}

        def open_one(drone: int, uri: str) -> tuple[Any, Any]:
            cf = made[drone]
            scf = SyncCrazyflie(uri, cf=cf)
            scf.open_link()  # cflib raises a bare Exception with the driver's message
            return scf, cf

        def close_one(drone: int, opened: tuple[Any, Any]) -> None:
            opened[0].close_link()

        def abandon(drone: int, uri: str) -> None:
            # SyncCrazyflie.open_link waits with no timeout for connected / connection_failed: firing
            # the latter ends its wait (it then closes its link and raises on its own thread).
            made[drone].connection_failed.call(uri, f"gave up after {self.open_timeout:g} s")

        uris = {d: link.uri for d, link in self._links.items()}
        opened = open_in_parallel(
            uris, open_one, close_one, timeout=self.open_timeout, abandon=abandon, what="crazyflie link"
        )
        now = time.monotonic()
        for drone, (scf, cf) in opened.items():
            link = self._links[drone]
            link.scf, link.cf = scf, cf
            link.last_packet = now
            cf.packet_received.add_callback(self._on_packet(link))
            cf.connection_lost.add_callback(self._on_lost(link))
            cf.disconnected.add_callback(self._on_lost(link))
            if self.extpos:
                cf.param.set_value("stabilizer.estimator", KALMAN_ESTIMATOR)
            self._start_status_log(link)
        self._started = True

    def _start_status_log(self, link: _Link) -> None:
        """The drone's status log block (whatever of :data:`STATUS_VARIABLES` its firmware has); a
        failure is logged and leaves the drone without a status (its link is still watched)."""
        from cflib.crazyflie.log import LogConfig

        cf = link.cf
        conf = LogConfig(name="swarm-status", period_in_ms=STATUS_PERIOD_MS)
        toc = getattr(cf.log, "toc", None)
        missing = []
        for name, fetch_as in STATUS_VARIABLES:
            if toc is not None and toc.get_element_by_complete_name(name) is None:
                missing.append(name)
            else:
                conf.add_variable(name, fetch_as)
        if missing:
            log.warning("drone %d: its firmware logs no %s: not watched", link.drone, ", ".join(missing))
        if not conf.variables:
            return
        try:
            cf.log.add_config(conf)
            conf.data_received_cb.add_callback(self._on_status(link))
            conf.error_cb.add_callback(self._on_status_error(link))
            conf.start()
        except (KeyError, AttributeError) as exc:  # cflib's errors for a block the TOC refuses
            log.error("drone %d: cannot start its status log block: %s", link.drone, exc)
            return
        link.log_conf = conf

    def close(self) -> None:
        """Close every link (idempotent). Does not land anyone."""
        for link in self._links.values():
            if link.log_conf is not None:
                try:
                    link.log_conf.delete()
                except Exception as exc:  # the link may be gone already: closing goes on
                    log.debug("drone %d: deleting its log block: %s", link.drone, exc)
                link.log_conf = None
            if link.scf is not None:
                link.closing = True
                try:
                    link.scf.close_link()
                except Exception as exc:
                    log.warning("drone %d: closing %s: %s", link.drone, link.uri, exc)
                link.scf = None
        self._started = False

    # cflib's callbacks (on its incoming-packet thread)

    def _on_packet(self, link: _Link) -> Callable[..., None]:
        def callback(*_: Any) -> None:
            link.last_packet = time.monotonic()

        return callback

    def _on_lost(self, link: _Link) -> Callable[..., None]:
        def callback(*args: Any) -> None:
            link.lost = True
            if not link.closing:
                log.warning(
                    "drone %d: link %s lost %s", link.drone, link.uri, args[1:] if len(args) > 1 else ""
                )

        return callback

    def _on_status(self, link: _Link) -> Callable[..., None]:
        def callback(timestamp: Any, data: Mapping[str, float], logconf: Any) -> None:
            now = time.monotonic()
            with self._lock:
                link.last_packet = now
                link.status.report(now, dict(data))
                if link.ack is not None:
                    link.ack.on_report(now, link.status.bits)

        return callback

    def _on_status_error(self, link: _Link) -> Callable[..., None]:
        def callback(logconf: Any, msg: str) -> None:
            log.error("drone %d: its status log block failed: %s", link.drone, msg)

        return callback

    # ------------------------------------------------------------------------------------ telemetry

    def _cf(self, drone: int) -> tuple[_Link, Any]:
        link = self._links[drone]
        if link.cf is None:
            raise HardwareError(f"crazyflie: drone {drone}'s link is not open")
        return link, link.cf

    def _link_up(self, link: _Link, now: float) -> bool:
        return link.cf is not None and not link.lost and now - link.last_packet < self.link_timeout

    def _link_ok(self, link: _Link, now: float) -> bool:
        """Up, and its status reports (once they flow) still coming."""
        if not self._link_up(link, now):
            return False
        return link.status.reports == 0 or now - link.status.stamp < self.link_timeout

    def links_up(self) -> dict[int, bool]:
        now = time.monotonic()
        return {d: self._link_ok(link, now) for d, link in self._links.items()}

    def vehicle_status(self) -> dict[int, VehicleStatus]:
        """Per drone with an open link: its newest status (:class:`~.status.CrazyflieStatus`)."""
        now = time.monotonic()
        out = {}
        with self._lock:
            for d, link in self._links.items():
                if link.cf is None:
                    continue
                out[d] = link.status.status(
                    link_ok=self._link_ok(link, now),
                    takeoff=now < link.takeoff_until,
                    landing=link.landing,
                )
        return out

    def send_stats(self) -> dict[int, SendStats]:
        """Per drone: the hover setpoints that left for it, those that failed and why, the largest gap."""
        with self._lock:
            return {
                d: SendStats(
                    d,
                    sent=link.sent,
                    failed=link.failed,
                    consecutive_failed=link.consecutive_failed,
                    max_gap=link.max_gap,
                    last_sent=link.last_sent,
                    failures=dict(link.failures),
                )
                for d, link in self._links.items()
            }

    def acks(self) -> dict[int, CommandAck]:
        """Per drone sent a land or an estop: what its link confirmed of the newest one
        (:class:`~.status.AckWatch`)."""
        now = time.monotonic()
        out = {}
        with self._lock:
            for d, link in self._links.items():
                if link.ack is not None:
                    link.ack.check(now, self._link_up(link, now))
                    out[d] = link.ack.ack()
        return out

    def _watch(self, link: _Link, command: str) -> None:
        """A land / estop was just sent: watch for its confirmation (a repeat of a pending one is a
        retry of it; an estop supersedes a land)."""
        now = time.monotonic()
        with self._lock:
            ack = link.ack
            if ack is not None and ack.command == command and ack.result == "pending":
                ack.resent()
            elif ack is None or ack.command != "estop" or command == "estop":
                link.ack = AckWatch(
                    link.drone, command, now, timeout=self.ack_timeout, settle=STATUS_PERIOD_MS / 1000.0
                )

    # ------------------------------------------------------------------------------------ command sink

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
            if link.landing or link.released:  # landed or stopped while the estimator settled: it stays down
                log.warning("drone %d was landed or stopped during its takeoff: not armed", d)
                continue
            link.altitude = altitude
            link.takeoff_until = now + duration
            link.stream_last = None
            cf.supervisor.send_arming_request(True)
            cf.high_level_commander.takeoff(altitude, duration)

    def send_velocity(self, drone: int, vx: float, vy: float, omega: float) -> None:
        """One hover setpoint (body vx, vy in m/s, yaw rate in deg/s CCW, the takeoff height), counted."""
        link, cf = self._cf(drone)
        if link.landing or link.released or link.altitude is None:
            return
        hvx, hvy, yawrate = body_to_crazyflie_hover(vx, vy, omega)
        now = time.monotonic()
        reason = None
        if link.lost:
            reason = "link lost"
        elif cf.link is None:  # closed by a link error: cflib's send_packet would drop it silently
            reason = "link closed"
        else:
            try:
                cf.commander.send_hover_setpoint(hvx, hvy, yawrate, link.altitude)
            except Exception as exc:  # whatever cflib or its driver raised: counted, never lost
                reason = type(exc).__name__
                log.debug("drone %d: hover setpoint failed: %s", drone, exc)
        with self._lock:
            if reason is not None:
                link.failed += 1
                link.consecutive_failed += 1
                link.failures[reason] += 1
                return
            link.sent += 1
            link.consecutive_failed = 0
            if link.stream_last is not None:
                link.max_gap = max(link.max_gap, now - link.stream_last)
            link.stream_last = link.last_sent = now

    def hover(self, drone: int) -> None:
        """A zero hover setpoint at the takeoff height; nothing while the high-level takeoff climbs."""
        link, _ = self._cf(drone)
        if time.monotonic() < link.takeoff_until:
            return
        self.send_velocity(drone, 0.0, 0.0, 0.0)

    def land(self, drone: int) -> None:
        """Hand back to the high-level commander and land in place (at :data:`LAND_SPEED`); a released
        drone is sent nothing."""
        link, cf = self._cf(drone)
        if link.released:
            return
        link.landing = True
        link.stream_last = None
        height = link.height if math.isfinite(link.height) else (link.altitude or 1.0)
        cf.commander.send_notify_setpoint_stop()
        cf.high_level_commander.land(0.0, max(height / LAND_SPEED, 1.0))
        self._watch(link, "land")

    def estop(self, drone: int) -> None:
        """Motors off now (``supervisor.send_emergency_stop``); never withheld, not even from a released
        drone."""
        link, cf = self._cf(drone)
        link.landing = True
        link.stream_last = None
        cf.supervisor.send_emergency_stop()
        self._watch(link, "estop")

    def release(self, drone: int) -> None:
        """Stream this drone nothing more, nor land it: it decided for itself (it locked, crashed or
        tumbled: its motors are off). The firmware's watchdog is what is left. Idempotent."""
        link, _ = self._cf(drone)
        if not link.released:
            log.warning("drone %d released: nothing more is sent to it but an emergency stop", drone)
        link.released = True
        link.stream_last = None
