"""The safety supervisor's state machine (world_server.supervisor), tick by tick on made-up inputs."""

from __future__ import annotations

import math

import pytest

from swarm_runtime.hardware.base import PoseSample, SupervisorLimits
from world_server.supervisor import CommandInput, Supervisor, point_outside_distance

ROOM = ((0.0, 0.0), (10.0, 0.0), (10.0, 6.0), (0.0, 6.0))
LIMITS = SupervisorLimits(
    pose_timeout=0.3,
    land_after=1.0,
    geofence_margin=0.3,
    takeoff_altitude=1.0,
    takeoff_time=4.0,
    link_timeout=0.5,
)
START = {0: (2.0, 3.0), 1: (5.0, 3.8), 2: (5.0, 2.2)}
GO = (0.05, 0.0, 0.0)


class Flight:
    """A supervisor and the world it sees: poses (with heights), links, commands, a clock."""

    def __init__(self, dry_run: bool = False, duration: float = 100.0, **limits) -> None:
        lim = SupervisorLimits(**{**LIMITS.__dict__, **limits})
        self.sup = Supervisor(
            drone_ids=START, bounds=ROOM, limits=lim, v_max=0.1, omega_max=1.0, stale_after=0.2,
            run_duration=duration, dry_run=dry_run,
        )  # fmt: skip
        self.now = 100.0
        self.xy = {i: list(p) for i, p in START.items()}
        self.z = dict.fromkeys(START, 0.0)
        self.stamp = dict.fromkeys(START, self.now)
        self.links = dict.fromkeys(START, True)
        self.cmds: dict[int, CommandInput | None] = {i: CommandInput(GO, 0.05) for i in START}
        self.frozen: set[int] = set()  # drones whose pose stops updating
        self.events: list = []

    def tick(self, request: str | None = None, dt: float = 0.02):
        self.now += dt
        for i in START:
            if i not in self.frozen:
                self.stamp[i] = self.now
        poses = {
            i: PoseSample(i, self.xy[i][0], self.xy[i][1], 0.0, self.z[i], self.stamp[i], "test")
            for i in START
        }
        d = self.sup.step(self.now, poses, dict(self.links), dict(self.cmds), request)
        self.events.extend(d.events)
        return d

    def to_run(self):
        d = self.tick()
        assert d.phase == "takeoff"
        assert {a.kind for a in d.actions.values()} == {"takeoff"}
        d = self.tick()
        assert {a.kind for a in d.actions.values()} == {"hover"}  # the height hold climbs
        self.z = dict.fromkeys(START, 0.95)
        d = self.tick()
        assert d.phase == "run", d.events
        return d

    def kinds(self, kind: str) -> list:
        return [e for e in self.events if e.kind == kind]


def test_point_outside_distance() -> None:
    assert point_outside_distance(5.0, 3.0, ROOM) == 0.0
    assert point_outside_distance(10.0, 3.0, ROOM) == 0.0  # the border is inside
    assert point_outside_distance(10.4, 3.0, ROOM) == pytest.approx(0.4)
    assert point_outside_distance(-3.0, -4.0, ROOM) == pytest.approx(5.0)  # to the corner
    assert point_outside_distance(10.4, 3.0, tuple(reversed(ROOM))) == pytest.approx(0.4)


def test_a_whole_flight_preflight_takeoff_run_land_done() -> None:
    f = Flight(duration=1.0)
    d = f.to_run()
    assert d.actions[0].kind == "velocity" and d.actions[0].u == GO
    assert set(d.states.values()) == {"flying"}
    for _ in range(60):
        d = f.tick()
        if d.phase == "land":
            break
    assert d.phase == "land" and {a.kind for a in d.actions.values()} == {"land"}
    assert all(s == "landing" for s in d.states.values())
    d = f.tick()
    assert {a.kind for a in d.actions.values()} == {"none"}  # land is sent once (re-sent after 1 s)
    f.z = dict.fromkeys(START, 0.02)
    d = f.tick()
    assert d.phase == "done" and set(d.states.values()) == {"landed"}
    phases = [e.reason for e in f.kinds("phase")]
    assert [e.phase for e in f.kinds("phase")] == ["preflight", "takeoff", "run", "land", "done"], phases
    assert len(f.kinds("landed")) == 3


