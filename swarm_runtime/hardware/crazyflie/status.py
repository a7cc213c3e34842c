"""What a Crazyflie says about itself, decoded: its supervisor bits and battery into a
:class:`~swarm_runtime.hardware.base.VehicleStatus`. Pure: no cflib, no clock of its own (the caller
passes ``now``), so that every rule here is tested without a radio.

The Crazyflie sink (:mod:`swarm_runtime.hardware.crazyflie`) streams one log block per drone (:data:`STATUS_VARIABLES`, every
:data:`STATUS_PERIOD_MS`) and feeds each report to that drone's :class:`CrazyflieStatus`.

Sources (read December 2026): the bit positions of ``supervisor.info`` are cflib 0.1.34's
``cflib/crazyflie/supervisor.py`` (``BIT_CAN_BE_ARMED`` ... ``BIT_HL_CONTROL_DISABLED``), the same as the
firmware's ``src/modules/src/supervisor.c``; ``pm.state`` values are the firmware's ``pm.h`` (0 battery,
1 charging, 2 charged, 3 low power, 4 shut down); ``pm.vbat`` is the battery voltage in V (the Crazyflie
flies a 1S LiPo: one cell).
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

from ..base import CommandAck, VehicleStatus

__all__ = [
    "BIT_CAN_BE_ARMED",
    "BIT_CAN_FLY",
    "BIT_IS_ARMED",
    "BIT_IS_CRASHED",
    "BIT_IS_FLYING",
    "BIT_IS_LOCKED",
    "BIT_IS_TUMBLED",
    "CRAZYFLIE_MODES",
    "LIPO_CURVE",
    "PM_STATES",
    "STATUS_PERIOD_MS",
    "STATUS_VARIABLES",
    "AckWatch",
    "CrazyflieStatus",
    "SupervisorBits",
    "battery_percent",
]

# supervisor.info bit positions (cflib/crazyflie/supervisor.py; firmware supervisor.c)
BIT_CAN_BE_ARMED = 0
BIT_IS_ARMED = 1
BIT_IS_AUTO_ARMED = 2
BIT_CAN_FLY = 3
BIT_IS_FLYING = 4
BIT_IS_TUMBLED = 5
BIT_IS_LOCKED = 6
BIT_IS_CRASHED = 7
BIT_HL_CONTROL_ACTIVE = 8

#: pm.state values (firmware pm.h).
PM_STATES = {0: "battery", 1: "charging", 2: "charged", 3: "low power", 4: "shut down"}

#: The status log block: (variable, cflib fetch type). 7 bytes of the 26 a log packet holds.
STATUS_VARIABLES = (("supervisor.info", "uint16_t"), ("pm.vbat", "float"), ("pm.state", "int8_t"))
#: The status log block's period, ms (10 Hz: a report is never more than 0.1 s old while the link
#: answers, well inside the half second within which a change must be seen).
STATUS_PERIOD_MS = 100

#: The modes a Crazyflie's status can show, worst first (:attr:`SupervisorBits.mode`).
CRAZYFLIE_MODES = ("crashed", "locked", "tumbled", "flying", "armed", "ready", "not ready")

#: Resting voltage (V) -> remaining charge (%) of one LiPo cell, the usual discharge curve of a 1S LiPo
#: at rest (no load). Under thrust a Crazyflie's battery sags by a few tenths of a volt, so in flight
#: the percentage reads low: that errs on the safe side for a low-battery landing.
LIPO_CURVE = (
    (3.27, 0.0),
    (3.61, 5.0),
    (3.69, 10.0),
    (3.71, 15.0),
    (3.73, 20.0),
    (3.75, 25.0),
    (3.77, 30.0),
    (3.79, 35.0),
    (3.80, 40.0),
    (3.82, 45.0),
    (3.84, 50.0),
    (3.85, 55.0),
    (3.87, 60.0),
    (3.91, 65.0),
    (3.95, 70.0),
    (3.98, 75.0),
    (4.02, 80.0),
    (4.08, 85.0),
    (4.11, 90.0),
    (4.15, 95.0),
    (4.20, 100.0),
)
_CURVE_V = [v for v, _ in LIPO_CURVE]


def battery_percent(volts_per_cell: float) -> float:
    """Remaining charge of one LiPo cell at ``volts_per_cell`` V, percent (0-100), linear between the
    points of :data:`LIPO_CURVE` and clamped at its ends; ``nan`` for a non-finite voltage."""
    v = float(volts_per_cell)
    if not math.isfinite(v):
        return math.nan
    if v <= _CURVE_V[0]:
        return 0.0
    if v >= _CURVE_V[-1]:
        return 100.0
    k = bisect.bisect_right(_CURVE_V, v)
    (v0, p0), (v1, p1) = LIPO_CURVE[k - 1], LIPO_CURVE[k]
    return p0 + (p1 - p0) * (v - v0) / (v1 - v0)


@dataclass(frozen=True)
class SupervisorBits:
    """The firmware supervisor's ``supervisor.info`` bitfield, by name."""

    value: int

    def bit(self, position: int) -> bool:
        return bool((self.value >> position) & 1)

    @property
    def can_fly(self) -> bool:
        return self.bit(BIT_CAN_FLY)

    @property
    def auto_armed(self) -> bool:
        return self.bit(BIT_IS_AUTO_ARMED)

    @property
    def armed(self) -> bool:
        """The firmware's is-armed bit, except on the ground with auto-arming configured: the firmware then
        arms by itself whenever it can fly, and nothing spins until a setpoint or a takeoff, so on the
        ground it counts as disarmed (a ground station's "armed before takeoff" is a fault)."""
        if self.auto_armed and not self.flying:
            return False
        return self.bit(BIT_IS_ARMED)

    @property
    def flying(self) -> bool:
        return self.bit(BIT_IS_FLYING)

    @property
    def tumbled(self) -> bool:
        return self.bit(BIT_IS_TUMBLED)

    @property
    def locked(self) -> bool:
        return self.bit(BIT_IS_LOCKED)

    @property
    def crashed(self) -> bool:
        return self.bit(BIT_IS_CRASHED)

    @property
    def mode(self) -> str:
        """The worst state the bits show, one of :data:`CRAZYFLIE_MODES`: crashed, locked (the firmware
        stopped the motors: watchdog or emergency stop; restart needed), tumbled, flying, armed, ready
        (can fly), not ready."""
        for name, on in (
            ("crashed", self.crashed),
            ("locked", self.locked),
            ("tumbled", self.tumbled),
            ("flying", self.flying),
            ("armed", self.armed),
            ("ready", self.can_fly),
        ):
            if on:
                return name
        return "not ready"

    @property
    def failsafe(self) -> str | None:
        """What the bits say went wrong, in words (None: nothing)."""
        parts = []
        if self.crashed:
            parts.append("crashed")
        if self.locked:
            parts.append("locked (motors stopped by the firmware: watchdog or emergency stop; restart it)")
        if self.tumbled:
            parts.append("tumbled (upside down)")
        return "; ".join(parts) if parts else None

    @property
    def takes_setpoints(self) -> bool:
        """Armed and neither locked, crashed nor tumbled: the drone flies what the sink streams. (The
        Crazyflie has no flight modes of its own to switch to: what it can do unasked is stop.)"""
        return self.armed and not (self.locked or self.crashed or self.tumbled)


