"""The hardware wing's two library entry points behind the CLI: ``swarm hardware check`` and
``swarm hardware fake``.

Both raise :class:`~swarm_runtime.errors.ScenarioError` on a bad hardware file or a mapping that does not
fit the scenario (the CLI exits 2); otherwise they return the exit code.
"""

from __future__ import annotations

import math
import sys
import time
from typing import TYPE_CHECKING, TextIO

from swarm_runtime.scenario import fields

from .base import CommandSink, HardwareError, PoseSample, PoseSource
from .config import HardwareConfig, load_hardware
from .registry import build_sink, build_source

if TYPE_CHECKING:
    from swarm_runtime.scenario import Scenario

    from .fake_options import FakeOptions

__all__ = ["CheckRow", "hardware_check", "hardware_fake"]


class CheckRow:
    """One drone's line of ``swarm hardware check``."""

    def __init__(
        self, drone: int, vehicle: str, pose: PoseSample | None, link: bool | None, inside: bool | None
    ):
        self.drone = drone
        self.vehicle = vehicle
        self.pose = pose
        self.link = link
        self.inside = inside

    def age(self, now: float) -> float:
        return now - self.pose.stamp if self.pose is not None else math.inf


def _vehicle_name(hw: HardwareConfig, drone: int) -> str:
    d = hw.drone(drone)
    parts = []
    if d.body is not None:
        parts.append(f"body {d.body}")
    if d.uri is not None:
        parts.append(d.uri)
    if d.system_id is not None:
        parts.append(f"sysid {d.system_id} @ {d.endpoint}")
    return ", ".join(parts)


def hardware_check(
    hw_name_or_path: str,
    scenario: Scenario | None = None,
    timeout: float = 5.0,
    *,
    out: TextIO | None = None,
) -> int:
    """Connect the hardware file's source (and its sink's links), list what is seen, each drone's pose and
    age.

    Parameters
    ----------
    hw_name_or_path : str
        A built-in hardware file's name or a path.
    scenario : Scenario, optional
        When given, the file must map exactly its drones, and each pose is checked against its room.
    timeout : float
        s to wait for every drone to be seen (returns as soon as all are).
    out : text stream, optional
        Where the report goes (stdout).

    Returns
    -------
    int
        0 if every drone has a pose younger than ``supervisor.pose_timeout`` and (for a sink with links)
        its link is up; 1 otherwise, or if the source or a link cannot be opened.

    Raises
    ------
    ScenarioError
        A bad hardware file, or a mapping that does not fit ``scenario``.
    """
    out = out or sys.stdout
    hw = load_hardware(hw_name_or_path)
    if scenario is not None:
        hw.check_against(scenario)
    drones = list(scenario.drone_ids) if scenario is not None else list(hw.drone_ids)
    limits = hw.supervisor
    source: PoseSource | None = None
    sink: CommandSink | None = None
    print(f"hardware {hw.name}: source {hw.source.kind}" + (f" ({hw.source.system})" if hw.source.system else "")
          + f", sink {hw.sink.kind}, {len(drones)} drones", file=out)  # fmt: skip
    try:
        source = build_source(hw)
        source.start()
        if hw.sink.kind == "crazyflie" or (hw.sink.kind == "mavlink" and hw.source.kind != "mavlink"):
            sink = build_sink(hw, None, source)
            sink.start()
        elif hw.sink.kind == "mavlink":
            sink = build_sink(hw, None, source)  # the source itself, already started
        deadline = time.monotonic() + timeout
        while True:
            now = time.monotonic()
            poses = source.latest()
            links = sink.links_up() if sink is not None else {}
            ready = all(
                d in poses and now - poses[d].stamp < limits.pose_timeout and links.get(d, True)
                for d in drones
            )
            if ready or now >= deadline:
                break
            time.sleep(0.05)
    except HardwareError as exc:
        print(f"error: {exc}", file=out)
        _close(source, sink)
        return 1
    try:  # judged at the instant the wait ended (`now`, `poses`, `links`), not after the printing
        _print_seen(hw, source, sink, drones, out)
        rows = []
        for d in drones:
            pose = poses.get(d)
            inside = None
            if scenario is not None and pose is not None:
                inside = fields.inside((pose.x, pose.y), scenario.world.bounds)
            rows.append(
                CheckRow(d, _vehicle_name(hw, d), pose, links.get(d) if sink is not None else None, inside)
            )
        print(f"{'drone':>5}  {'x':>7} {'y':>7} {'yaw deg':>8} {'z':>6} {'age s':>7}  {'link':<5} {'room':<5} vehicle",
              file=out)  # fmt: skip
        ok = True
        for row in rows:
            age = row.age(now)
            fresh = age < limits.pose_timeout
            link_ok = row.link is not False
            ok = ok and fresh and link_ok
            if row.pose is None:
                pose_text = f"{'-':>7} {'-':>7} {'-':>8} {'-':>6} {'never':>7}"
            else:
                p = row.pose
                z = f"{p.z:6.2f}" if math.isfinite(p.z) else f"{'-':>6}"
                pose_text = f"{p.x:7.3f} {p.y:7.3f} {math.degrees(p.theta):8.1f} {z} {age:7.3f}"
            link_text = "-" if row.link is None else ("up" if row.link else "DOWN")
            room_text = "-" if row.inside is None else ("in" if row.inside else "OUT")
            flag = (
                ""
                if fresh and link_ok
                else ("  <- no pose" if row.pose is None else "  <- stale" if not fresh else "  <- link down")
            )
            print(f"{row.drone:>5}  {pose_text}  {link_text:<5} {room_text:<5} {row.vehicle}{flag}", file=out)
        missing = [r.drone for r in rows if r.age(now) >= limits.pose_timeout or r.link is False]
        if ok:
            print(f"every drone is there (poses younger than {limits.pose_timeout} s)", file=out)
        else:
            print(f"not ready: drone(s) {', '.join(map(str, missing))}", file=out)
        return 0 if ok else 1
    finally:
        _close(source, sink)