def test_preflight_waits_for_every_pose_inside_the_room_and_every_link() -> None:
    f = Flight()
    f.xy[1] = [10.2, 3.0]  # outside the room (inside the margin: not good enough to take off)
    f.links[2] = False
    d = f.tick()
    assert d.phase == "preflight" and {a.kind for a in d.actions.values()} == {"none"}
    (pre,) = f.kinds("preflight")
    assert pre.drones == (1, 2) and "outside the room" in pre.reason and "link down" in pre.reason
    f.xy[1] = [9.8, 3.0]
    f.links[2] = True
    assert f.tick().phase == "takeoff"


def test_preflight_gives_up_and_nothing_flies() -> None:
    f = Flight()
    f.frozen.add(0)
    f.stamp[0] = f.now - 5.0
    for _ in range(600):
        d = f.tick()
        assert {a.kind for a in d.actions.values()} == {"none"}
        if d.done:
            break
    assert d.done and "preflight failed" in f.kinds("phase")[-1].reason


def test_takeoff_fails_and_everyone_lands() -> None:
    f = Flight()
    f.tick()
    f.z = {0: 1.0, 1: 1.0, 2: 0.4}  # drone 2 never gets there
    for _ in range(400):
        d = f.tick()
        if d.phase != "takeoff":
            break
    assert d.phase == "land" and "takeoff failed" in f.kinds("phase")[-1].reason
    assert {a.kind for a in d.actions.values()} == {"land"}


@pytest.mark.parametrize("fault", ["stale pose", "geofence", "agent silent", "link down", "never answered"])
def test_a_fault_lands_that_drone_and_the_others_hover(fault: str) -> None:
    f = Flight()
    f.to_run()
    if fault == "stale pose":
        f.frozen.add(1)
    elif fault == "geofence":
        f.xy[1] = [10.35, 3.0]
    elif fault == "agent silent":
        f.cmds[1] = CommandInput(GO, 1.2)
    elif fault == "never answered":
        f.cmds[1] = None
    else:
        f.links[1] = False
    for _ in range(50):
        d = f.tick()
        if d.states[1] == "landing":
            break
    assert d.states[1] == "landing" and d.actions[1].kind == "land"
    assert d.states[0] == d.states[2] == "hovering"
    assert d.actions[0].kind == d.actions[2].kind == "hover"
    (land,) = f.kinds("land")
    (hold,) = f.kinds("hold")
    assert land.drones == (1,) and hold.drones == (0, 2)
    for _ in range(30):  # the others keep hovering: their agents' commands are never forwarded again
        d = f.tick()
        assert d.actions[0].kind == d.actions[2].kind == "hover"
        assert d.actions[1].kind in ("none", "land")


def test_a_stale_pose_lands_after_pose_timeout_not_before() -> None:
    f = Flight()
    f.to_run()
    f.frozen.add(0)
    t0 = f.now
    while f.tick().states[0] != "landing":
        assert f.now - t0 < 1.0
    assert f.now - t0 == pytest.approx(LIMITS.pose_timeout, abs=0.03)


def test_a_stale_command_hovers_that_drone_only() -> None:
    f = Flight()
    f.to_run()
    f.cmds[2] = CommandInput(GO, 0.5)  # older than stale_after, younger than land_after
    d = f.tick()
    assert d.actions[2].kind == "hover" and d.states[2] == "hovering"
    assert d.actions[0].kind == "velocity" and not f.kinds("land")
    f.cmds[2] = CommandInput(GO, 0.05)
    assert f.tick().actions[2].kind == "velocity"


