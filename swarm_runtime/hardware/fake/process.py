"""The fake vehicles' process: one :class:`~.protocol.FakeVehicle` per drone of a scenario, its status line.

``swarm hardware fake SCENARIO --hardware HW`` and ``python -m swarm_runtime.hardware.fake SCENARIO
--hardware HW`` both end in :func:`run_fakes`. It prints ``@swarm {"event": "fake_ready", ...}`` once every
vehicle listens, ``fake_status`` (each vehicle's :meth:`~.protocol.FakeVehicle.status`, with its mode and
arming changes and their causes) on SIGUSR1 and at the end (SIGINT / SIGTERM), a line per mode or arming
change on stderr as it happens, and makes every vehicle fail safe on SIGUSR2.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from swarm_runtime.errors import ScenarioError
from swarm_runtime.hardware.base import HardwareError
from swarm_runtime.hardware.fake_options import FakeOptions, add_fake_arguments, options_from_args

from .link import PortInUseError
from .mocap_stream import MocapStreamer
from .params import copter_params, px4_params
from .protocol import FakeVehicle

if TYPE_CHECKING:
    from swarm_runtime.hardware.config import HardwareConfig
    from swarm_runtime.scenario import Scenario

__all__ = ["FakeOptions", "add_fake_arguments", "fake_endpoint", "main", "options_from_args", "run_fakes"]

_LOOPBACK = ("127.0.0.1", "localhost", "::1")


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


def _emit(event: str, **fields: Any) -> None:
    from swarm_runtime.process import emit_status

    emit_status(event, **fields)


def run_fakes(
    scenario: Scenario,
    hw: HardwareConfig,
    only: list[int] | None = None,
    *,
    options: FakeOptions | None = None,
    stop: threading.Event | None = None,
    vehicle_class: type[FakeVehicle] = FakeVehicle,
) -> int:
    """Run one fake vehicle per drone of ``scenario`` (or of ``only``) until SIGINT / SIGTERM or ``stop``.

    Each sits at its drone's initial pose on the fake side of its endpoint (:func:`fake_endpoint`).

    Returns
    -------
    int
        0 on a clean stop; 2 if a port is in use (another fake on it); 1 if a vehicle could not be started
        otherwise.

    Raises
    ------
    ScenarioError
        The file does not map the scenario's drones, has a non-mavlink source or sink, or ``only`` names
        a drone not in the scenario.
    """
    options = options or FakeOptions()
    hw.check_against(scenario)
    if "mavlink" not in (hw.source.kind, hw.sink.kind):
        raise ScenarioError(
            "sink.kind", "fake vehicles speak MAVLink: the file has no mavlink source or sink"
        )
    ids = list(scenario.drone_ids) if not only else list(only)
    for drone_id in ids:
        if drone_id not in scenario.drone_ids:
            raise ScenarioError("only", f"drone {drone_id} is not in scenario {scenario.name!r}")
    shared: dict[str, int] = {}
    for drone_id in ids:
        endpoint = hw.drone(drone_id).endpoint
        if endpoint in shared:  # a router's port: one socket cannot be two fakes
            raise ScenarioError(
                "drones", f"drones {shared[endpoint]} and {drone_id} share {endpoint}: a fake vehicle needs an "
                "endpoint of its own",
            )  # fmt: skip
        shared[str(endpoint)] = drone_id
    estimator = options.estimator or ("vision" if hw.source.kind == "mocap" else "gnss")
    autopilot = hw.mavlink.autopilot
    known = {p.name for p in (px4_params if autopilot == "px4" else copter_params)(1, estimator)}
    for name in options.params:
        if name not in known:
            raise ScenarioError("--param", f"the {autopilot} fake has no parameter {name!r}")
    stop = stop or threading.Event()
    report = threading.Event()
    failsafe = threading.Event()
    vehicles: list[FakeVehicle] = []
    streamer: MocapStreamer | None = None
    previous: dict[int, Any] = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, lambda *_: stop.set())
        previous[signal.SIGUSR1] = signal.signal(signal.SIGUSR1, lambda *_: report.set())
        previous[signal.SIGUSR2] = signal.signal(signal.SIGUSR2, lambda *_: failsafe.set())
    try:
        for drone_id in ids:
            link = hw.drone(drone_id)
            assert link.endpoint is not None and link.system_id is not None
            where = fake_endpoint(link.endpoint)
            x, y, theta = scenario.drone(drone_id).pose
            vehicle = vehicle_class(
                link.system_id, where, (x, y, theta), drone=drone_id, seed=scenario.seed,
                autopilot=hw.mavlink.autopilot, estimator=estimator, battery_time=options.battery_time,
                battery_start=options.battery_start, failsafe_at=options.failsafe_at, deaf_at=options.deaf_at,
                params=options.params,
            )  # fmt: skip
            vehicle.start()
            vehicles.append(vehicle)
            print(f"fake vehicle: drone {drone_id}, sysid {link.system_id}, {hw.mavlink.autopilot} ({estimator}), "
                  f"{where}, at ({x:.2f}, {y:.2f}, {theta * 57.29577951308232:.0f} deg) on the ground",
                  file=sys.stderr)  # fmt: skip
        if hw.source.kind == "mocap" and hw.source.system == "fake":  # the fakes play the mocap system too
            opts = hw.source.options_map
            bodies = {d.id: d.body for d in hw.drones if d.body is not None}
            streamer = MocapStreamer(vehicles, bodies, int(opts["port"]), host=opts.get("host", "127.0.0.1"))
            streamer.start()
            print(f"fake mocap: true poses of {len(streamer.vehicles)} vehicles at {streamer.rate:.0f} Hz to "
                  f"{opts.get('host', '127.0.0.1')}:{opts['port']}", file=sys.stderr)  # fmt: skip
        _emit("fake_ready", vehicles=[{"drone": v.drone, "endpoint": v.endpoint} for v in vehicles])
        while not stop.wait(0.1):
            if report.is_set():
                report.clear()
                _emit("fake_status", vehicles=[v.status() for v in vehicles])
            if failsafe.is_set():
                failsafe.clear()
                for v in vehicles:
                    v.demand_failsafe()
        return 0
    except PortInUseError as exc:
        print(f"swarm hardware fake: {exc}", file=sys.stderr)
        return 2
    except (HardwareError, ValueError) as exc:
        print(f"swarm hardware fake: {exc}", file=sys.stderr)
        return 1
    finally:
        if streamer is not None:
            streamer.stop()
        for v in vehicles:
            v.stop()
        if vehicles:
            extra = {"mocap": streamer.status()} if streamer is not None else {}
            _emit("fake_status", vehicles=[v.status() for v in vehicles], final=True, **extra)
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m swarm_runtime.hardware.fake SCENARIO --hardware HW [--only ID ...] [fake options]``."""
    from swarm_runtime.hardware.config import load_hardware
    from swarm_runtime.scenario import load_scenario

    parser = argparse.ArgumentParser(prog="python -m swarm_runtime.hardware.fake")
    parser.add_argument("scenario")
    parser.add_argument("--hardware", required=True)
    parser.add_argument("--only", type=int, nargs="+")
    add_fake_arguments(parser)
    args = parser.parse_args(argv)
    try:
        return run_fakes(load_scenario(args.scenario), load_hardware(args.hardware), args.only,
                         options=options_from_args(args))  # fmt: skip
    except ScenarioError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
