"""A fake MAVLink autopilot on loopback UDP: a rehearsal without drones, and what the hardware tests fly.

Each :class:`FakeVehicle` speaks MAVLink 2 as a PX4 quadrotor does (``source_system`` = its system id,
component 1, ``MAV_TYPE_QUADROTOR``, ``MAV_AUTOPILOT_PX4``):

- HEARTBEAT at 1 Hz: ``base_mode`` with the armed flag and ``MAV_MODE_FLAG_CUSTOM_MODE_ENABLED``,
  ``custom_mode`` = PX4's ``main_mode << 16 | sub_mode << 24``;
- a COMMAND_ACK for every COMMAND_LONG addressed to it: arm / disarm (``MAV_CMD_COMPONENT_ARM_DISARM``;
  disarm in the air is refused unless forced with param2 = 21196, which stops the motors: it falls),
  ``MAV_CMD_DO_SET_MODE`` (OFFBOARD is refused with TEMPORARILY_REJECTED until setpoints have streamed
  for :data:`OFFBOARD_STREAM_TIME` s, as PX4 does), ``MAV_CMD_NAV_TAKEOFF`` (AUTO.TAKEOFF to param7 m
  above its origin: a real PX4 reads param7 as AMSL), ``MAV_CMD_NAV_LAND`` (AUTO.LAND); others
  UNSUPPORTED;
- in OFFBOARD it flies SET_POSITION_TARGET_LOCAL_NED velocities and yaw rate (frames LOCAL_NED 1, and
  BODY_NED 8 rotated by its heading: it never tilts, so that is PX4's attitude rotation; any other frame
  is counted but dropped and does not keep the stream alive, as PX4 does) through a first-order lag of time constant
  ``tau``; with no setpoint for COM_OF_LOSS_T = :data:`OFFBOARD_LOSS_TIMEOUT` s it fails over to AUTO.LAND
  (PX4's COM_OBL_RC_ACT = 4, Land) and descends at 0.7 m/s; on the ground in AUTO.LAND it disarms after
  :data:`LAND_DISARM_DELAY` s;
- LOCAL_POSITION_NED and ATTITUDE at 50 Hz, NED with the origin at the room's origin and north along the
  room's x axis, with small seeded position noise. It starts on the ground (z = 0) at its drone's initial
  scenario pose.

Who listens: the fake binds ``udpin:127.0.0.1:PORT`` and answers every address that has written to it;
the world opens ``udpout:127.0.0.1:PORT`` and speaks first (its ground-station HEARTBEAT), so the fake
says nothing until someone is there. :func:`fake_endpoint` turns the hardware file's endpoint (the world's
side) into the fake's; a fake only ever binds a loopback address.

It counts what it received (``setpoints``, ``commands``) and how far it moved: :meth:`FakeVehicle.status`,
printed as an ``@swarm`` status line by :func:`run_fakes` when it ends (SIGINT / SIGTERM) and on SIGUSR1.

``python -m swarm_runtime.hardware.fake_vehicle SCENARIO --hardware HW [--only ID ...]`` runs
:func:`run_fakes` (what ``swarm hardware fake`` does).
"""

from __future__ import annotations

import contextlib
import math
import os
import random
import signal
import threading
import time
from collections import Counter
from typing import TYPE_CHECKING, Any

os.environ.setdefault("MAVLINK20", "1")  # ODOMETRY and COMMAND_ACK's target fields need MAVLink 2

from pymavlink import mavutil  # noqa: E402

from swarm_runtime.errors import ScenarioError  # noqa: E402

from .base import HardwareError  # noqa: E402
from .conversions import NedOrigin, ned_to_room, room_to_ned  # noqa: E402

if TYPE_CHECKING:
    from swarm_runtime.scenario import Scenario

    from .config import HardwareConfig

mavlink = mavutil.mavlink

__all__ = [
    "LAND_DISARM_DELAY",
    "OFFBOARD_LOSS_TIMEOUT",
    "OFFBOARD_STREAM_TIME",
    "COPTER_MODES",
    "GUIDED_TIMEOUT",
    "PX4_MODES",
    "FakeVehicle",
    "fake_endpoint",
    "copter_mode_name",
    "px4_mode_name",
    "run_fakes",
]

