"""The fake vehicle's MAVLink side: its UDP link, what it answers, and the thread that runs it.

:class:`FakeVehicle` is one fake PX4 or ArduCopter (system id N, component 1, ``MAV_TYPE_QUADROTOR``) on
a loopback UDP endpoint, its :class:`~.model.VehicleModel` stepped at ``rate`` Hz on a thread of its own.

The link (:class:`UdpLink`): ``udpin:H:P`` binds H:P *exclusively* (no ``SO_REUSEADDR``: a second process
on the same port is refused with :class:`PortInUseError` instead of silently taking every datagram, the way
pymavlink's ``udpin:`` allows) and answers every address that has written to it in the last
:data:`CLIENT_TIMEOUT` s: telemetry and STATUSTEXT to all of them, a COMMAND_ACK or parameter answer to
the one that asked. ``udpout:H:P`` sends to H:P. Failed sends are counted, not hidden.

It answers, for any client (the world's sink, MAVSDK, a "pilot" on a second connection):

- COMMAND_LONG and COMMAND_INT addressed to it (target system 0 or its own, component 0 or 1):
  ARM_DISARM (400), DO_SET_MODE (176), NAV_TAKEOFF (22), NAV_LAND (21), NAV_RETURN_TO_LAUNCH (20),
  SET_MESSAGE_INTERVAL (511), REQUEST_MESSAGE (512), GET_HOME_POSITION (410),
  REQUEST_AUTOPILOT_CAPABILITIES (520); others UNSUPPORTED; each with a COMMAND_ACK whose target is the
  command's source. SET_MODE (11) too (acknowledged as 176 by PX4, as 11 by ArduPilot).
- PARAM_REQUEST_LIST (PX4: ``_HASH_CHECK`` first, a second request restarts without it; 20 per tick),
  PARAM_REQUEST_READ (by name or index; PX4 answers an unknown one with PARAM_ERROR), PARAM_SET (echoed as
  PARAM_VALUE to every client; see :mod:`.params` for the types).
- SET_POSITION_TARGET_LOCAL_NED (velocity and yaw rate), VISION_POSITION_ESTIMATE and ODOMETRY (fused
  per EKF2_EV_CTRL / EK3_SRC1_POSXY; ODOMETRY only with ``frame_id`` LOCAL_NED 1 or LOCAL_FRD 20 and
  ``estimator_type`` UNKNOWN 0, NAIVE 1, VISION 2 or VIO 3: MOCAP 6 goes to PX4's mocap topic, which
  EKF2 does not read).

It streams HEARTBEAT 1 Hz, SYS_STATUS 2 Hz, EXTENDED_SYS_STATE 5 Hz, BATTERY_STATUS 1 Hz, HOME_POSITION
0.5 Hz (once its position is valid), LOCAL_POSITION_NED and ATTITUDE at ``rate``, GLOBAL_POSITION_INT
10 Hz (GNSS only), each adjustable by SET_MESSAGE_INTERVAL.
"""

from __future__ import annotations

import logging
import math
import os
import random
import sys
import threading
import time
from collections import Counter
from typing import Any

os.environ.setdefault("MAVLINK20", "1")  # ODOMETRY and COMMAND_ACK's target fields need MAVLink 2

from pymavlink import mavutil  # noqa: E402

from swarm_runtime.hardware.autopilot_modes import COPTER_MODES, PX4_MODES  # noqa: E402
from swarm_runtime.hardware.base import HardwareError  # noqa: E402
from swarm_runtime.hardware.conversions import NedOrigin, ned_to_room, room_to_ned  # noqa: E402

from . import telemetry as tm  # noqa: E402
from .battery import Battery  # noqa: E402
from .estimator import Estimator  # noqa: E402
from .lag import VelocityLag  # noqa: E402
from .link import UdpLink, Writer  # noqa: E402
from .model import UNSUPPORTED, VehicleModel  # noqa: E402
from .param_protocol import ParamServer  # noqa: E402
from .params import ParamTable, copter_params, px4_params  # noqa: E402

mavlink = mavutil.mavlink
log = logging.getLogger(__name__)

__all__ = ["GUIDED_TIMEOUT", "FakeVehicle"]

#: ArduCopter's GUID_TIMEOUT default, s.
GUIDED_TIMEOUT = 3.0
_ACCEPTED, _DENIED, _FAILED = 0, 2, 4
_ODOMETRY_FRAMES, _ODOMETRY_ESTIMATORS = (1, 20), (0, 1, 2, 3)
_LANDED = {0: "UNDEFINED", 1: "ON_GROUND", 2: "IN_AIR", 3: "TAKEOFF", 4: "LANDING"}


