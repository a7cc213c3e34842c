"""What the supervisor reads in each vehicle's own reports: anything the vehicle did that the supervisor did
not command. Pure: no clock of its own (the caller passes ``now``), no sink; it gets
:class:`~swarm_runtime.hardware.base.VehicleStatus` and :class:`~swarm_runtime.hardware.base.SendStats`
values and the supervisor's own state of each drone.

What counts as the vehicle's own decision (a *loss*: the drone leaves the run and the supervisor sends it
nothing more, the vehicle or a pilot has it):

* once the vehicle has been seen in the sink's mode and armed (PX4 OFFBOARD, ArduPilot GUIDED) while the
  supervisor flies it, leaving that mode (a pilot's switch to POSCTL or LAND from another ground station, an
  offboard-loss failsafe) or disarming;
* once seen in the air, a landed state of ``on_ground`` or ``landing``;
* a failsafe / warning text (``STATUSTEXT`` of severity WARNING or worse) that arrived after the takeoff
  began;
* while the supervisor lands it, a second change of mode (the vehicle took its landing, say AUTO.LAND, and
  then something else took the vehicle, say a pilot's POSCTL).

What the supervisor answers by landing the drone (it still commands it):

* the battery under ``battery_land`` (V per cell, or percent);
* (run only) its height farther than ``height_band`` from ``takeoff_altitude`` for longer than
  ``height_band_time``;
* a run of ``send_fail_limit`` failed setpoint sends in a row (the sink counts them below pymavlink).

Before takeoff (preflight) an armed vehicle, a low battery or a run of failed sends keeps the flight from
starting (a preflight fault, with a ``vehicle`` event the first time it is seen).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

from swarm_runtime.hardware.base import SendStats, SupervisorLimits, VehicleStatus

__all__ = ["Finding", "VehicleWatch"]

#: What a finding asks of the supervisor: the drone leaves the run on its own (``lost``) or is landed.
OUTCOMES = ("lost", "land")


@dataclass(frozen=True)
class Finding:
    """One thing seen in a vehicle's reports.

    Attributes
    ----------
    drone : int
    outcome : str
        ``"lost"`` (the vehicle decided for itself: leave it alone) or ``"land"`` (land it).
    reason : str
        What was seen, with the figures (``"mode OFFBOARD -> AUTO.LAND, reported 0.02 s ago"``).
    event : bool
        Whether it is a ``vehicle`` event (something the vehicle did or reported); False for a battery
        under the limit, which is the supervisor's own ``land`` decision.
    """

    drone: int
    outcome: str
    reason: str
    event: bool = True


@dataclass
class _Memory:
    flown: bool = False  # seen in the sink's mode and armed while the supervisor flew it
    mode: str | None = None  # the mode it was flown in
    in_air: bool = False
    out_of_band_since: float | None = None
    land_mode: str | None = None  # the first mode seen after the supervisor began landing it
    preflight_said: str = ""


class VehicleWatch:
    """The vehicle-report checks of one flight (one memory per drone).

    Parameters
    ----------
    drone_ids : iterable of int
    limits : SupervisorLimits
        ``battery_land``, ``height_band``, ``height_band_time``, ``send_fail_limit`` and
        ``takeoff_altitude`` are used.
    """

    def __init__(self, drone_ids: Iterable[int], limits: SupervisorLimits) -> None:
        self.limits = limits
        self._mem = {int(i): _Memory() for i in drone_ids}
        self._takeoff_at: float | None = None

    def takeoff_began(self, now: float) -> None:
        """The takeoff starts now: failsafe texts older than this are history."""
        self._takeoff_at = now

    def preflight(
        self, vehicles: Mapping[int, VehicleStatus], sends: Mapping[int, SendStats]
    ) -> tuple[dict[int, str], list[Finding]]:
        """Preflight faults per drone (the flight may not start), and the ``vehicle`` events to publish
        (each fault the first time it is seen)."""
        faults: dict[int, str] = {}
        events: list[Finding] = []
        for i, mem in self._mem.items():
            why = []
            st = vehicles.get(i)
            if st is not None:
                if st.armed:
                    why.append(f"armed before takeoff (mode {st.mode})")
                low = self.limits.battery_land.breached(st.battery_v_per_cell, st.battery_pct)
                if low is not None:
                    why.append(low)
            failed = self._send_run(sends.get(i))
            if failed is not None:
                why.append(failed)
            said = "; ".join(why)
            if said:
                faults[i] = said
                if said != mem.preflight_said:
                    events.append(Finding(i, "land", said))
            mem.preflight_said = said
        return faults, events

    def check(
        self,
        now: float,
        phase: str,
        states: Mapping[int, str],
        vehicles: Mapping[int, VehicleStatus],
        sends: Mapping[int, SendStats],
        heights: Mapping[int, float],
    ) -> list[Finding]:
        """The findings of this tick for the drones in the air (states ``flying`` / ``hovering``) or being
        landed (``landing``), in phases ``takeoff``, ``run`` and ``land``; at most one per drone."""
        out: list[Finding] = []
        lim = self.limits
        for i, mem in self._mem.items():
            state = states.get(i)
            st = vehicles.get(i)
            if state == "landing":
                if st is not None:
                    finding = self._while_landing(i, mem, st, now)
                    if finding is not None:
                        out.append(finding)
                continue
            if state not in ("flying", "hovering"):
                continue
            finding = None
            if st is not None:
                finding = self._own_decision(i, mem, st, now)
                if finding is None:
                    low = lim.battery_land.breached(st.battery_v_per_cell, st.battery_pct)
                    if low is not None:
                        finding = Finding(i, "land", low, event=False)
            if finding is None:
                failed = self._send_run(sends.get(i))
                if failed is not None:
                    finding = Finding(i, "land", failed)
            if finding is None and phase == "run":
                finding = self._height(i, mem, heights.get(i, math.nan), now)
            if finding is not None:
                out.append(finding)
        return out

    # ------------------------------------------------------------------------------------------ rules

    def _own_decision(self, i: int, mem: _Memory, st: VehicleStatus, now: float) -> Finding | None:
        ago = "" if st.mode_stamp is None else f", reported {max(0.0, now - st.mode_stamp):.2f} s ago"
        if st.offboard and st.armed and not mem.flown:
            mem.flown, mem.mode = True, st.mode
        if st.landed in ("in_air", "takeoff"):
            mem.in_air = True
        if mem.flown:
            if st.offboard is False:
                return Finding(i, "lost", f"mode {mem.mode} -> {st.mode} (not commanded){ago}")
            if st.armed is False:
                return Finding(i, "lost", f"disarmed in mode {st.mode} (not commanded){ago}")
        if mem.in_air and st.landed in ("on_ground", "landing"):
            return Finding(i, "lost", f"landed state {st.landed} (no landing was commanded)")
        if (
            st.failsafe is not None
            and st.failsafe_stamp is not None
            and self._takeoff_at is not None
            and st.failsafe_stamp >= self._takeoff_at
        ):
            return Finding(
                i, "lost", f"failsafe text {st.failsafe!r}, {max(0.0, now - st.failsafe_stamp):.2f} s ago"
            )
        return None

    def _while_landing(self, i: int, mem: _Memory, st: VehicleStatus, now: float) -> Finding | None:
        if st.mode is None or st.offboard or not st.armed:
            return None
        if mem.land_mode is None:
            mem.land_mode = st.mode  # the vehicle took the landing (AUTO.LAND, LAND...)
            return None
        if st.mode != mem.land_mode:
            ago = "" if st.mode_stamp is None else f", reported {max(0.0, now - st.mode_stamp):.2f} s ago"
            return Finding(i, "lost", f"mode {mem.land_mode} -> {st.mode} while landing (not commanded){ago}")
        return None

    def _send_run(self, stats: SendStats | None) -> str | None:
        limit = self.limits.send_fail_limit
        if stats is None or stats.consecutive_failed < limit:
            return None
        why = ", ".join(f"{reason} x{n}" for reason, n in sorted(stats.failures.items())) or "unknown"
        return f"{stats.consecutive_failed} setpoint sends in a row failed (send_fail_limit {limit}; {why})"

    def _height(self, i: int, mem: _Memory, z: float, now: float) -> Finding | None:
        lim = self.limits
        if not math.isfinite(z) or abs(z - lim.takeoff_altitude) <= lim.height_band:
            mem.out_of_band_since = None
            return None
        if mem.out_of_band_since is None:
            mem.out_of_band_since = now
        if now - mem.out_of_band_since < lim.height_band_time:
            return None
        return Finding(
            i,
            "land",
            f"height {z:.2f} m, more than height_band {lim.height_band:g} m from {lim.takeoff_altitude:g} m "
            f"for {now - mem.out_of_band_since:.2f} s",
        )