#: PX4 main modes (``px4_custom_mode.h``) and the AUTO sub modes used here.
MAIN_MANUAL, MAIN_ALTCTL, MAIN_POSCTL, MAIN_AUTO, MAIN_ACRO, MAIN_OFFBOARD, MAIN_STABILIZED = (
    1,
    2,
    3,
    4,
    5,
    6,
    7,
)
SUB_AUTO_READY, SUB_AUTO_TAKEOFF, SUB_AUTO_LOITER, SUB_AUTO_MISSION, SUB_AUTO_RTL, SUB_AUTO_LAND = (
    1,
    2,
    3,
    4,
    5,
    6,
)
PX4_MODES = {
    (MAIN_MANUAL, 0): "MANUAL",
    (MAIN_ALTCTL, 0): "ALTCTL",
    (MAIN_POSCTL, 0): "POSCTL",
    (MAIN_AUTO, SUB_AUTO_READY): "AUTO.READY",
    (MAIN_AUTO, SUB_AUTO_TAKEOFF): "AUTO.TAKEOFF",
    (MAIN_AUTO, SUB_AUTO_LOITER): "AUTO.LOITER",
    (MAIN_AUTO, SUB_AUTO_MISSION): "AUTO.MISSION",
    (MAIN_AUTO, SUB_AUTO_RTL): "AUTO.RTL",
    (MAIN_AUTO, SUB_AUTO_LAND): "AUTO.LAND",
    (MAIN_ACRO, 0): "ACRO",
    (MAIN_OFFBOARD, 0): "OFFBOARD",
    (MAIN_STABILIZED, 0): "STABILIZED",
}

#: s of streamed setpoints before OFFBOARD is accepted (PX4 wants them before and during the switch).
OFFBOARD_STREAM_TIME = 1.0
#: A gap, s, that breaks a setpoint stream (PX4: the stream must run at > 2 Hz).
STREAM_GAP = 0.5
#: PX4's COM_OF_LOSS_T default (v1.16): s without a setpoint in OFFBOARD before the failsafe.
OFFBOARD_LOSS_TIMEOUT = 1.0
#: s on the ground in AUTO.LAND before it disarms (PX4's COM_DISARM_LAND is 2 s; shorter for tests).
LAND_DISARM_DELAY = 0.5
#: ArduCopter's GUID_TIMEOUT default: s without a setpoint in GUIDED before it stops.
GUIDED_TIMEOUT = 3.0
#: ArduCopter mode numbers.
COPTER_STABILIZE, COPTER_GUIDED, COPTER_LOITER, COPTER_RTL, COPTER_LAND = 0, 4, 5, 6, 9
COPTER_MODES = {
    0: "STABILIZE",
    2: "ALT_HOLD",
    3: "AUTO",
    4: "GUIDED",
    5: "LOITER",
    6: "RTL",
    9: "LAND",
    16: "POSHOLD",
    17: "BRAKE",
}
LAND_SPEED = 0.7  # m/s, PX4's MPC_LAND_SPEED
TAKEOFF_SPEED = 1.0  # m/s, PX4's MPC_TKO_SPEED
GRAVITY = 9.81
FORCE_DISARM = 21196  # MAV_CMD_COMPONENT_ARM_DISARM param2: disarm even in the air
_LOOPBACK = ("127.0.0.1", "localhost", "::1")


def px4_mode_name(custom_mode: int) -> str:
    """The PX4 mode name of a HEARTBEAT's ``custom_mode`` (``main << 16 | sub << 24``)."""
    main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
    return PX4_MODES.get((main, sub if main == MAIN_AUTO else 0), f"main{main}.sub{sub}")


def copter_mode_name(custom_mode: int) -> str:
    """The ArduCopter mode name of a HEARTBEAT's ``custom_mode``."""
    return COPTER_MODES.get(custom_mode, f"mode{custom_mode}")