class FakeVehicle:
    """One fake PX4 / ArduCopter quadrotor on a UDP endpoint, run on a thread of its own.

    Parameters
    ----------
    system_id : int
        Its MAVLink system id.
    endpoint : str
        Its own side (``udpin:127.0.0.1:PORT``; see :func:`~.process.fake_endpoint`).
    pose : (x, y, theta)
        Initial room pose (NED origin at the room's, north along room x); it starts on the ground there.
    drone : int, optional
        The scenario drone it stands for (for the status line).
    seed : int
        Seed of its noise and drift.
    tau : float
        Time constant, s, of its velocity response.
    noise : float
        Standard deviation, m, of the reported position's noise (and rad of its yaw's, / 2).
    rate : float
        Hz of its physics and of LOCAL_POSITION_NED / ATTITUDE.
    autopilot : str
        ``"px4"`` or ``"ardupilot"`` (ArduCopter).
    guided_timeout : float
        ArduCopter's GUID_TIMEOUT, s.
    estimator : str
        ``"gnss"`` (a GPS: its estimate is the truth plus noise) or ``"vision"`` (a mocap lab: valid only
        while vision poses are fused, drifting without them).
    battery_time : float
        s of flight on a full pack.
    battery_start : float
        Initial charge, 0-1.
    failsafe_at : float, optional
        s after lift-off at which it fails safe (lands, with a failsafe text).
    deaf_at : float, optional
        s after lift-off from which it hears nothing more (every datagram dropped and counted as
        ``deaf_dropped``) while it goes on sending: what a second process on its port did in issue 20.
    params : dict, optional
        Parameter overrides (name -> value), applied at start.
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
        estimator: str = "gnss",
        battery_time: float = 600.0,
        battery_start: float = 1.0,
        failsafe_at: float | None = None,
        deaf_at: float | None = None,
        params: dict[str, float] | None = None,
    ) -> None:
        if autopilot not in ("px4", "ardupilot"):
            raise ValueError(f"autopilot must be 'px4' or 'ardupilot', got {autopilot!r}")
        self.autopilot = autopilot
        self.system_id = int(system_id)
        self.endpoint = endpoint
        self.drone = drone
        self.noise = noise
        self.rate = rate
        self._rng = random.Random(seed * 1000 + self.system_id)
        px4 = autopilot == "px4"
        table = (px4_params if px4 else copter_params)(self.system_id, estimator)
        self.params = ParamTable(table, "bytewise" if px4 else "c_cast")
        if not px4:
            self.params.override("GUID_TIMEOUT", guided_timeout)
        for name, value in (params or {}).items():
            if name not in self.params:
                raise ValueError(f"{autopilot} fake has no parameter {name!r}")
            self.params.override(name, value)
        n, e, _, yaw = room_to_ned(NedOrigin(), pose[0], pose[1], pose[2])
        noaid = self.params.get("EKF2_NOAID_TOUT") / 1e6 if px4 else 5.0
        cells = int(self.params.get("BAT1_N_CELLS")) if px4 else 4
        capacity = self.params.get("BAT1_CAPACITY" if px4 else "BATT_CAPACITY")
        self._t0 = time.monotonic()
        self.model = VehicleModel(
            autopilot, (n, e, yaw), self.params, self._t0,
            lag=VelocityLag(tau),
            estimator=Estimator(estimator, seed=seed * 1000 + self.system_id, noaid_timeout=noaid),
            battery=Battery(cells=cells, capacity_mah=capacity, flight_time=battery_time, remaining=battery_start),
            failsafe_at=failsafe_at,
        )  # fmt: skip
        self.deaf_at = deaf_at
        self.deaf_dropped = 0
        self.commands: Counter[int] = Counter()
        self.vision = Counter[str]()
        self.errors: Counter[str] = Counter()
        self.texts_sent: list[str] = []
        self._intervals = {
            0: 1.0, 1: 0.5, 245: 0.2, 147: 1.0, 242: 2.0, 32: 1.0 / rate, 30: 1.0 / rate,
            33: 0.1 if estimator == "gnss" else -1.0,
        }  # fmt: skip
        self._defaults = dict(self._intervals)
        self._next = dict.fromkeys(self._intervals, 0.0)
        self._chunk_id = 0
        self._reported_changes = 0
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._link: UdpLink | None = None
        self._writer: Writer | None = None
        self.mav: Any = None
        self.param_server: ParamServer | None = None

    # ------------------------------------------------------------------------------ the old surface

    @property
    def mode(self) -> str:
        return self.model.mode

    @property
    def armed(self) -> bool:
        return self.model.armed

    @property
    def landed(self) -> bool:
        return self.model.landed

    @property
    def failsafes(self) -> int:
        return self.model.failsafes

    @property
    def setpoints(self) -> int:
        return self.model.setpoints

    # ------------------------------------------------------------------------------------- control

    def start(self) -> None:
        """Bind its endpoint and start its thread.

        Raises
        ------
        PortInUseError, HardwareError
            The endpoint cannot be opened.
        """
        try:
            self._link = UdpLink(self.endpoint)
        except HardwareError as exc:
            raise type(exc)(f"fake vehicle {self.system_id}: {exc}") from None
        self._writer = Writer(self._link)
        self.mav = mavlink.MAVLink(self._writer, srcSystem=self.system_id, srcComponent=1)
        self.mav.robust_parsing = True
        self.param_server = ParamServer(self.params, self.mav, self._writer, px4=self.autopilot == "px4")
        self._thread = threading.Thread(target=self._run, name=f"fake-vehicle-{self.system_id}", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop its thread and close its socket (idempotent)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        if self._link is not None:
            self._link.close()  # kept: its counters stay in the final status

    def demand_failsafe(self, reason: str = "triggered on demand (SIGUSR2)") -> None:
        """Fail safe now (or at lift-off, if still on the ground): it lands, with a failsafe text."""
        with self._lock:
            self.model.demand_failsafe(time.monotonic(), reason)

    def true_pose(self) -> tuple[float, float, float, float]:
        """Where it truly is (not its estimate): room ``(x, y, theta, z)``, as a mocap sees it."""
        with self._lock:
            return ned_to_room(NedOrigin(), *self.model.pos, self.model.yaw)

    def status(self) -> dict[str, Any]:
        """What it received, did and is (room frame: ``pose`` its true one, ``estimate`` its own)."""
        with self._lock:
            m = self.model
            x, y, theta, z = ned_to_room(NedOrigin(), m.pos[0], m.pos[1], m.pos[2], m.yaw)
            est, _ = m.estimate()
            ex, ey, _, ez = ned_to_room(NedOrigin(), est[0], est[1], est[2], m.yaw)
            link = self._link
            return {
                "drone": self.drone,
                "system_id": self.system_id,
                "endpoint": self.endpoint,
                "autopilot": self.autopilot,
                "setpoints": m.setpoints,
                "commands": {str(k): v for k, v in sorted(self.commands.items())},
                "armed": m.armed,
                "mode": m.mode,
                "landed": m.landed,
                "landed_state": _LANDED[m.landed_state],
                "failsafes": m.failsafes,
                "pose": [x, y, theta],
                "z": z + 0.0,  # no "-0.0" on the ground
                "estimate": [ex, ey, ez + 0.0],
                "moved": m.max_moved,
                "battery": {
                    "remaining": round(m.battery.remaining, 4),
                    "voltage": round(m.battery.voltage, 3),
                },
                "vision": dict(self.vision),
                "clients": sorted(f"{h}:{p}" for h, p in (link.clients if link else {})),
                "sent": link.sent if link else 0,
                "send_errors": dict(link.send_errors) if link else {},
                "errors": dict(self.errors),
                "deaf_dropped": self.deaf_dropped,
                "texts": list(self.texts_sent[-20:]),
                "changes": [c.as_dict() for c in m.changes[-50:]],
            }

    # -------------------------------------------------------------------------------------- thread

    def _run(self) -> None:
        period = 1.0 / self.rate
        next_tick = last = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            try:
                self._receive(now)
                with self._lock:
                    self.model.step(now, min(now - last, 0.1))
                    self._stream(now)
            except Exception as exc:  # noqa: BLE001 - never die silently: count it, log it once, go on
                self._count_error("tick", exc)
            last = now
            next_tick += period
            delay = next_tick - time.monotonic()
            if delay < -0.5:  # fell far behind (a stopped process): do not burst to catch up
                next_tick = time.monotonic()
            elif delay > 0:
                self._stop.wait(delay)

    def _count_error(self, where: str, exc: Exception) -> None:
        kind = f"{where}: {type(exc).__name__}"
        if not self.errors[kind]:
            log.error("fake vehicle %d: %s: %s", self.system_id, kind, exc)
        self.errors[kind] += 1

    def _receive(self, now: float) -> None:
        assert self._link is not None
        for _ in range(200):
            got = self._link.recv()
            if got is None:
                return
            data, addr = got
            m = self.model
            if self.deaf_at is not None and m.liftoff_at is not None and now - m.liftoff_at >= self.deaf_at:
                self.deaf_dropped += 1
                continue
            try:
                msgs = self.mav.parse_buffer(data) or []
            except Exception:  # noqa: BLE001 - a malformed datagram is dropped
                self.errors["bad_datagram"] += 1
                continue
            for msg in msgs:
                with self._lock:
                    try:
                        self._handle(msg, addr, now)
                    except Exception as exc:  # noqa: BLE001 - a message we cannot handle is dropped, counted
                        self._count_error(f"handle {msg.get_type()}", exc)

    def _reply(self, addr: tuple[str, int] | None) -> None:
        assert self._writer is not None
        self._writer.reply_to = addr

    def _handle(self, msg: Any, addr: tuple[str, int], now: float) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            return
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if src == (self.system_id, 1):
            return  # our own messages (PX4 drops commands from its own ids)
        mine = getattr(msg, "target_system", 0) in (0, self.system_id)
        if kind in ("COMMAND_LONG", "COMMAND_INT") and mine and msg.target_component in (0, 1):
            self._command(msg, addr, now)
        elif kind == "SET_MODE" and msg.target_system == self.system_id:
            self._set_mode_message(msg, addr, now)
        elif kind == "SET_POSITION_TARGET_LOCAL_NED" and mine:
            self.model.setpoint(
                msg.coordinate_frame, int(msg.type_mask), (msg.vx, msg.vy, msg.vz), msg.yaw_rate, now
            )
        elif kind.startswith("PARAM_") and mine:
            self.param_server.handle(msg, addr)
        elif kind == "VISION_POSITION_ESTIMATE":
            self.vision["fused" if self.model.vision((msg.x, msg.y, msg.z), now) else "ignored_by_param"] += 1
        elif kind == "ODOMETRY":
            if msg.frame_id not in _ODOMETRY_FRAMES:
                self.vision["odometry_bad_frame"] += 1
            elif msg.estimator_type not in _ODOMETRY_ESTIMATORS:
                self.vision["odometry_not_vision"] += 1
            else:
                self.vision[
                    "fused" if self.model.vision((msg.x, msg.y, msg.z), now) else "ignored_by_param"
                ] += 1

    # ---------------------------------------------------------------------------------- commands

    def _cause(self, name: str, msg: Any, addr: tuple[str, int]) -> str:
        return f"{name} from {msg.get_srcSystem()}/{msg.get_srcComponent()} at {addr[0]}:{addr[1]}"

    def _ack(self, command: int, result: int, msg: Any, addr: tuple[str, int]) -> None:
        self._reply(addr)
        self.mav.command_ack_send(command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())
        self._reply(None)

    def _command(self, msg: Any, addr: tuple[str, int], now: float) -> None:
        cmd = int(msg.command)
        self.commands[cmd] += 1
        m = self.model
        p = [msg.param1, msg.param2, msg.param3, msg.param4]
        p7 = msg.param7 if msg.get_type() == "COMMAND_LONG" else msg.z
        name = (
            mavlink.enums["MAV_CMD"][cmd].name.removeprefix("MAV_CMD_")
            if cmd in mavlink.enums["MAV_CMD"]
            else str(cmd)
        )
        cause = self._cause(name, msg, addr)
        if cmd == 400:  # COMPONENT_ARM_DISARM
            arm = round(p[0]) if math.isfinite(p[0]) else -1
            if arm not in (0, 1):
                if m.px4:
                    return  # PX4: "Unsupported ARM_DISARM param", no ACK
                result = _FAILED
            else:
                result = m.command_arm(
                    arm == 1, round(p[1]) == 21196 if math.isfinite(p[1]) else False, now, cause
                )
        elif cmd == 176:  # DO_SET_MODE
            result = self._mode_command(int(p[0]), p[1], p[2], msg, now, cause)
        elif cmd == 22:
            result = m.command_takeoff(p7, now, cause)
        elif cmd == 21:
            result = m.command_land(now, cause)
        elif cmd == 20:
            result = m.command_return(now, cause)
        elif cmd == 511:  # SET_MESSAGE_INTERVAL
            result = self._set_interval(int(p[0]), p[1])
        elif cmd in (512, 410, 520):  # REQUEST_MESSAGE, GET_HOME_POSITION, REQUEST_AUTOPILOT_CAPABILITIES
            wanted = int(p[0]) if cmd == 512 else (242 if cmd == 410 else 148)
            result = self._send_requested(wanted, addr, now)
        else:
            result = UNSUPPORTED
        self._ack(cmd, result, msg, addr)

    def _mode_command(self, base: int, custom: float, sub: float, msg: Any, now: float, cause: str) -> int:
        if not base & 1:  # MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            return UNSUPPORTED if self.model.px4 else _FAILED
        if self.model.px4:
            main = int(round(custom))
            name = PX4_MODES.get((main, int(round(sub)) if main == 4 else 0))
            if name is None:
                return UNSUPPORTED
        else:
            name = COPTER_MODES.get(int(round(custom)))
            if name is None:
                return _FAILED
        return self.model.command_mode(name, now, cause, from_gcs=msg.get_srcComponent() == 190)

    def _set_mode_message(self, msg: Any, addr: tuple[str, int], now: float) -> None:
        self.commands[11] += 1
        cause = self._cause("SET_MODE", msg, addr)
        custom = int(msg.custom_mode)
        sub = (custom >> 24) & 0xFF
        value = ((custom >> 16) & 0xFF) if self.model.px4 else custom
        result = self._mode_command(int(msg.base_mode) | 1, value, sub, msg, now, cause)
        self._ack(176 if self.model.px4 else 11, result, msg, addr)

    def _set_interval(self, msg_id: int, interval_us: float) -> int:
        if msg_id not in self._intervals:
            return _DENIED
        if interval_us == 0:
            self._intervals[msg_id] = self._defaults[msg_id]
        else:
            self._intervals[msg_id] = -1.0 if interval_us < 0 else interval_us / 1e6
        self._next[msg_id] = 0.0
        return _ACCEPTED

    def _send_requested(self, msg_id: int, addr: tuple[str, int], now: float) -> int:
        if msg_id == 148:
            self._reply(addr)
            tm.send_autopilot_version(self.mav, self.model, self.system_id)
            self._reply(None)
            return _ACCEPTED
        if msg_id == 242 and not self.model.position_valid(now):
            return _DENIED  # no home yet
        if msg_id not in self._intervals or msg_id == 33 and self.model.estimator.aiding != "gnss":
            return _DENIED
        self._reply(addr)
        self._emit(msg_id, now)
        self._reply(None)
        return _ACCEPTED

    # ------------------------------------------------------------------------------------ streams

    def _stream(self, now: float) -> None:
        for msg_id, interval in self._intervals.items():
            if interval > 0 and now >= self._next[msg_id]:
                self._next[msg_id] = now + interval
                if msg_id == 242 and not self.model.position_valid(now):
                    continue
                try:
                    self._emit(msg_id, now)
                except Exception as exc:  # noqa: BLE001 - one bad message must not stop the others
                    self._count_error(f"emit {msg_id}", exc)
        self.param_server.pump()
        m = self.model
        while m.texts:
            severity, text = m.texts.pop(0)
            self._chunk_id = self._chunk_id % 65535 + 1
            tm.send_statustext(self.mav, severity, text, self._chunk_id)
            self.texts_sent.append(text)
        fresh = m.changes_total - self._reported_changes
        for change in m.changes[len(m.changes) - min(fresh, len(m.changes)) :]:
            print(f"fake vehicle sysid {self.system_id}: {change.t:7.2f} s {change.kind} {change.old} -> "
                  f"{change.new} ({change.cause})", file=sys.stderr, flush=True)  # fmt: skip
        self._reported_changes = m.changes_total

    def _emit(self, msg_id: int, now: float) -> None:
        m = self.model
        if msg_id == 0:
            tm.send_heartbeat(self.mav, m)
        elif msg_id == 1:
            tm.send_sys_status(self.mav, m, now)
        elif msg_id == 245:
            tm.send_extended_sys_state(self.mav, m)
        elif msg_id == 147:
            tm.send_battery_status(self.mav, m)
        elif msg_id == 242:
            tm.send_home_position(self.mav, m)
        elif msg_id == 32:
            noise = tuple(self._rng.gauss(0.0, self.noise) for _ in range(3))
            tm.send_local_position(self.mav, m, now, noise)  # type: ignore[arg-type]
        elif msg_id == 30:
            tm.send_attitude(self.mav, m, now, self._rng.gauss(0.0, self.noise / 2.0))
        elif msg_id == 33:
            tm.send_global_position(self.mav, m, now)