class CrazyflieStatus:
    """One drone's status as its log reports arrive (fed from cflib's thread, read from the world's).

    The sink calls :meth:`report` for each log packet and builds :meth:`status` with what only it knows
    (the link's state, whether it asked for a takeoff or a landing).

    Parameters
    ----------
    drone : int
        The scenario's drone id.
    """

    def __init__(self, drone: int) -> None:
        self.drone = drone
        self.stamp = -math.inf  # monotonic time of the newest report
        self.bits: SupervisorBits | None = None
        self.vbat: float | None = None
        self.pm_state: int | None = None
        self.failsafe: str | None = None
        self.failsafe_stamp: float | None = None
        self.bits_stamp: float | None = None  # monotonic time of the newest supervisor.info
        self.reports = 0

    def report(self, now: float, values: dict[str, float]) -> None:
        """One log report: ``values`` by variable name (any of :data:`STATUS_VARIABLES`)."""
        self.stamp = now
        self.reports += 1
        if "supervisor.info" in values:
            self.bits = SupervisorBits(int(values["supervisor.info"]))
            self.bits_stamp = now
        if "pm.vbat" in values:
            v = float(values["pm.vbat"])
            self.vbat = v if math.isfinite(v) and v > 0.0 else None
        if "pm.state" in values:
            self.pm_state = int(values["pm.state"])
        text = self._failsafe_text()
        if text is not None and text != self.failsafe:
            self.failsafe, self.failsafe_stamp = text, now

    def _failsafe_text(self) -> str | None:
        # The supervisor bits only. A low pm.state is not a failsafe: the firmware does not land on it, and
        # a drone the supervisor takes for lost is sent nothing more, which for a Crazyflie in the air ends
        # in its watchdog cutting the motors; a low battery is the supervisor's battery_land to answer.
        return self.bits.failsafe if self.bits is not None else None

    def status(self, *, link_ok: bool, takeoff: bool = False, landing: bool = False) -> VehicleStatus:
        """The :class:`VehicleStatus` of the newest report.

        Parameters
        ----------
        link_ok : bool
            The sink's verdict on the link (open, not lost, answering within its timeout).
        takeoff, landing : bool
            The sink handed the drone to the high-level commander for a takeoff / landing and it has not
            finished: a flying drone is then ``"takeoff"`` / ``"landing"``, else ``"in_air"``.
        """
        bits = self.bits
        landed = None
        if bits is not None:
            if not bits.flying:
                landed = "on_ground"
            elif landing:
                landed = "landing"
            elif takeoff:
                landed = "takeoff"
            else:
                landed = "in_air"
        v = self.vbat
        return VehicleStatus(
            drone=self.drone,
            stamp=self.stamp if math.isfinite(self.stamp) else 0.0,
            mode=bits.mode if bits is not None else None,
            offboard=bits.takes_setpoints if bits is not None else None,
            armed=bits.armed if bits is not None else None,
            landed=landed,
            battery_v_per_cell=v,  # a Crazyflie flies one cell: the pack voltage is the cell's
            battery_pct=battery_percent(v) if v is not None else None,
            failsafe=self.failsafe,
            failsafe_stamp=self.failsafe_stamp,
            link_ok=link_ok,
            battery_v=v,
            mode_stamp=self.bits_stamp,
        )