def fake_endpoint(world_endpoint: str) -> str:
    """The fake vehicle's side of a hardware file's endpoint (the world's side).

    ``udpout:H:P`` (the world sends to the vehicle) -> ``udpin:H:P``; ``udpin:H:P`` (the world listens, as
    for PX4 SITL) -> ``udpout:H:P`` (``0.0.0.0`` as ``127.0.0.1``).

    Raises
    ------
    HardwareError
        For any other kind of endpoint, or a host that is not loopback: a fake never leaves the machine.
    """
    kind, _, rest = world_endpoint.partition(":")
    host, _, port = rest.rpartition(":")
    if kind == "udpout":
        fake_kind = "udpin"
    elif kind == "udpin":
        fake_kind = "udpout"
        host = "127.0.0.1" if host == "0.0.0.0" else host
    else:
        raise HardwareError(f"a fake vehicle needs a udpin: or udpout: endpoint, got {world_endpoint!r}")
    if host not in _LOOPBACK and not host.startswith("127."):
        raise HardwareError(f"a fake vehicle only runs on loopback, not on {host!r} ({world_endpoint})")
    return f"{fake_kind}:{host}:{port}"


class FakeVehicle:
    """One fake PX4 quadrotor on a UDP endpoint, run on a thread of its own.

    Parameters
    ----------
    system_id : int
        Its MAVLink system id.
    endpoint : str
        Its own pymavlink connection string (``udpin:127.0.0.1:PORT``; see :func:`fake_endpoint`).
    pose : (x, y, theta)
        Initial room pose; it starts on the ground there.
    drone : int, optional
        The scenario drone it stands for (for the status line).
    seed : int
        Seed of its position noise.
    tau : float
        Time constant, s, of its velocity response.
    noise : float
        Standard deviation, m, of the reported position's noise (and rad of its yaw's, / 2).
    rate : float
        Hz of its physics and of LOCAL_POSITION_NED / ATTITUDE.
    autopilot : str
        ``"px4"`` (the default, as above) or ``"ardupilot"``: an ArduCopter as far as this runtime uses
        one (HEARTBEAT with ``MAV_AUTOPILOT_ARDUPILOTMEGA`` and Copter mode numbers; GUIDED (4) needs no
        setpoint stream but lifts off only on ``MAV_CMD_NAV_TAKEOFF``; velocity setpoints in frames 1, 7,
        8, 9 only in GUIDED; ``GUID_TIMEOUT`` = :data:`GUIDED_TIMEOUT` s without one stops it (it holds,
        it does not land); LAND (9) lands and disarms).
    guided_timeout : float
        The ardupilot fake's GUID_TIMEOUT, s.
    """

    def __init__(
        self,
        system_id: int,
        endpoint: str,
        pose: tuple[float, float, float] = (0.0, 0.0, 0.0),
        *,
        drone: int | None = None,
        seed: int = 0,
        tau: float = 0.15,
        noise: float = 0.002,
        rate: float = 50.0,
        autopilot: str = "px4",
        guided_timeout: float = GUIDED_TIMEOUT,
    ) -> None:
        if autopilot not in ("px4", "ardupilot"):
            raise ValueError(f"autopilot must be 'px4' or 'ardupilot', got {autopilot!r}")
        self.autopilot = autopilot
        self.guided_timeout = guided_timeout
        self.system_id = int(system_id)
        self.endpoint = endpoint
        self.drone = drone
        self.tau = tau
        self.noise = noise
        self.rate = rate
        self._rng = random.Random(seed * 1000 + self.system_id)
        n, e, _, yaw = room_to_ned(NedOrigin(), pose[0], pose[1], pose[2])
        self._start = (n, e)
        self.pos = [n, e, 0.0]
        self.vel = [0.0, 0.0, 0.0]
        self.yaw = yaw
        self.yaw_rate = 0.0
        self.armed = False
        self.main_mode, self.sub_mode = MAIN_AUTO, SUB_AUTO_LOITER
        self.landed = True
        self.takeoff_altitude = 0.0
        self.target = (0.0, 0.0, 0.0, 0.0)  # OFFBOARD: v_north, v_east, v_down, yaw rate
        self.last_setpoint = -math.inf
        self.stream_start = -math.inf
        self.landed_since = 0.0
        self.max_moved = 0.0
        self.setpoints = 0
        self.commands: Counter[int] = Counter()
        self.failsafes = 0
        self._guided_stopped = False
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._conn: Any = None
        self._t0 = time.monotonic()

    # ------------------------------------------------------------------------------------------- control

    def start(self) -> None:
        """Bind its endpoint and start its thread."""
        try:
            self._conn = mavutil.mavlink_connection(
                self.endpoint, source_system=self.system_id, source_component=1
            )
        except OSError as exc:
            raise HardwareError(
                f"fake vehicle {self.system_id}: cannot open {self.endpoint}: {exc}"
            ) from None
        self._thread = threading.Thread(target=self._run, name=f"fake-vehicle-{self.system_id}", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop its thread and close its socket (idempotent)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        if self._conn is not None:
            self._conn.close()
            self._conn = None

    @property
    def mode(self) -> str:
        """Its mode name (PX4's, or ArduCopter's for an ``ardupilot`` fake)."""
        if self.autopilot == "ardupilot":
            return COPTER_MODES.get(self._copter_mode(), "?")
        return PX4_MODES.get((self.main_mode, self.sub_mode if self.main_mode == MAIN_AUTO else 0), "?")

    def _copter_mode(self) -> int:
        """The ArduCopter mode number of the internal state (its PX4-named states stand for Copter's)."""
        if self.main_mode == MAIN_OFFBOARD or (self.main_mode, self.sub_mode) == (
            MAIN_AUTO,
            SUB_AUTO_TAKEOFF,
        ):
            return COPTER_GUIDED
        if (self.main_mode, self.sub_mode) == (MAIN_AUTO, SUB_AUTO_LAND):
            return COPTER_LAND
        if (self.main_mode, self.sub_mode) == (MAIN_AUTO, SUB_AUTO_RTL):
            return COPTER_RTL
        if self.main_mode == MAIN_STABILIZED:
            return COPTER_STABILIZE
        return COPTER_LOITER

    def status(self) -> dict[str, Any]:
        """What it received and where it is (room frame), as plain values."""
        with self._lock:
            x, y, theta, z = ned_to_room(NedOrigin(), self.pos[0], self.pos[1], self.pos[2], self.yaw)
            return {
                "drone": self.drone,
                "system_id": self.system_id,
                "endpoint": self.endpoint,
                "setpoints": self.setpoints,
                "commands": {str(k): v for k, v in sorted(self.commands.items())},
                "armed": self.armed,
                "mode": self.mode,
                "landed": self.landed,
                "failsafes": self.failsafes,
                "pose": [x, y, theta],
                "z": z + 0.0,  # no "-0.0" on the ground
                "moved": self.max_moved,
            }

    # -------------------------------------------------------------------------------------------- thread

    def _run(self) -> None:
        period = 1.0 / self.rate
        next_tick = time.monotonic()
        last = next_tick
        next_heartbeat = next_tick
        while not self._stop.is_set():
            now = time.monotonic()
            self._receive(now)
            with self._lock:
                self._step(now, min(now - last, 0.1))
            last = now
            self._report(now)
            if now >= next_heartbeat:
                self._heartbeat()
                next_heartbeat = now + 1.0
            next_tick += period
            delay = next_tick - time.monotonic()
            if delay < -0.5:  # fell far behind (a stopped process): do not burst to catch up
                next_tick = time.monotonic()
            elif delay > 0:
                self._stop.wait(delay)

    def _receive(self, now: float) -> None:
        for _ in range(200):
            try:
                msg = self._conn.recv_match(blocking=False)
            except (OSError, ValueError):
                return
            if msg is None:
                return
            kind = msg.get_type()
            with self._lock:
                if kind == "COMMAND_LONG" and msg.target_system in (0, self.system_id):
                    self._command(msg, now)
                elif kind == "SET_POSITION_TARGET_LOCAL_NED" and msg.target_system in (0, self.system_id):
                    self._setpoint(msg, now)

    def _send(self, fn: str, *args: Any, **kwargs: Any) -> None:
        # nobody listening yet (udpout to a closed port): the next one may land
        with contextlib.suppress(OSError):
            getattr(self._conn.mav, fn)(*args, **kwargs)

    def _heartbeat(self) -> None:
        with self._lock:
            base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (
                mavlink.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0
            )
            if self.autopilot == "ardupilot":
                custom, autopilot = self._copter_mode(), mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
            else:
                sub = self.sub_mode if self.main_mode == MAIN_AUTO else 0
                custom, autopilot = (self.main_mode << 16) | (sub << 24), mavlink.MAV_AUTOPILOT_PX4
            state = mavlink.MAV_STATE_ACTIVE if self.armed else mavlink.MAV_STATE_STANDBY
        self._send("heartbeat_send", mavlink.MAV_TYPE_QUADROTOR, autopilot, base, custom, state)

    def _report(self, now: float) -> None:
        with self._lock:
            n, e, d = (p + self._rng.gauss(0.0, self.noise) for p in self.pos)
            yaw = self.yaw + self._rng.gauss(0.0, self.noise / 2.0)
            vel, yaw_rate = list(self.vel), self.yaw_rate
        t_ms = int((now - self._t0) * 1000.0) & 0xFFFFFFFF
        self._send("local_position_ned_send", t_ms, n, e, d, *vel)
        self._send("attitude_send", t_ms, 0.0, 0.0, math.remainder(yaw, 2.0 * math.pi), 0.0, 0.0, yaw_rate)

    # --------------------------------------------------------------------------- autopilot (lock held)

    def _ack(self, msg: Any, result: int) -> None:
        self._send(
            "command_ack_send",
            msg.command,
            result,
            0,
            0,
            msg.get_srcSystem(),
            msg.get_srcComponent(),
        )

    def _streaming(self, now: float) -> bool:
        if self.autopilot == "ardupilot":
            return True  # GUIDED needs no stream before the switch
        return now - self.last_setpoint < STREAM_GAP and now - self.stream_start >= OFFBOARD_STREAM_TIME

    def _command(self, msg: Any, now: float) -> None:
        self.commands[int(msg.command)] += 1
        cmd = msg.command
        accepted, denied = mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_DENIED
        if cmd == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            if msg.param1 >= 0.5:
                if self.main_mode == MAIN_OFFBOARD and not self._streaming(now):
                    result = denied
                else:
                    self.armed, result = True, accepted
            elif self.landed or int(round(msg.param2)) == FORCE_DISARM:
                self.armed, result = False, accepted
            else:
                result = denied  # PX4 refuses to disarm in the air unless forced
        elif cmd == mavlink.MAV_CMD_DO_SET_MODE and self.autopilot == "ardupilot":
            number = int(round(msg.param2))
            internal = {
                COPTER_GUIDED: (MAIN_OFFBOARD, 0),
                COPTER_LAND: (MAIN_AUTO, SUB_AUTO_LAND),
                COPTER_LOITER: (MAIN_AUTO, SUB_AUTO_LOITER),
                COPTER_RTL: (MAIN_AUTO, SUB_AUTO_RTL),
                COPTER_STABILIZE: (MAIN_STABILIZED, 0),
            }.get(number)
            if not int(msg.param1) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED or internal is None:
                result = mavlink.MAV_RESULT_FAILED
            else:
                self._set_mode(*internal, now)
                result = accepted
        elif cmd == mavlink.MAV_CMD_DO_SET_MODE:
            main, sub = int(round(msg.param2)), int(round(msg.param3))
            key = (main, sub if main == MAIN_AUTO else 0)
            if not int(msg.param1) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED or key not in PX4_MODES:
                result = mavlink.MAV_RESULT_UNSUPPORTED
            elif main == MAIN_OFFBOARD and not self._streaming(now):
                result = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
            elif key == (MAIN_AUTO, SUB_AUTO_TAKEOFF) and not self.armed:
                result = denied
            else:
                self._set_mode(main, sub if main == MAIN_AUTO else 0, now)
                if key == (MAIN_AUTO, SUB_AUTO_TAKEOFF):
                    self.takeoff_altitude = 2.5  # MIS_TAKEOFF_ALT
                result = accepted
        elif cmd == mavlink.MAV_CMD_NAV_TAKEOFF:
            if not self.armed or (
                self.autopilot == "ardupilot" and (self.main_mode != MAIN_OFFBOARD or not self.landed)
            ):
                result = denied  # ArduCopter: a takeoff in GUIDED, armed, from the ground
            else:
                alt = msg.param7
                self.takeoff_altitude = 2.5 if not math.isfinite(alt) or alt <= 0 else float(alt)
                self._set_mode(MAIN_AUTO, SUB_AUTO_TAKEOFF, now)
                result = accepted
        elif cmd == mavlink.MAV_CMD_NAV_LAND:
            self._set_mode(MAIN_AUTO, SUB_AUTO_LAND, now)
            result = accepted
        elif cmd in (mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAV_CMD_REQUEST_MESSAGE):
            result = accepted
        else:
            result = mavlink.MAV_RESULT_UNSUPPORTED
        self._ack(msg, result)

    def _set_mode(self, main: int, sub: int, now: float) -> None:
        self.main_mode, self.sub_mode = main, sub
        self._guided_stopped = False
        if main == MAIN_OFFBOARD:
            self.target = (0.0, 0.0, 0.0, 0.0)
            self.last_setpoint = max(self.last_setpoint, now)
        self.landed_since = now

    def _setpoint(self, msg: Any, now: float) -> None:
        self.setpoints += 1  # every one that arrived, flown or not (the dry-run proof counts them)
        frames = (mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_NED)
        if self.autopilot == "ardupilot":
            frames += (mavlink.MAV_FRAME_LOCAL_OFFSET_NED, mavlink.MAV_FRAME_BODY_OFFSET_NED)
            if self.main_mode != MAIN_OFFBOARD:
                return  # ArduCopter: only in GUIDED (and not while its takeoff climbs)
        if msg.coordinate_frame not in frames:
            return  # PX4: "coordinate frame unsupported", dropped; it does not keep the stream alive
        if now - self.last_setpoint >= STREAM_GAP:
            self.stream_start = now
        self.last_setpoint = now
        if self.main_mode != MAIN_OFFBOARD:
            return
        mask = int(msg.type_mask)
        vx, vy, vz = (0.0, 0.0, 0.0) if mask & 0b111000 == 0b111000 else (msg.vx, msg.vy, msg.vz)
        yaw_rate = 0.0 if mask & 2048 else msg.yaw_rate
        self._guided_stopped = False
        if msg.coordinate_frame in (mavlink.MAV_FRAME_BODY_NED, mavlink.MAV_FRAME_BODY_OFFSET_NED):
            # level: the heading is the attitude (PX4 rotates by the attitude, ArduPilot by the heading)
            c, s = math.cos(self.yaw), math.sin(self.yaw)
            vx, vy = c * vx - s * vy, s * vx + c * vy
        self.target = (vx, vy, vz, yaw_rate)

    def _step(self, now: float, dt: float) -> None:
        if self.autopilot == "ardupilot":
            if (
                self.main_mode == MAIN_OFFBOARD
                and now - self.last_setpoint > self.guided_timeout
                and not self._guided_stopped
            ):
                self.failsafes += 1  # GUID_TIMEOUT: stop and hold, stay in GUIDED
                self._guided_stopped = True
                self.target = (0.0, 0.0, 0.0, 0.0)
        elif self.main_mode == MAIN_OFFBOARD and now - self.last_setpoint > OFFBOARD_LOSS_TIMEOUT:
            self.failsafes += 1  # COM_OBL_RC_ACT = 4: Land
            self._set_mode(MAIN_AUTO, SUB_AUTO_LAND, now)
        if self.main_mode == MAIN_OFFBOARD:
            target = self.target
        elif (self.main_mode, self.sub_mode) == (MAIN_AUTO, SUB_AUTO_TAKEOFF):
            error = self.takeoff_altitude + self.pos[2]  # altitude - height
            target = (0.0, 0.0, -max(-TAKEOFF_SPEED, min(TAKEOFF_SPEED, 2.0 * error)), 0.0)
            if abs(error) < 0.05:
                if self.autopilot == "ardupilot":  # the guided takeoff is done: GUIDED holds there
                    self._set_mode(MAIN_OFFBOARD, 0, now)
                else:
                    self.main_mode, self.sub_mode = MAIN_AUTO, SUB_AUTO_LOITER
        elif (self.main_mode, self.sub_mode) == (MAIN_AUTO, SUB_AUTO_LAND):
            target = (0.0, 0.0, LAND_SPEED, 0.0)
        else:
            target = (0.0, 0.0, 0.0, 0.0)  # a holding mode
        if self.armed:
            if self.landed:
                guided = self.autopilot == "ardupilot" and self.main_mode == MAIN_OFFBOARD
                if target[2] < -0.05 and not guided:  # ArduCopter lifts off only on its takeoff command
                    self.landed = False  # lift off
                elif (self.main_mode, self.sub_mode) == (MAIN_AUTO, SUB_AUTO_LAND) and (
                    now - self.landed_since >= LAND_DISARM_DELAY
                ):
                    self.armed = False
            if not self.landed:
                k = 1.0 - math.exp(-dt / self.tau)
                for i in range(3):
                    self.vel[i] += (target[i] - self.vel[i]) * k
                self.yaw_rate += (target[3] - self.yaw_rate) * k
        elif not self.landed:  # motors off in the air: it falls
            self.vel[2] += GRAVITY * dt
            self.yaw_rate = 0.0
        if self.landed:
            self.vel = [0.0, 0.0, 0.0]
            self.yaw_rate = 0.0
            return
        for i in range(3):
            self.pos[i] += self.vel[i] * dt
        self.yaw = math.remainder(self.yaw + self.yaw_rate * dt, 2.0 * math.pi)
        if self.pos[2] >= 0.0:  # the floor
            self.pos[2] = 0.0
            if self.vel[2] >= 0.0:
                self.landed, self.landed_since = True, now
                self.vel, self.yaw_rate = [0.0, 0.0, 0.0], 0.0
        self.max_moved = max(
            self.max_moved, math.hypot(self.pos[0] - self._start[0], self.pos[1] - self._start[1])
        )


def run_fakes(
    scenario: Scenario,
    hw: HardwareConfig,
    only: list[int] | None = None,
    *,
    stop: threading.Event | None = None,
) -> int:
    """Run one fake vehicle per drone of ``scenario`` (or of ``only``) until SIGINT / SIGTERM or ``stop``.

    Each sits at its drone's initial pose on the fake side of its endpoint (:func:`fake_endpoint`). Prints
    ``@swarm {"event": "fake_ready", ...}`` once all listen, ``fake_status`` on SIGUSR1 and at the end.

    Returns
    -------
    int
        0 on a clean stop; 1 if a vehicle could not be started.

    Raises
    ------
    ScenarioError
        The file does not map the scenario's drones, has a non-mavlink source or sink, or ``only`` names
        a drone not in the scenario.
    """
    from swarm_runtime.process import emit_status

    hw.check_against(scenario)
    if "mavlink" not in (hw.source.kind, hw.sink.kind):
        raise ScenarioError(
            "sink.kind", "fake vehicles speak MAVLink: the file has no mavlink source or sink"
        )
    ids = list(scenario.drone_ids) if not only else list(only)
    for drone_id in ids:
        if drone_id not in scenario.drone_ids:
            raise ScenarioError("only", f"drone {drone_id} is not in scenario {scenario.name!r}")
    stop = stop or threading.Event()
    report = threading.Event()
    vehicles: list[FakeVehicle] = []
    in_main = threading.current_thread() is threading.main_thread()
    previous: dict[int, Any] = {}
    if in_main:
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, lambda *_: stop.set())
        previous[signal.SIGUSR1] = signal.signal(signal.SIGUSR1, lambda *_: report.set())
    try:
        for drone_id in ids:
            link = hw.drone(drone_id)
            assert link.endpoint is not None and link.system_id is not None
            vehicle = FakeVehicle(
                link.system_id,
                fake_endpoint(link.endpoint),
                scenario.drone(drone_id).pose,
                drone=drone_id,
                seed=scenario.seed,
                autopilot=hw.mavlink.autopilot,
            )
            vehicle.start()
            vehicles.append(vehicle)
        emit_status("fake_ready", vehicles=[{"drone": v.drone, "endpoint": v.endpoint} for v in vehicles])
        while not stop.wait(0.1):
            if report.is_set():
                report.clear()
                emit_status("fake_status", vehicles=[v.status() for v in vehicles])
        return 0
    except HardwareError as exc:
        import sys

        print(f"swarm hardware fake: {exc}", file=sys.stderr)
        return 1
    finally:
        for v in vehicles:
            v.stop()
        if vehicles:
            emit_status("fake_status", vehicles=[v.status() for v in vehicles], final=True)
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def main(argv: list[str] | None = None) -> int:
    """``python -m swarm_runtime.hardware.fake_vehicle SCENARIO --hardware HW [--only ID ...]``."""
    import argparse
    import sys

    from swarm_runtime.scenario import load_scenario

    from .commands import hardware_fake

    parser = argparse.ArgumentParser(prog="python -m swarm_runtime.hardware.fake_vehicle")
    parser.add_argument("scenario")
    parser.add_argument("--hardware", required=True)
    parser.add_argument("--only", type=int, nargs="+")
    args = parser.parse_args(argv)
    try:
        return hardware_fake(load_scenario(args.scenario), args.hardware, args.only)
    except ScenarioError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