@pytest.mark.parametrize("u", [(0.11, 0.0, 0.0), (0.08, 0.08, 0.0), (0.0, 0.0, -1.01), (math.nan, 0.0, 0.0)])
def test_a_command_over_the_limits_never_reaches_the_sink(u) -> None:
    f = Flight()
    f.to_run()
    f.cmds[0] = CommandInput(u, 0.02)
    d = f.tick()
    assert d.actions[0].kind == "hover"
    (rej,) = f.kinds("reject")
    assert rej.drones == (0,) and "exceeds" in rej.reason
    assert d.actions[1].kind == "velocity"  # the others go on


def test_the_limit_tolerance_is_the_worlds() -> None:
    f = Flight()
    f.to_run()
    f.cmds[0] = CommandInput((0.1 * (1 + 1e-7), 0.0, 1.0), 0.02)
    assert f.tick().actions[0].kind == "velocity"
    f2 = Flight(max_speed=0.05)
    f2.to_run()
    f2.cmds[0] = CommandInput((0.06, 0.0, 0.0), 0.02)
    assert f2.tick().actions[0].kind == "hover"


@pytest.mark.parametrize("phase", ["takeoff", "run"])
def test_stop_lands_everyone(phase: str) -> None:
    f = Flight()
    if phase == "run":
        f.to_run()
    else:
        f.tick()
    d = f.tick("stop")
    assert d.phase == "land" and {a.kind for a in d.actions.values()} == {"land"}


def test_stop_before_takeoff_flies_nothing() -> None:
    f = Flight()
    f.links[0] = False
    f.tick()
    d = f.tick("stop")
    assert d.done and {a.kind for a in d.actions.values()} == {"none"}


@pytest.mark.parametrize("when", ["run", "landing"])
def test_estop_stops_every_motor(when: str) -> None:
    f = Flight()
    f.to_run()
    if when == "landing":
        f.tick("stop")
    d = f.tick("estop")
    # the flight is over, but the world ticks on until the vehicles answered (no sink here: 3 s)
    assert d.phase == "done" and d.waiting and {a.kind for a in d.actions.values()} == {"estop"}
    assert set(d.states.values()) == {"stopped"}
    d = f.tick()
    assert {a.kind for a in d.actions.values()} == {"none"}
    (ev,) = f.kinds("estop")
    assert ev.drones == (0, 1, 2)


def test_dry_run_goes_straight_to_run_and_lands_at_once() -> None:
    f = Flight(dry_run=True, duration=0.1)
    d = f.tick()
    assert d.phase == "run" and all(a.kind == "velocity" for a in d.actions.values())
    for _ in range(10):
        d = f.tick()
    assert d.done and set(d.states.values()) == {"landed"}
    assert not any(a.kind == "takeoff" for a in d.actions.values())


def test_a_landing_without_height_counts_after_land_timeout() -> None:
    f = Flight()
    f.to_run()
    f.tick("stop")
    f.z = dict.fromkeys(START, math.nan)
    for _ in range(int(10.0 / 0.02)):
        d = f.tick()
        if d.done:
            break
    assert d.done
    assert all("not confirmed" in e.reason for e in f.kinds("landed"))


def test_land_is_resent_while_not_down() -> None:
    f = Flight()
    f.to_run()
    f.tick("stop")
    lands = 0
    for _ in range(110):  # 2.2 s
        lands += f.tick().actions[0].kind == "land"
    assert lands == 2


def test_the_supervisor_and_the_plant_are_pure() -> None:
    """No transport, no file format, no vendor library: the supervisor decides, the plant calls the
    contracts (a sink, a source, a publish callback)."""
    import ast
    from pathlib import Path

    root = Path(__file__).resolve().parents[1] / "world_server"
    for name in ("supervisor.py", "plant.py"):
        tree = ast.parse((root / name).read_text(encoding="utf-8"))
        imported = {
            a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names
        }
        imported |= {
            (n.module or "").split(".")[0]
            for n in ast.walk(tree)
            if isinstance(n, ast.ImportFrom) and not n.level
        }
        assert not imported & {"zenoh", "mcap", "pymavlink", "cflib", "motioncapture", "msgpack"}, (
            name,
            imported,
        )
