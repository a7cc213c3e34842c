"""The world's hardware plant (world_server.plant) driven tick by tick, in process, on the Crazyflie command
path: a pose source we control, the supervisor, and the real CrazyflieSink over a fake of cflib's
``Crazyflie`` object (no radio). The MAVLink path is flown through real processes in tests/test_fly.py.

What must hold on every command path: an operator stop, a stale pose and a dead agent each end in a
landing (``send_notify_setpoint_stop`` then ``high_level_commander.land``), the others only hover.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping

import pytest
from test_hardware_crazyflie import FakeCrazyflie

from swarm_runtime.hardware.base import PoseSample, SupervisorLimits
from swarm_runtime.hardware.crazyflie import CrazyflieSink
from swarm_runtime.scenario import load_scenario, with_overrides
from swarm_runtime.wire import messages
from world_server.intake import LatestCommand
from world_server.model import WorldModel
from world_server.plant import HardwarePlant, SimulatedPlant

LIMITS = SupervisorLimits(takeoff_altitude=0.8, takeoff_time=0.3, pose_timeout=0.3, land_after=1.0)


class Mocap:
    """A pose source whose poses the test sets: the scenario's start, height ``z``, stamped now unless
    frozen."""

    name = "mocap"

    def __init__(self, scenario) -> None:
        self.pose = {d.id: d.pose for d in scenario.drones}
        self.z = dict.fromkeys(self.pose, 0.0)
        self.frozen: dict[int, float] = {}

    def start(self) -> None: ...

    def close(self) -> None: ...

    def latest(self) -> dict[int, PoseSample]:
        now = time.monotonic()
        return {
            i: PoseSample(i, x, y, th, self.z[i], self.frozen.get(i, now), "mocap")
            for i, (x, y, th) in self.pose.items()
        }


class Rig:
    def __init__(self) -> None:
        self.scenario = with_overrides(load_scenario("paper-validation"), mode="realtime", duration=60.0)
        self.fakes: list[FakeCrazyflie] = []

        def factory() -> FakeCrazyflie:
            self.fakes.append(FakeCrazyflie())
            return self.fakes[-1]

        uris = {i: f"radio://0/80/2M/E7E7E7E70{i}" for i in self.scenario.drone_ids}
        self.sink = CrazyflieSink(uris, cf_factory=factory, link_timeout=0.5)
        self.source = Mocap(self.scenario)
        self.published: list[tuple[str, bytes]] = []
        self.plant = HardwarePlant(
            WorldModel(self.scenario),
            self.scenario,
            self.source,
            self.sink,
            LIMITS,
            lambda kind, payload: self.published.append((kind, payload)),
        )
        self.plant.start()
        self.tick = 0
        self.latest = {i: LatestCommand() for i in self.scenario.drone_ids}
        self.silent: set[int] = set()

    def step(self) -> dict:
        now = time.monotonic()
        for i, lc in self.latest.items():  # every agent answers at once, unless silenced
            if i not in self.silent:
                lc.tick, lc.u, lc.received, lc.issued = self.tick, (0.05, 0.0, 0.0), now, now
        for cf in self.fakes:
            cf.packet_received.call(None)  # the radio's polling: the links are up
        t = self.tick * self.scenario.dt
        self.plant.refresh(self.tick, t)
        extra = self.plant.decide(self.tick, t, {}, self.latest)
        self.plant.apply({})
        self.tick += 1
        time.sleep(0.02)
        return extra

    def to_run(self) -> None:
        extra = self.step()
        assert extra["phase"] == "takeoff"
        assert self.plant._takeoff is not None
        self.plant._takeoff.join(5.0)
        for cf in self.fakes:
            cf.high_level_commander.takeoff.assert_called_once_with(0.8, 0.3)
        self.source.z = dict.fromkeys(self.source.z, 0.8)
        for _ in range(40):
            if self.step()["phase"] == "run":
                return
        raise AssertionError("never reached the run phase")

    def events(self) -> list[messages.WorldEvent]:
        return [messages.decode_world_event(p) for k, p in self.published if k == "events"]

    def close(self) -> None:
        self.plant.close()


@pytest.fixture
def rig():
    r = Rig()
    try:
        yield r
    finally:
        r.close()


def landed(cf: FakeCrazyflie) -> bool:
    """Handed back to the high-level commander, then told to land (the Crazyflie sink's landing)."""
    return cf.commander.send_notify_setpoint_stop.called and cf.high_level_commander.land.called


def hovers_only(cf: FakeCrazyflie, since: int) -> bool:
    """Every hover setpoint after the first ``since`` calls is zero velocity, zero yaw rate."""
    calls = cf.commander.send_hover_setpoint.call_args_list[since:]
    return bool(calls) and all(c.args[:3] == (0.0, 0.0, 0.0) for c in calls)


def test_the_run_streams_the_agents_velocities_then_lands_everyone_on_stop(rig: Rig) -> None:
    rig.to_run()
    rig.step()
    vx, vy, yawrate, z = rig.fakes[0].commander.send_hover_setpoint.call_args.args
    assert (vx, vy, yawrate, z) == (0.05, 0.0, 0.0, 0.8)
    rig.plant.request("stop", "test")
    assert rig.step()["phase"] == "land"
    for cf in rig.fakes:
        assert landed(cf)
        cf.supervisor.send_emergency_stop.assert_not_called()
    kinds = [(e.kind, e.drones) for e in rig.events()]
    assert ("request", ()) in kinds and {d for k, d in kinds if k == "land"} == {(0,), (1,), (2,)}


def test_a_stale_pose_lands_that_drone_and_the_others_hover(rig: Rig) -> None:
    rig.to_run()
    rig.source.frozen[1] = time.monotonic()
    for _ in range(40):
        if rig.step()["states"][1][1] == "landing":
            break
    counts = [cf.commander.send_hover_setpoint.call_count for cf in rig.fakes]
    for _ in range(10):
        rig.step()
    assert landed(rig.fakes[1]) and not landed(rig.fakes[0]) and not landed(rig.fakes[2])
    assert hovers_only(rig.fakes[0], counts[0]) and hovers_only(rig.fakes[2], counts[2])
    (land,) = [e for e in rig.events() if e.kind == "land"]
    assert land.drones == (1,) and "pose" in land.reason


def test_a_dead_agent_lands_its_drone_and_the_others_hover(rig: Rig) -> None:
    rig.to_run()
    rig.silent.add(2)
    t0 = rig.latest[2].issued  # its last command answered detections of then
    while rig.step()["states"][2][1] != "landing":
        assert time.monotonic() - t0 < 5.0
    assert time.monotonic() - t0 >= LIMITS.land_after
    counts = [cf.commander.send_hover_setpoint.call_count for cf in rig.fakes]
    for _ in range(10):
        rig.step()
    assert landed(rig.fakes[2]) and not landed(rig.fakes[0])
    assert hovers_only(rig.fakes[0], counts[0]) and hovers_only(rig.fakes[1], counts[1])


def test_estop_is_the_emergency_stop_of_every_drone(rig: Rig) -> None:
    rig.to_run()
    rig.plant.request("estop", "test")
    rig.plant.request("stop", "test")  # an estop is never downgraded
    assert rig.step()["phase"] == "done"
    for cf in rig.fakes:
        cf.supervisor.send_emergency_stop.assert_called_once_with()
        cf.high_level_commander.land.assert_not_called()


def test_the_poses_are_published_before_the_detections_use_them(rig: Rig) -> None:
    rig.source.pose[0] = (2.5, 3.1, 0.2)
    rig.step()
    assert rig.plant.model.poses[0] == (2.5, 3.1, 0.2)
    kind, payload = next(p for p in rig.published if p[0] == "poses")
    report = messages.decode_pose_report(payload)
    assert (
        report.source == "mocap"
        and report.poses[0][:4] == (0, 2.5, 3.1, 0.2)
        and report.heights[0] == (0, 0.0)
    )


def test_a_world_that_stops_mid_flight_lands_whoever_is_up(rig: Rig) -> None:
    rig.to_run()
    rig.plant.close()
    for cf in rig.fakes:
        assert landed(cf)


def test_the_simulated_plant_is_the_model_step() -> None:
    scenario = load_scenario("paper-validation")
    a, b = WorldModel(scenario), WorldModel(scenario)
    plant = SimulatedPlant(a, scenario.ticks)
    cmds: Mapping[int, tuple[float, float, float]] = {0: (0.1, 0.0, 0.3), 2: (0.0, -0.05, 0.0)}
    assert plant.decide(0, 0.0, cmds, {}) == {}
    plant.apply(cmds)
    b.step(cmds)
    assert a.poses == b.poses and not plant.finished(scenario.ticks - 1) and plant.finished(scenario.ticks)
    assert all(math.isfinite(v) for p in a.poses.values() for v in p)


def test_world_vehicles_is_published_every_tick(rig: Rig) -> None:
    from swarm_runtime.wire.vehicle_messages import decode_vehicle_report

    rig.to_run()
    reports = [decode_vehicle_report(p) for k, p in rig.published if k == "vehicles"]
    assert len(reports) == rig.tick and [r.tick for r in reports] == list(range(rig.tick))
    last = reports[-1]
    assert [row.id for row in last.vehicles] == [0, 1, 2]
    assert all(row.state == "flying" and row.link_ok for row in last.vehicles)


class _ReportingSink:
    """A sink whose vehicles report what the test says, and that records what it is asked."""

    name = "reporting"

    def __init__(self, ids) -> None:
        from swarm_runtime.hardware.base import VehicleStatus

        self.calls: list[tuple[str, int]] = []
        self.status = {i: VehicleStatus(i, 0.0, "AUTO.LOITER", False, False, "on_ground") for i in ids}

    def start(self) -> None: ...

    def close(self) -> None: ...

    def links_up(self) -> dict[int, bool]:
        return dict.fromkeys(self.status, True)

    def forward_poses(self, poses) -> None: ...

    def arm_and_takeoff(self, drones, altitude, duration) -> None:
        import dataclasses

        for i in drones:
            self.status[i] = dataclasses.replace(self.status[i], mode="OFFBOARD", offboard=True, armed=True)

    def __getattr__(self, method: str):
        if method in ("send_velocity", "hover", "land", "estop", "release"):
            return lambda drone, *args: self.calls.append((method, drone))
        raise AttributeError(method)

    def vehicle_status(self):
        return dict(self.status)

    def send_stats(self):
        return {}

    def acks(self):
        return {}


def test_a_vehicle_that_leaves_offboard_is_released_and_the_record_says_so() -> None:
    import dataclasses

    from swarm_runtime.wire.vehicle_messages import decode_vehicle_report

    scenario = with_overrides(load_scenario("paper-validation"), mode="realtime", duration=60.0)
    source, sink, published = Mocap(scenario), _ReportingSink(scenario.drone_ids), []
    plant = HardwarePlant(
        WorldModel(scenario), scenario, source, sink, LIMITS, lambda k, p: published.append((k, p))
    )
    latest = {i: LatestCommand() for i in scenario.drone_ids}
    source.z = dict.fromkeys(source.z, 0.8)
    tick = 0

    def step() -> dict:
        nonlocal tick
        now = time.monotonic()
        for lc in latest.values():
            lc.tick, lc.u, lc.received, lc.issued = tick, (0.05, 0.0, 0.0), now, now
        plant.refresh(tick, tick * 0.02)
        extra = plant.decide(tick, tick * 0.02, {}, latest)
        plant.apply({})
        tick += 1
        return extra

    while step()["phase"] != "run":
        assert tick < 50
        if plant._takeoff is not None:
            plant._takeoff.join(2.0)
    step()
    sink.status[2] = dataclasses.replace(sink.status[2], mode="POSCTL", offboard=False)
    extra = step()
    assert dict(extra["states"])[2] == "lost" and ("release", 2) in sink.calls
    step()
    assert sink.calls.count(("release", 2)) == 1
    row = decode_vehicle_report(next(p for k, p in reversed(published) if k == "vehicles")).vehicles[2]
    assert (row.state, row.mode, row.offboard) == ("lost", "POSCTL", False)
    events = [messages.decode_world_event(p) for k, p in published if k == "events"]
    assert [e.drones for e in events if e.kind == "vehicle"] == [(2,)]
