"""The fake vehicle itself: kinematics, modes, arming, failsafes, battery and estimate, without any socket.

:class:`VehicleModel` is driven by the protocol side (:mod:`.protocol`) with the time passed in: commands
return their ``MAV_RESULT``, setpoints and vision poses are handed over, :meth:`VehicleModel.step`
advances it. It runs as PX4 (``autopilot = "px4"``) or ArduCopter (``"ardupilot"``); its mode is the
autopilot's own mode name (``"OFFBOARD"``, ``"AUTO.LAND"``; ``"GUIDED"``, ``"LAND"``), and what the mode
does is one of five behaviours: fly the offboard / guided velocity, take off, land, return, hold.

Every mode and arming change is a :class:`Change` with its cause (the command, its sender and address; or
the failsafe and its parameters; or the autopilot itself, e.g. "takeoff complete"), kept in
:attr:`VehicleModel.changes`. Every failsafe also queues a STATUSTEXT in :attr:`VehicleModel.texts`.

The rules, from PX4's and ArduPilot's sources (the shared notes' sections 1, 4, 6, 7):

- PX4 OFFBOARD: while disarmed any mode change is accepted; armed, OFFBOARD is accepted when the offboard
  signal is present: the newest setpoint (frame LOCAL_NED or BODY_NED, something not ignored) is younger
  than COM_OF_LOSS_T, and the local velocity (position) estimate is valid if velocity (position) is set.
  One fresh setpoint is enough: no onset delay. Arming in OFFBOARD needs the signal too. Signal lost while
  armed in OFFBOARD: the COM_OBL_RC_ACT action (0 Position, 1 Altitude, 2 Stabilized, 3 Return, 4 Land,
  5 Hold, 6 Terminate, 7 Disarm), OFFBOARD does not resume by itself.
- ArduCopter GUIDED: no stream needed; lifts off only on NAV_TAKEOFF (GUIDED, armed, landed); velocity
  setpoints older than GUID_TIMEOUT stop it (it holds, stays in GUIDED).
- Disarm in the air is refused unless forced (param2 21196); a forced disarm stops the motors: it falls.
- Battery (PX4): BAT_LOW_THR / BAT_CRIT_THR / BAT_EMERGEN_THR on the remaining charge, a text at each,
  COM_LOW_BAT_ACT 2 lands at critical, 3 returns at critical and lands at emergency. ArduCopter:
  BATT_LOW_VOLT / BATT_CRT_VOLT (and the mAh limits when set), BATT_FS_LOW_ACT / BATT_FS_CRT_ACT 1 land,
  2 RTL.

Simplifications: no attitude (it never tilts), position setpoints are not flown (velocity only), RTL flies
home at the height it has and lands there, battery and failsafe actions are immediate (no
COM_FAIL_ACT_T hold first).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

from .battery import Battery
from .estimator import Estimator
from .failsafe import CRITICAL, WARNING, FailsafeRules
from .lag import VelocityLag
from .params import ParamTable

__all__ = ["FORCE_DISARM", "Change", "VehicleModel"]

ACCEPTED, TEMPORARILY_REJECTED, DENIED, UNSUPPORTED, FAILED = 0, 1, 2, 3, 4
ON_GROUND, IN_AIR, TAKEOFF, LANDING = 1, 2, 3, 4
FORCE_DISARM = 21196  # MAV_CMD_COMPONENT_ARM_DISARM param2: disarm even in the air
GRAVITY = 9.81
#: Frames a velocity setpoint may use: PX4 LOCAL_NED 1, BODY_NED 8; ArduCopter also 7 and 9.
PX4_FRAMES, COPTER_FRAMES = (1, 8), (1, 7, 8, 9)
_BODY_FRAMES = (8, 9)

_BEHAVIOUR = {
    "OFFBOARD": "offboard", "AUTO.TAKEOFF": "takeoff", "AUTO.LAND": "land", "AUTO.RTL": "rtl",
    "GUIDED": "offboard", "LAND": "land", "RTL": "rtl", "SMART_RTL": "rtl",
}  # fmt: skip
_NEEDS_POSITION = {
    "OFFBOARD", "POSCTL", "AUTO.LOITER", "AUTO.TAKEOFF", "AUTO.MISSION", "AUTO.RTL",
    "GUIDED", "LOITER", "POSHOLD", "AUTO", "RTL", "SMART_RTL", "BRAKE", "CIRCLE",
}  # fmt: skip
_COPTER_ARMABLE = {"STABILIZE", "ACRO", "ALT_HOLD", "GUIDED", "LOITER", "POSHOLD"}


@dataclass(frozen=True)
class Change:
    """One mode or arming change: when (s since the vehicle started), what, and what caused it."""

    t: float
    kind: str  # "mode" | "armed"
    old: str
    new: str
    cause: str

    def as_dict(self) -> dict[str, Any]:
        return {**asdict(self), "t": round(self.t, 3)}


class VehicleModel(FailsafeRules):
    """One fake vehicle's state and rules (see the module docstring). All times are ``time.monotonic()`` s.

    Parameters
    ----------
    autopilot : str
        ``"px4"`` or ``"ardupilot"``.
    ned_pose : (north, east, yaw)
        Where it stands (on the ground, z = 0), NED m and rad.
    params : ParamTable
        Its parameters (read live: a PARAM_SET takes effect at once).
    now : float
        Its start time.
    lag, estimator, battery
        Its velocity response, estimate and pack.
    failsafe_at : float, optional
        s after lift-off at which it fails safe by itself (lands, with a text), for tests.
    """

    def __init__(
        self,
        autopilot: str,
        ned_pose: tuple[float, float, float],
        params: ParamTable,
        now: float,
        *,
        lag: VelocityLag | None = None,
        estimator: Estimator | None = None,
        battery: Battery | None = None,
        failsafe_at: float | None = None,
    ) -> None:
        if autopilot not in ("px4", "ardupilot"):
            raise ValueError(f"autopilot must be 'px4' or 'ardupilot', got {autopilot!r}")
        self.px4 = autopilot == "px4"
        self.params = params
        self.lag = lag or VelocityLag()
        self.estimator = estimator or Estimator()
        self.battery = battery or Battery()
        self.failsafe_at = failsafe_at
        self.t0 = now
        n, e, yaw = ned_pose
        self.home = (n, e, 0.0)
        self.pos = [n, e, 0.0]
        self.vel = [0.0, 0.0, 0.0]
        self.yaw, self.yaw_rate = yaw, 0.0
        self.armed, self.landed = False, True
        self.mode = "AUTO.LOITER" if self.px4 else "STABILIZE"
        self.target = (0.0, 0.0, 0.0, 0.0)  # offboard / guided: v_north, v_east, v_down, yaw rate (estimate)
        self.takeoff_altitude = 0.0
        self.guided_climb = False  # ArduCopter: GUIDED's takeoff is climbing
        self.guided_stopped = False
        self.last_setpoint = -math.inf
        self.setpoint_flags = (False, False)  # (position, velocity) set in the newest setpoint
        self.setpoints = 0
        self.landed_since = now
        self.armed_at = -math.inf
        self.liftoff_at: float | None = None
        self.in_failsafe = False
        self.failsafes = 0
        self.battery_level = 0  # 0 ok, 1 low, 2 critical, 3 emergency (highest reported)
        self.changes: list[Change] = []  # the newest 200
        self.changes_total = 0
        self.texts: list[tuple[int, str]] = []
        self.max_moved = 0.0
        self._demanded: str | None = None

    # ------------------------------------------------------------------------------------- reading

    def param(self, name: str) -> float:
        return self.params.get(name)

    @property
    def behaviour(self) -> str:
        """What the mode does now: offboard, takeoff, land, rtl or hold."""
        if self.mode == "GUIDED" and self.guided_climb:
            return "takeoff"
        return _BEHAVIOUR.get(self.mode, "hold")

    @property
    def landed_state(self) -> int:
        """EXTENDED_SYS_STATE's MAV_LANDED_STATE: ON_GROUND, TAKEOFF, IN_AIR or LANDING."""
        if self.landed:
            return ON_GROUND
        behaviour = self.behaviour
        if behaviour == "takeoff":
            return TAKEOFF
        if behaviour == "land" or (behaviour == "rtl" and self._home_distance() < 0.1):
            return LANDING
        return IN_AIR

    def position_valid(self, now: float) -> bool:
        return self.estimator.valid(now)

    def offboard_signal(self, now: float) -> bool:
        """PX4's offboard signal: a fresh setpoint, and a valid estimate for what it sets."""
        if now - self.last_setpoint >= self.param("COM_OF_LOSS_T"):
            return False
        needs_estimate = self.setpoint_flags[0] or self.setpoint_flags[1]
        return not needs_estimate or self.position_valid(now)

    def prearm_problem(self, now: float) -> str | None:
        """Why arming is refused in the present mode now (None: it may arm); SYS_STATUS's PREARM_CHECK."""
        if self.mode in _NEEDS_POSITION and not self.position_valid(now):
            return "local position invalid" if self.px4 else "Need Position Estimate"
        if self.px4 and self.mode == "OFFBOARD" and not self.offboard_signal(now):
            return "No offboard signal"
        if not self.px4 and self.mode not in _COPTER_ARMABLE:
            return "Mode not armable"
        if self._battery_level_now() >= 2:
            return "battery critical" if self.px4 else "Battery below critical"
        return None

    def estimate(self) -> tuple[list[float], list[float]]:
        """Its own (reported) position and velocity, NED."""
        b, bv = self.estimator.bias, self.estimator.bias_velocity
        return [p + d for p, d in zip(self.pos, b, strict=True)], [
            v + d for v, d in zip(self.vel, bv, strict=True)
        ]

    # ------------------------------------------------------------------------------------ commands

    def command_arm(self, arm: bool, force: bool, now: float, cause: str) -> int:
        """MAV_CMD_COMPONENT_ARM_DISARM."""
        refused = TEMPORARILY_REJECTED if self.px4 else FAILED
        if arm:
            if self.armed:
                return ACCEPTED
            problem = self.prearm_problem(now)
            if problem is not None:
                self._text(CRITICAL, f"Arming denied: {problem}" if self.px4 else f"PreArm: {problem}")
                return refused
            self._set_armed(True, now, cause)
            return ACCEPTED
        if not self.armed:
            return ACCEPTED
        if not self.landed and not force:
            self._text(CRITICAL, "Disarming denied: not landed" if self.px4 else "Disarm: vehicle is flying")
            return refused
        self._set_armed(False, now, cause + (" (forced)" if force else ""))
        return ACCEPTED

    def command_mode(self, mode: str, now: float, cause: str, *, from_gcs: bool = False) -> int:
        """A mode change (DO_SET_MODE / SET_MODE), ``mode`` the autopilot's name."""
        if mode == self.mode:
            return ACCEPTED
        if self.armed:
            if mode in _NEEDS_POSITION and not self.position_valid(now):
                return self._refuse_mode(mode, from_gcs)
            if self.px4 and mode == "OFFBOARD" and not self.offboard_signal(now):
                return self._refuse_mode(mode, from_gcs)
        if mode == "AUTO.TAKEOFF":
            self.takeoff_altitude = self.param("MIS_TAKEOFF_ALT")
        self._set_mode(mode, now, cause)
        return ACCEPTED

    def command_takeoff(self, altitude: float, now: float, cause: str) -> int:
        """MAV_CMD_NAV_TAKEOFF, ``altitude`` param7 (NaN: PX4 takes MIS_TAKEOFF_ALT; the fake reads a finite
        one as m above its start, where a real PX4 reads AMSL)."""
        if self.px4:
            if self.armed and not self.position_valid(now):
                return TEMPORARILY_REJECTED
            ok = math.isfinite(altitude) and altitude > 0.0
            self.takeoff_altitude = float(altitude) if ok else self.param("MIS_TAKEOFF_ALT")
            self._set_mode("AUTO.TAKEOFF", now, cause)
            return ACCEPTED
        if (
            self.mode != "GUIDED"
            or not self.armed
            or not self.landed
            or not math.isfinite(altitude)
            or altitude <= 0
        ):
            return FAILED
        self.takeoff_altitude, self.guided_climb = float(altitude), True
        self._note(now, "mode", "GUIDED", "GUIDED (takeoff)", cause)
        return ACCEPTED

    def command_land(self, now: float, cause: str) -> int:
        """MAV_CMD_NAV_LAND."""
        self._set_mode("AUTO.LAND" if self.px4 else "LAND", now, cause)
        return ACCEPTED

    def command_return(self, now: float, cause: str) -> int:
        """MAV_CMD_NAV_RETURN_TO_LAUNCH."""
        return self.command_mode("AUTO.RTL" if self.px4 else "RTL", now, cause)

    def setpoint(
        self, frame: int, mask: int, v: tuple[float, float, float], yaw_rate: float, now: float
    ) -> bool:
        """SET_POSITION_TARGET_LOCAL_NED; True if it counts as an offboard / guided setpoint."""
        self.setpoints += 1  # every one that arrived, flown or not (the dry-run proof counts them)
        if frame not in (PX4_FRAMES if self.px4 else COPTER_FRAMES):
            return False  # PX4: "coordinate frame unsupported", dropped: it does not keep the stream alive
        position = mask & 0b111 != 0b111
        velocity = mask & 0b111000 == 0 if frame in _BODY_FRAMES and self.px4 else mask & 0b111000 != 0b111000
        acceleration = mask & 0b111000000 != 0b111000000
        if not (position or velocity or acceleration):
            return False
        if not self.px4 and self.mode != "GUIDED":
            return False  # ArduCopter: only in GUIDED
        self.last_setpoint, self.setpoint_flags = now, (position, velocity)
        if self.mode != ("OFFBOARD" if self.px4 else "GUIDED") or self.guided_climb:
            return True
        vx, vy, vz = v if velocity else (0.0, 0.0, 0.0)
        vx, vy, vz = (0.0 if math.isnan(c) else c for c in (vx, vy, vz))
        if frame in _BODY_FRAMES:  # level: the heading is the attitude (PX4 rotates by the attitude)
            c, s = math.cos(self.yaw), math.sin(self.yaw)
            vx, vy = c * vx - s * vy, s * vx + c * vy
        self.target = (vx, vy, vz, 0.0 if mask & 2048 or math.isnan(yaw_rate) else yaw_rate)
        self.guided_stopped = False
        return True

    def vision(self, measured: tuple[float, float, float], now: float) -> bool:
        """A vision / mocap position (NED) for the estimator; True if fused (its parameter says so)."""
        if self.px4:  # EKF2_EV_CTRL bit 0 horizontal position, bit 1 vertical
            bits = int(self.param("EKF2_EV_CTRL"))
            horizontal, vertical = bool(bits & 1), bool(bits & 2)
        else:
            horizontal = int(self.param("EK3_SRC1_POSXY")) == 6
            vertical = int(self.param("EK3_SRC1_POSZ")) == 6
        if not (horizontal or vertical):
            return False
        true = (self.pos[0], self.pos[1], self.pos[2])
        self.estimator.fuse(measured, true, now, (horizontal, horizontal, vertical))
        return True

    def demand_failsafe(self, now: float, reason: str = "triggered on demand") -> None:
        """Fail safe now (lands, with a text), e.g. on SIGUSR2; only armed, as a real failsafe."""
        self._demanded = reason

    # -------------------------------------------------------------------------------------- stepping

    def step(self, now: float, dt: float) -> None:
        """Advance ``dt`` s to ``now``: failsafes, the mode's behaviour, the motion, battery and estimate."""
        if self.armed:
            self._failsafes(now)
        target = self._behaviour_target(now)
        if self.armed and self.landed:
            holds_ground = not self.px4 and self.mode == "GUIDED" and not self.guided_climb
            if target[2] < -0.05 and not holds_ground:  # ArduCopter lifts off only on its takeoff command
                self.landed = False
                self.liftoff_at = now
            else:
                self._auto_disarm(now)
        if self.armed and not self.landed:
            bv = self.estimator.bias_velocity  # it flies its estimate: the truth is off by the bias
            command = tuple(t - b for t, b in zip(target[:3], bv, strict=True))
            self.vel = list(self.lag.step(tuple(self.vel), command, dt))
            (self.yaw_rate,) = self.lag.step((self.yaw_rate,), (target[3],), dt)
        elif not self.landed:  # motors off in the air: it falls
            self.vel[2] += GRAVITY * dt
            self.yaw_rate = 0.0
        if self.landed:
            self.vel, self.yaw_rate = [0.0, 0.0, 0.0], 0.0
        else:
            for i in range(3):
                self.pos[i] += self.vel[i] * dt
            self.yaw = math.remainder(self.yaw + self.yaw_rate * dt, 2.0 * math.pi)
            if self.pos[2] >= 0.0:  # the floor
                self.pos[2] = 0.0
                if self.vel[2] >= 0.0:
                    self.landed, self.landed_since = True, now
                    self.vel, self.yaw_rate = [0.0, 0.0, 0.0], 0.0
                    self.guided_climb = False
        self.battery.step(dt, self.armed, not self.landed)
        self.estimator.step(dt, now, not self.landed)
        self.max_moved = max(
            self.max_moved, math.hypot(self.pos[0] - self.home[0], self.pos[1] - self.home[1])
        )

    # ------------------------------------------------------------------------------------- internals

    def _behaviour_target(self, now: float) -> tuple[float, float, float, float]:
        behaviour = self.behaviour
        if behaviour == "offboard":
            return (0.0, 0.0, 0.0, 0.0) if self.guided_stopped else self.target
        if behaviour == "takeoff":
            speed = self.param("MPC_TKO_SPEED") if self.px4 else self.param("WPNAV_SPEED_UP") / 100.0
            error = self.takeoff_altitude + self.estimate()[0][2]  # altitude - height
            if abs(error) < 0.05 or (self.landed and not self.armed):
                if abs(error) < 0.05 and not self.landed:
                    if self.px4:
                        self._set_mode("AUTO.LOITER", now, "autopilot: takeoff complete")
                    else:
                        self.guided_climb = False
                        self._note(now, "mode", "GUIDED (takeoff)", "GUIDED", "autopilot: takeoff complete")
                return (0.0, 0.0, 0.0, 0.0)
            return (0.0, 0.0, -max(-speed, min(speed, 2.0 * error)), 0.0)
        land_speed = self.param("MPC_LAND_SPEED") if self.px4 else self.param("LAND_SPEED") / 100.0
        if behaviour == "land":
            return (0.0, 0.0, land_speed, 0.0)
        if behaviour == "rtl":
            distance = self._home_distance()
            if distance < 0.1:
                return (0.0, 0.0, land_speed, 0.0)
            cruise = self.param("MPC_XY_CRUISE") if self.px4 else self.param("WPNAV_SPEED") / 100.0
            speed = min(cruise, 1.0, distance)
            est = self.estimate()[0]
            return (
                (self.home[0] - est[0]) / distance * speed,
                (self.home[1] - est[1]) / distance * speed,
                0.0,
                0.0,
            )
        return (0.0, 0.0, 0.0, 0.0)

    def _home_distance(self) -> float:
        est = self.estimate()[0]
        return math.hypot(self.home[0] - est[0], self.home[1] - est[1])

    def _refuse_mode(self, mode: str, from_gcs: bool) -> int:
        if self.px4:
            if from_gcs:  # PX4 tells a ground station (compid 190) why
                self._text(CRITICAL, f"Switching to {mode} is currently not available")
            return TEMPORARILY_REJECTED
        self._text(WARNING, "Flight mode change failed")
        return FAILED

    def _set_mode(self, mode: str, now: float, cause: str) -> None:
        old = self.mode
        self.mode = mode
        self.guided_stopped = False
        if mode in ("OFFBOARD", "GUIDED"):
            self.target = (0.0, 0.0, 0.0, 0.0)
            if not self.px4:  # GUID_TIMEOUT counts from the switch (PX4 grants nothing: it needs the signal)
                self.last_setpoint = max(self.last_setpoint, now)
        if mode != "GUIDED":
            self.guided_climb = False
        if not cause.startswith("failsafe"):
            self.in_failsafe = False
        self.landed_since = now
        if old != mode:
            self._note(now, "mode", old, mode, cause)

    def _set_armed(self, armed: bool, now: float, cause: str) -> None:
        if armed == self.armed:
            return
        self.armed = armed
        if armed:
            self.armed_at, self.liftoff_at, self.landed_since = now, None, now
            self.battery_level = 0
        else:
            self.in_failsafe = False
            self.guided_climb = False
        self._note(now, "armed", str(not armed).lower(), str(armed).lower(), cause)

    def _note(self, now: float, kind: str, old: str, new: str, cause: str) -> None:
        self.changes.append(Change(now - self.t0, kind, old, new, cause))
        self.changes_total += 1
        del self.changes[:-200]

    def _text(self, severity: int, text: str) -> None:
        self.texts.append((severity, text))