def _print_seen(
    hw: HardwareConfig, source: PoseSource, sink: CommandSink | None, drones: list[int], out: TextIO
) -> None:
    from .mavlink import MavlinkVehicles
    from .mocap import MocapSource

    if isinstance(source, MocapSource):
        seen = source.bodies_seen()
        mapped = {hw.drone(d).body: d for d in drones}
        print(f"mocap: {source.frames} frames, {len(seen)} bodies seen", file=out)
        for name, age in sorted(seen.items()):
            who = f"drone {mapped[name]}" if name in mapped else "(not mapped)"
            print(f"  body {name:<16} last seen {age:6.3f} s ago  {who}", file=out)
    vehicles = (
        source if isinstance(source, MavlinkVehicles) else sink if isinstance(sink, MavlinkVehicles) else None
    )
    if vehicles is not None:
        print("mavlink vehicles:", file=out)
        for d in drones:
            st = vehicles.state(d)
            link = hw.drone(d)
            heard = (
                "never heard" if math.isinf(st.heartbeat_age) else f"heartbeat {st.heartbeat_age:5.2f} s ago"
            )
            print(f"  drone {d}: sysid {link.system_id} @ {link.endpoint}: {heard}, mode {st.mode}, "
                  f"{'ARMED' if st.armed else 'disarmed'}", file=out)  # fmt: skip


def _close(source: PoseSource | None, sink: CommandSink | None) -> None:
    if sink is not None and sink is not source:
        sink.close()
    if source is not None:
        source.close()


def hardware_fake(
    scenario: Scenario,
    hw: HardwareConfig | str,
    only: list[int] | None = None,
    options: FakeOptions | None = None,
) -> int:
    """Run one fake MAVLink vehicle per drone of ``scenario`` (or of ``only``) until SIGINT / SIGTERM.

    Each listens on the fake side of its drone's endpoint (see
    :func:`~swarm_runtime.hardware.fake.process.fake_endpoint`), on the ground at the drone's initial
    pose. Status lines (``@swarm {"event": "fake_ready"...}``, ``fake_status`` at the end and on
    SIGUSR1) go to stdout; a human line per vehicle, and per mode or arming change, to stderr.

    Returns
    -------
    int
        0 after a clean stop; 2 if a port is taken (another fake on it); 1 if a vehicle could not be
        started otherwise.

    Raises
    ------
    ScenarioError
        A bad hardware file, a mapping that does not fit the scenario, no mavlink in it, or an ``only``
        drone not in the scenario.
    """
    from .fake.process import run_fakes

    config = load_hardware(hw) if isinstance(hw, str) else hw
    try:
        return run_fakes(scenario, config, only, options=options)
    except HardwareError as exc:
        print(f"swarm hardware fake: {exc}", file=sys.stderr)
        return 1
