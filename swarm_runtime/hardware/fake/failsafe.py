"""The fake vehicle's failsafes and automatic disarming: what it decides by itself, with a text and a cause.

A mixin of :class:`~.model.VehicleModel` (it reads and changes the model's state through the model's own
``_set_mode`` / ``_set_armed`` / ``_text``), kept apart because it is the part a supervisor has to watch:

- on demand (:meth:`~.model.VehicleModel.demand_failsafe`, SIGUSR2) or ``failsafe_at`` s after lift-off:
  land, text "Failsafe activated: triggered";
- PX4 offboard loss: OFFBOARD without the offboard signal, COM_OBL_RC_ACT's action, text "Failsafe
  activated: no offboard signal" (PX4's STATUSTEXT is "Failsafe activated"; the reason is the fake's);
- ArduCopter GUID_TIMEOUT: GUIDED stops and holds (counted, no text, no mode change);
- battery: a text at each new level, and the action of COM_LOW_BAT_ACT (PX4) / BATT_FS_*_ACT (ArduCopter);
- automatic disarm on the ground: PX4 COM_DISARM_LAND after a landing, COM_DISARM_PRFLT when it never
  took off; ArduCopter at once in LAND, DISARM_DELAY otherwise.

Failsafes only act while armed, as PX4's framework.cpp.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from .battery import copter_battery_level, px4_battery_level

if TYPE_CHECKING:
    from .battery import Battery
    from .estimator import Estimator
    from .params import ParamTable

__all__ = ["COPTER_LAND_DISARM", "FailsafeRules"]

EMERGENCY, ALERT, CRITICAL, ERROR, WARNING, NOTICE, INFO = range(7)
#: s on the ground in ArduCopter's LAND before it disarms.
COPTER_LAND_DISARM = 0.5
_PX4_OFFBOARD_LOSS = {
    0: "POSCTL",
    1: "ALTCTL",
    2: "STABILIZED",
    3: "AUTO.RTL",
    4: "AUTO.LAND",
    5: "AUTO.LOITER",
}


class FailsafeRules:
    """The failsafe half of :class:`~.model.VehicleModel`."""

    px4: bool
    params: ParamTable
    battery: Battery
    estimator: Estimator
    mode: str
    armed: bool
    landed: bool
    guided_climb: bool
    guided_stopped: bool
    last_setpoint: float
    landed_since: float
    armed_at: float
    liftoff_at: float | None
    failsafe_at: float | None
    in_failsafe: bool
    failsafes: int
    battery_level: int
    _demanded: str | None

    # provided by VehicleModel
    param: Any
    position_valid: Any
    offboard_signal: Any
    _set_mode: Any
    _set_armed: Any
    _text: Any

    def _auto_disarm(self, now: float) -> None:
        on_ground = now - self.landed_since
        if self.px4:
            if self.liftoff_at is not None and on_ground >= self.param("COM_DISARM_LAND"):
                self._set_armed(False, now, "autopilot: landed (COM_DISARM_LAND)")
            elif self.liftoff_at is None and now - self.armed_at >= self.param("COM_DISARM_PRFLT"):
                self._set_armed(False, now, "autopilot: no takeoff (COM_DISARM_PRFLT)")
            return
        if self.mode == "LAND" and on_ground >= COPTER_LAND_DISARM:
            self._set_armed(False, now, "autopilot: landed in LAND")
        elif on_ground >= self.param("DISARM_DELAY") and now - self.armed_at >= self.param("DISARM_DELAY"):
            self._set_armed(False, now, "autopilot: on the ground (DISARM_DELAY)")

    def _failsafes(self, now: float) -> None:
        if self._demanded is not None and self.liftoff_at is None:
            pass  # a demanded failsafe waits for the flight
        elif self._demanded is not None:
            reason, self._demanded = self._demanded, None
            self._failsafe(now, "LAND", reason)
        elif (
            self.failsafe_at is not None
            and self.liftoff_at is not None
            and now - self.liftoff_at >= self.failsafe_at
        ):
            self.failsafe_at = None
            self._failsafe(
                now, "LAND", "triggered", f"--failsafe-at, {now - self.liftoff_at:.1f} s after lift-off"
            )
        if self.px4 and self.mode == "OFFBOARD" and not self.offboard_signal(now):
            action = int(self.param("COM_OBL_RC_ACT"))
            detail = f"COM_OF_LOSS_T {self.param('COM_OF_LOSS_T'):g} s, COM_OBL_RC_ACT {action}"
            self._failsafe(now, action, "no offboard signal", detail)
        elif (
            not self.px4
            and self.mode == "GUIDED"
            and not (self.guided_climb or self.guided_stopped)
            and now - self.last_setpoint > self.param("GUID_TIMEOUT")
        ):
            self.failsafes += 1  # GUID_TIMEOUT: stop and hold, stay in GUIDED (no text, no mode change)
            self.guided_stopped = True
        self._battery(now)

    def _battery_level_now(self) -> int:
        if self.px4:
            return px4_battery_level(self.battery, self.params)
        return copter_battery_level(self.battery, self.params)

    def _battery(self, now: float) -> None:
        level = self._battery_level_now()
        if level <= self.battery_level:
            return
        self.battery_level = level
        b = self.battery
        if self.px4:
            text = {1: (WARNING, "Low battery level, return advised"),
                    2: (CRITICAL, "Critical battery level, landing advised"),
                    3: (EMERGENCY, "Emergency battery level, land immediately")}[level]  # fmt: skip
            self._text(*text)
            action = int(self.param("COM_LOW_BAT_ACT"))
            if action == 2 and level >= 2 or action == 3 and level == 3:
                self._failsafe(now, "AUTO.LAND", f"battery {'critical' if level == 2 else 'emergency'}")
            elif action == 3 and level == 2:
                self._failsafe(now, "AUTO.RTL", "battery critical")
            return
        kind = "low" if level == 1 else "critical"
        self._text(WARNING, f"Battery 1 is {kind} {b.voltage:.2f}V used {b.consumed_mah:.0f} mAh")
        action = int(self.param("BATT_FS_LOW_ACT" if level == 1 else "BATT_FS_CRT_ACT"))
        if action in (1, 2):
            self._failsafe(now, "LAND" if action == 1 else "RTL", f"battery {kind}")

    def _failsafe(self, now: float, action: int | str, reason: str, detail: str = "") -> None:
        """Run a failsafe action (a mode name, or a COM_OBL_RC_ACT number) with its text and cause."""
        cause = f"failsafe: {reason}" + (f" ({detail})" if detail else "")
        if isinstance(action, int):
            if action in (6, 7):
                self.failsafes += 1
                self._text(
                    CRITICAL, f"Failsafe activated: {reason}: {'Terminate' if action == 6 else 'Disarm'}"
                )
                self._set_armed(False, now, cause)
                return
            action = _PX4_OFFBOARD_LOSS.get(action, "AUTO.LAND")
        if action == "LAND" and self.px4:
            action = "AUTO.LAND"
        if action in ("POSCTL", "AUTO.LOITER", "AUTO.RTL") and not self.position_valid(now):
            action = "ALTCTL" if action == "POSCTL" else "AUTO.LAND"  # PX4's fallbacks without a position
        self.failsafes += 1
        self.in_failsafe = True
        self._text(CRITICAL, f"Failsafe activated: {reason}" if self.px4 else f"Failsafe: {reason}: {action}")
        self._set_mode(action, now, cause)