class AckWatch:
    """What the Crazyflie link confirms of one land or estop (a :class:`CommandAck` once asked).

    A Crazyflie answers no command: what the host can know is that the packet arrived and what the
    drone does next. The radio link retries every uplink packet until the drone's radio acknowledges it,
    in order, and the status reports ride back on those acknowledgements; so a status report received
    at least ``settle`` s after the command (one report period: the packets queued ahead of it have
    gone out by then) over a link that stayed up shows the command arrived. Then:

    - ``"land"``: accepted (delivered; the drone lands on the high-level commander, which never times
      out);
    - ``"estop"``: accepted once a report shows the motors stopped (locked, not armed, or not flying);
      refused if the reports still show it armed, flying and unlocked ``timeout`` s after the command.

    Unanswered: no report after the command within ``timeout`` s, or the link was lost.

    Parameters
    ----------
    drone : int
        The scenario's drone id.
    command : str
        ``"land"`` or ``"estop"``.
    sent : float
        ``time.monotonic()`` of the send.
    timeout : float
        s after which a command not confirmed is given up.
    settle : float
        s after the send before a report counts as an answer.
    """

    def __init__(self, drone: int, command: str, sent: float, *, timeout: float, settle: float) -> None:
        self.drone = drone
        self.command = command
        self.sent = sent
        self.timeout = timeout
        self.settle = settle
        self.tries = 1
        self.result = "pending"
        self.detail = ""
        self.stamp: float | None = None
        self.heard = False  # a report arrived after the command settled

    def resent(self) -> None:
        """The same command sent again (only while it is not yet confirmed: the count of tries)."""
        self.tries += 1

    def _decide(self, result: str, detail: str, now: float) -> None:
        self.result, self.detail, self.stamp = result, detail, now

    def on_report(self, now: float, bits: SupervisorBits | None) -> None:
        """A status report arrived at ``now`` (its supervisor bits, if it carried them)."""
        if self.result != "pending" or now - self.sent < self.settle:
            return
        self.heard = True
        if self.command == "land":
            self._decide("accepted", "delivered: the drone answered after it (high-level landing)", now)
            return
        if bits is None:
            return
        stopped = [w for w, on in (("locked", bits.locked), ("disarmed", not bits.armed),
                                   ("not flying", not bits.flying)) if on]  # fmt: skip
        if stopped:
            self._decide("accepted", f"motors stopped: the drone reports {', '.join(stopped)}", now)

    def check(self, now: float, link_ok: bool) -> None:
        """Give up on a command the link can no longer confirm, or not in time."""
        if self.result != "pending":
            return
        if not link_ok:
            self._decide("unanswered", "the link went down before the drone confirmed it", now)
        elif now - self.sent >= self.timeout:
            if self.command == "estop" and self.heard:
                self._decide(
                    "refused",
                    f"still armed and flying {self.timeout:g} s after the emergency stop",
                    now,
                )
            else:
                self._decide("unanswered", f"no status report within {self.timeout:g} s of it", now)

    def ack(self) -> CommandAck:
        return CommandAck(self.drone, self.command, self.result, self.tries, self.detail, self.stamp)
