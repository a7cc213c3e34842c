"""The safety supervisor of a hardware flight: what each drone is sent each tick, and why. Pure: no Zenoh,
no clock of its own (the caller passes ``now``), no sink.

Phases, in order: ``preflight`` (every drone's pose fresh and inside the room, every link up) ->
``takeoff`` (the sink arms and climbs every drone to ``takeoff_altitude``; the supervisor streams hover,
whose height hold does the climb, and waits until all are within ``altitude_tolerance`` of it, landing
everyone if one is not by ``takeoff_time``) ->
``run`` (the agents' commands are forwarded, checked) -> ``land`` (everyone lands) -> ``done``. A dry run
(nothing is flown) goes from preflight straight to run, and its landings are over at once.

Each drone is in one state: ``landed`` (on the ground), ``hovering`` (in the air, holding position),
``flying`` (in the air, on its agent's commands), ``landing`` or ``stopped`` (motors off).

Rules, checked every tick for each drone in the air (takeoff and run):

* its newest pose is older than ``pose_timeout`` (occluded, source lost), or
* it is farther than ``geofence_margin`` outside the room polygon (``scenario.world.bounds``), or
* its link has been down for ``link_timeout`` (on top of the sink's own ``link_timeout`` without a
  heartbeat: a heartbeat a few ms late, at 1 Hz, is no link loss), or
* (run only) its agent's newest command is older than ``land_after``:

then that drone lands and every other drone in the air hovers for the rest of the flight (the swarm's
guarantees assume every drone follows its controller: with one gone, nobody moves). During takeoff any such
fault lands everyone. In the run a command older than the scenario's ``stale_after`` is replaced by hover
(as the simulator does); a command faster than the speed limits (planar speed above ``max_speed``, or
``cbf.v_max`` when unset, or ``|omega|`` above ``cbf.omega_max``, with the tolerance the simulated world
allows the agents' QP) is never forwarded: the drone hovers that tick and an event says so. An operator
``stop`` lands everyone; ``estop`` stops every motor at once, in any phase.

Each vehicle's own reports (:mod:`.vehicle_watch`) are watched in every phase: a vehicle that leaves the
sink's mode or disarms by itself, lands on its own, sends a failsafe text, is ``lost`` (a ``vehicle``
event; it leaves the run and is sent nothing more: a pilot or its own failsafe has it); a low battery, a
height out of its band, a run of failed sends lands it. In the run phase the others then follow
``on_vehicle_lost`` (``hold``, ``land-all``, ``continue``), as for any drone that leaves the run. An
operator's stop or estop is answered per vehicle (:mod:`.request_acks`): ``ack`` names the drones whose
vehicle acknowledged it, ``nack`` the others and why.

Every decision is an :class:`SupervisorEvent`; :meth:`Supervisor.step` returns them with the per-drone
:class:`Action` of the tick.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field

from swarm_runtime.hardware.base import CommandAck, PoseSample, SendStats, SupervisorLimits, VehicleStatus

from .decision import (
    ACTIONS,
    EVENT_KINDS,
    HOVER,
    NOTHING,
    PHASES,
    REQUESTS,
    STATES,
    Action,
    Command3,
    CommandInput,
    Decision,
    SupervisorEvent,
)
from .geofence import point_outside_distance
from .request_acks import RequestAcks
from .vehicle_watch import Finding, VehicleWatch

__all__ = [
    "ACTIONS",
    "EVENT_KINDS",
    "LANDED_HEIGHT",
    "PHASES",
    "RESEND_S",
    "STATES",
    "Action",
    "Command3",
    "CommandInput",
    "Decision",
    "Supervisor",
    "SupervisorEvent",
    "point_outside_distance",
]

#: A drone lower than this, m, counts as landed.
LANDED_HEIGHT = 0.1
#: Land and estop are re-sent this often, s, while the drone is not down (a command lost on a radio link
#: is sent again; a vehicle already landing ignores it).
RESEND_S = 1.0
#: Relative and absolute tolerance on the speed limits: the agents' QP keeps ``|v| <= v_max`` up to it,
#: the same slack the simulated world allows (``world_server.intake``).
LIMIT_RTOL, LIMIT_ATOL = 1e-6, 1e-9
_DOWN = ("landed", "stopped", "lost")


@dataclass
class _Drone:
    state: str = "landed"
    held: bool = False  # hovers for the rest of the flight (another drone landed)
    link_down_since: float | None = None
    sent_at: float = -math.inf  # when the last land / estop went out
    landing_since: float | None = None
    released: bool = False  # lost: the release has gone to the sink


@dataclass
class Supervisor:
    """The supervisor of one flight.

    Parameters
    ----------
    drone_ids : iterable of int
        The scenario's drones.
    bounds : sequence of (x, y)
        The room polygon (``scenario.world.bounds``), convex.
    limits : SupervisorLimits
        The hardware file's ``[supervisor]`` table.
    v_max, omega_max : float
        The scenario's ``cbf.v_max`` and ``cbf.omega_max``.
    stale_after : float
        The scenario's ``world.stale_after``: an older command is replaced by hover.
    run_duration : float
        How long the run phase lasts, s (the scenario's duration); then everyone lands.
    preflight_timeout : float
        Give up (nothing flies) if preflight has not passed after this long, s.
    land_timeout : float, optional
        A landing not confirmed by a height below :data:`LANDED_HEIGHT` after this long, s, counts as
        over (default ``takeoff_time + 5``).
    dry_run : bool
        Nothing is flown: no takeoff phase, landings are over at once.
    """

    drone_ids: Iterable[int]
    bounds: Sequence[tuple[float, float]]
    limits: SupervisorLimits
    v_max: float
    omega_max: float
    stale_after: float
    run_duration: float
    preflight_timeout: float = 10.0
    land_timeout: float | None = None
    dry_run: bool = False
    phase: str = field(default="preflight", init=False)
    ids: tuple[int, ...] = field(default=(), init=False)

    def __post_init__(self) -> None:
        self.ids = tuple(int(i) for i in self.drone_ids)
        self.bounds = tuple((float(x), float(y)) for x, y in self.bounds)
        speed = self.limits.max_speed if self.limits.max_speed is not None else self.v_max
        self.speed_limit = speed * (1.0 + LIMIT_RTOL) + LIMIT_ATOL
        self.omega_limit = self.omega_max * (1.0 + LIMIT_RTOL) + LIMIT_ATOL
        if self.land_timeout is None:
            self.land_timeout = self.limits.takeoff_time + 5.0
        self.drones = {i: _Drone() for i in self.ids}
        self.watch = VehicleWatch(self.ids, self.limits)
        self._acks = RequestAcks()
        self._phase_since: float | None = None
        self._events: list[SupervisorEvent] = []
        self._last_preflight_reason = ""
        self._takeoff_sent = True
        self.reached: list[str] = ["preflight"]  # every phase entered, in order

    @classmethod
    def for_scenario(cls, scenario, limits: SupervisorLimits, **kwargs) -> Supervisor:
        """A supervisor for ``scenario`` (its drones, room, speed limits, stale_after and duration)."""
        return cls(
            drone_ids=scenario.drone_ids,
            bounds=scenario.world.bounds,
            limits=limits,
            v_max=scenario.cbf.v_max,
            omega_max=scenario.cbf.omega_max,
            stale_after=scenario.world.stale_after,
            run_duration=scenario.duration,
            **kwargs,
        )

    # ------------------------------------------------------------------------------------ helpers

    @property
    def states(self) -> dict[int, str]:
        """Each drone's state."""
        return {i: d.state for i, d in self.drones.items()}

    def _event(self, kind: str, drones: Iterable[int], reason: str) -> None:
        self._events.append(SupervisorEvent(kind, self.phase, tuple(sorted(drones)), reason))

    def _enter(self, phase: str, now: float, reason: str) -> None:
        self.phase = phase
        self.reached.append(phase)
        self._phase_since = now
        self._event("phase", (), reason)

    def _airborne(self) -> list[int]:
        return [i for i, d in self.drones.items() if d.state in ("flying", "hovering")]

    def _land(self, drone: int, now: float, reason: str, *, take_lost: bool = False) -> None:
        """Land ``drone`` (a lost one only when the operator asks: otherwise its vehicle has it)."""
        d = self.drones[drone]
        if d.state in ("landing", "landed", "stopped") or (d.state == "lost" and not take_lost):
            return
        d.state, d.landing_since, d.sent_at, d.held = "landing", now, -math.inf, False
        self._event("land", (drone,), reason)

    def _lose(self, finding: Finding) -> None:
        """The vehicle decided for itself: the drone leaves the run, sent nothing more."""
        d = self.drones[finding.drone]
        d.state, d.held, d.released = "lost", False, False
        self._event("vehicle", (finding.drone,), f"{finding.reason}: out of the run, left to the vehicle")

    def _act_on(self, findings: Iterable[Finding], now: float) -> list[int]:
        """Carry out the vehicle findings of this tick; return the drones that left the run."""
        gone = []
        for f in findings:
            if f.outcome == "lost":
                self._lose(f)
            else:
                if f.event:
                    self._event("vehicle", (f.drone,), f.reason)
                self._land(f.drone, now, f"vehicle: {f.reason}" if f.event else f.reason)
            gone.append(f.drone)
        return gone

    def _after_loss(self, now: float, gone: list[int]) -> None:
        """The others, once drones ``gone`` left the run, as ``on_vehicle_lost`` says."""
        policy = self.limits.on_vehicle_lost
        if policy == "hold":
            others = [i for i in self._airborne() if not self.drones[i].held]
            for i in others:
                self.drones[i].held, self.drones[i].state = True, "hovering"
            if others:
                self._event("hold", others, f"drones {gone} left the run: the others hover")
        elif policy == "land-all":
            self._enter(
                "land", now, f"drones {gone} left the run: everyone lands (on_vehicle_lost = land-all)"
            )
            for i in self._airborne():
                self._land(i, now, "on_vehicle_lost = land-all")
        # "continue": the others fly on with their agents

    def _faults(
        self,
        now: float,
        poses: Mapping[int, PoseSample],
        links: Mapping[int, bool],
        *,
        fence: float,
        link_grace: float,
    ) -> dict[int, str]:
        """Per drone, the first rule it breaks now (pose age, room plus ``fence`` m, link down for
        ``link_grace`` s), if any."""
        lim = self.limits
        out: dict[int, str] = {}
        for i, d in self.drones.items():
            if links.get(i, False):
                d.link_down_since = None
            elif d.link_down_since is None:
                d.link_down_since = now
            sample = poses.get(i)
            if sample is None:
                out[i] = "no pose received"
                continue
            age = now - sample.stamp
            if age > lim.pose_timeout:
                out[i] = f"pose {age:.2f} s old > pose_timeout {lim.pose_timeout:g} s"
                continue
            outside = point_outside_distance(sample.x, sample.y, self.bounds)
            if outside > fence:
                out[i] = (
                    f"at ({sample.x:.2f}, {sample.y:.2f}), {outside:.2f} m outside the room (margin {fence:g} m)"
                )
                continue
            if d.link_down_since is not None and now - d.link_down_since >= link_grace:
                out[i] = (
                    f"link down for {now - d.link_down_since:.2f} s (link_timeout {lim.link_timeout:g} s)"
                )
        return out

    def _over_limits(self, u: Command3) -> bool:
        vx, vy, omega = u
        finite = all(math.isfinite(v) for v in u)
        return not finite or math.hypot(vx, vy) > self.speed_limit or abs(omega) > self.omega_limit

    # ------------------------------------------------------------------------------------ the tick

    def step(
        self,
        now: float,
        poses: Mapping[int, PoseSample],
        links: Mapping[int, bool],
        commands: Mapping[int, CommandInput | None],
        request: str | None = None,
        requested_by: str = "operator",
        *,
        vehicles: Mapping[int, VehicleStatus] | None = None,
        sends: Mapping[int, SendStats] | None = None,
        acks: Mapping[int, CommandAck] | None = None,
    ) -> Decision:
        """Decide one tick.

        Parameters
        ----------
        now : float
            ``time.monotonic()`` (the clock of the poses' stamps).
        poses : mapping of int to PoseSample
            The newest measured pose of each drone (absent: never seen).
        links : mapping of int to bool
            Each vehicle's link, up or down (absent: down).
        commands : mapping of int to CommandInput or None
            Each drone's newest command and its age.
        request : str, optional
            An operator request of this tick: ``"stop"`` or ``"estop"``.
        requested_by : str
            Who asked (the ``request`` event says it).
        vehicles : mapping of int to VehicleStatus, optional
            What each vehicle last reported about itself (the sink's ``vehicle_status()``).
        sends : mapping of int to SendStats, optional
            What actually left for each vehicle (the sink's ``send_stats()``).
        acks : mapping of int to CommandAck, optional
            Each vehicle's answer to the newest land / estop (the sink's ``acks()``).

        Returns
        -------
        Decision
        """
        vehicles = vehicles or {}
        sends = sends or {}
        self._events = []
        if self._phase_since is None:
            self._phase_since = now
            self._event("phase", (), "waiting for every pose fresh and inside the room and every link up")
        if request is not None and request not in REQUESTS:
            raise ValueError(f"request must be one of {REQUESTS}, got {request!r}")
        if request is not None:
            self._request(request, requested_by, now)

        if self.phase == "preflight":
            self._preflight(now, poses, links, vehicles, sends)
        elif self.phase == "takeoff":
            self._takeoff(now, poses, links, vehicles, sends)
        elif self.phase in ("run", "land"):
            self._run_checks(now, poses, links, commands, vehicles, sends)
        self._landings(now, poses, vehicles)
        if self.phase in ("takeoff", "run", "land") and all(d.state in _DOWN for d in self.drones.values()):
            self._enter("done", now, "every drone is down")
        actions = self._actions(now, commands)
        settled = self._acks.poll(now, acks or {}, dry_run=self.dry_run)
        if settled is not None:
            if settled.failed:
                said = "; ".join(f"drone {i}: {how}" for i, how in settled.failed.items())
                self._event("nack", settled.failed, f"{settled.request}: not acknowledged: {said}")
            who = f"drones {list(settled.accepted)}" if settled.accepted else "no drone"
            self._event("ack", settled.accepted, f"{settled.request}: acknowledged by {who}")
        return Decision(self.phase, actions, tuple(self._events), self.states, self._acks.request is not None)

    def _request(self, request: str, requested_by: str, now: float) -> None:
        self._event("request", (), f"{requested_by}: {request}")
        if request == "estop":
            stop_now = [i for i, d in self.drones.items() if d.state != "stopped"]
            for i in stop_now:
                self.drones[i].state, self.drones[i].sent_at = "stopped", -math.inf
            if stop_now:
                self._event("estop", stop_now, f"estop ({requested_by}): motors off")
            if self.phase != "done":
                self._enter("done", now, "emergency stop")
            self._acks.start("estop", now, dict.fromkeys(self.drones, "estop"))
            return
        if self.phase == "preflight":
            self._enter("done", now, "stopped before takeoff: nothing flew")
        elif self.phase in ("takeoff", "run"):
            self._enter("land", now, f"stop ({requested_by}): everyone lands")
        for i in list(self.drones):
            self._land(i, now, f"stop ({requested_by})", take_lost=True)
        sent = {i: "land" for i, d in self.drones.items() if d.state == "landing"}
        self._acks.start("stop", now, sent, already=[i for i in self.drones if i not in sent])

    def _preflight(self, now: float, poses, links, vehicles, sends) -> None:
        faults = self._faults(now, poses, links, fence=0.0, link_grace=0.0)
        vehicle_faults, findings = self.watch.preflight(vehicles, sends)
        for f in findings:
            self._event("vehicle", (f.drone,), f"{f.reason}: the flight may not start")
        for i, why in vehicle_faults.items():
            faults.setdefault(i, why)
        if not faults:
            if self.dry_run:
                for d in self.drones.values():
                    d.state = "hovering"  # in a dry run, "in the air" is make-believe: nothing flies
                self._enter("run", now, "preflight passed (dry run: no takeoff, nothing is sent)")
            else:
                self._enter(
                    "takeoff", now, f"preflight passed: taking off to {self.limits.takeoff_altitude:g} m"
                )
                self.watch.takeoff_began(now)
                for d in self.drones.values():
                    d.state = "hovering"
                self._takeoff_sent = False
            return
        reason = "; ".join(f"drone {i}: {why}" for i, why in sorted(faults.items()))
        if reason != self._last_preflight_reason:
            self._last_preflight_reason = reason
            self._event("preflight", sorted(faults), reason)
        assert self._phase_since is not None
        if now - self._phase_since > self.preflight_timeout:
            self._enter("done", now, f"preflight failed after {self.preflight_timeout:g} s: {reason}")

    def _heights(self, poses: Mapping[int, PoseSample]) -> dict[int, float]:
        return {i: s.z for i, s in poses.items()}

    def _takeoff(self, now: float, poses, links, vehicles, sends) -> None:
        lim = self.limits
        faults = self._faults(now, poses, links, fence=lim.geofence_margin, link_grace=lim.link_timeout)
        findings = self.watch.check(now, self.phase, self.states, vehicles, sends, self._heights(poses))
        if faults or findings:
            said = [f"drone {i}: {why}" for i, why in sorted(faults.items())]
            said += [f"drone {f.drone}: {f.reason}" for f in findings]
            self._enter("land", now, f"takeoff aborted: {'; '.join(said)}")
            self._act_on(findings, now)
            for i in self.drones:
                self._land(i, now, faults.get(i, "takeoff aborted"))
            return
        assert self._phase_since is not None
        elapsed = now - self._phase_since
        low = []
        for i in self.ids:
            z = poses[i].z
            if math.isnan(z):
                if elapsed < lim.takeoff_time:  # a source without height: trust the climb's duration
                    low.append(i)
            elif abs(z - lim.takeoff_altitude) > lim.altitude_tolerance:
                low.append(i)
        if not low:
            self._enter("run", now, f"every drone at {lim.takeoff_altitude:g} m after {elapsed:.1f} s")
            for d in self.drones.values():
                d.state = "flying"
        elif elapsed > lim.takeoff_time:
            self._enter(
                "land", now, f"takeoff failed: drones {low} not at altitude after {lim.takeoff_time:g} s"
            )
            for i in self.drones:
                self._land(i, now, "takeoff failed")

    def _run_checks(self, now: float, poses, links, commands, vehicles, sends) -> None:
        lim = self.limits
        findings = self.watch.check(now, self.phase, self.states, vehicles, sends, self._heights(poses))
        gone = self._act_on(findings, now)
        faults = self._faults(now, poses, links, fence=lim.geofence_margin, link_grace=lim.link_timeout)
        if self.phase == "run":
            for i in self._airborne():
                cmd = commands.get(i)
                if i not in faults and (cmd is None or cmd.age > lim.land_after):
                    silent = "never" if cmd is None else f"{cmd.age:.2f} s ago"
                    faults[i] = f"agent silent: last command {silent} (land_after {lim.land_after:g} s)"
        landed_now = [i for i in self._airborne() if i in faults]
        for i in landed_now:
            self._land(i, now, faults[i])
        gone = sorted(set(gone) | set(landed_now))
        if gone and self.phase == "run":
            self._after_loss(now, gone)
        assert self._phase_since is not None
        if self.phase == "run" and now - self._phase_since >= self.run_duration:
            self._enter("land", now, f"run over after {self.run_duration:g} s: everyone lands")
            for i in list(self.drones):
                self._land(i, now, "end of the run")

    def _landings(self, now: float, poses, vehicles: Mapping[int, VehicleStatus]) -> None:
        assert self.land_timeout is not None
        for i, d in self.drones.items():
            if d.state != "landing" or d.sent_at == -math.inf:
                continue  # not down before the land command has gone out at least once
            assert d.landing_since is not None
            sample = poses.get(i)
            z = sample.z if sample is not None else math.nan
            st = vehicles.get(i)
            if self.dry_run:
                why = "dry run: nothing was flying"
            elif not math.isnan(z) and z < LANDED_HEIGHT and now - sample.stamp <= self.limits.pose_timeout:  # type: ignore[union-attr]
                why = f"height {z:.2f} m"
            elif st is not None and st.landed == "on_ground" and st.armed is False:
                why = "the vehicle reports it is on the ground, disarmed"
            elif now - d.landing_since > self.land_timeout:
                why = f"not confirmed after {self.land_timeout:g} s (no fresh height): counted as down"
            else:
                continue
            d.state = "landed"
            self._event("landed", (i,), why)

    def _actions(self, now: float, commands) -> dict[int, Action]:
        out: dict[int, Action] = {}
        for i, d in self.drones.items():
            if d.state == "stopped" or d.state == "landing":
                if now - d.sent_at >= RESEND_S:
                    d.sent_at = now
                    out[i] = Action("estop" if d.state == "stopped" else "land")
                else:
                    out[i] = NOTHING
            elif d.state == "lost":
                out[i] = NOTHING if d.released else Action("release")
                d.released = True
            elif d.state == "landed":
                out[i] = NOTHING
            elif self.phase == "takeoff":
                out[i] = HOVER if self._takeoff_sent else Action("takeoff")
            elif self.phase != "run" or d.held:
                out[i] = HOVER
            else:
                cmd = commands.get(i)
                if cmd is None or cmd.age > self.stale_after:
                    d.state = "hovering"
                    out[i] = HOVER
                elif self._over_limits(cmd.u):
                    d.state = "hovering"
                    out[i] = HOVER
                    self._event(
                        "reject",
                        (i,),
                        f"u = ({cmd.u[0]:.4g}, {cmd.u[1]:.4g}, {cmd.u[2]:.4g}) exceeds the speed limits "
                        f"({self.speed_limit:.4g} m/s, {self.omega_limit:.4g} rad/s): hover instead",
                    )
                else:
                    d.state = "flying"
                    out[i] = Action("velocity", tuple(float(v) for v in cmd.u))  # type: ignore[arg-type]
        if self.phase == "takeoff":
            self._takeoff_sent = True
        return out
