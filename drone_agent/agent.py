"""The drone agent process: its own detections in, its own command out; nothing else crosses its wire.

Each drone's agent subscribes only to ``swarm/<run>/drone/<id>/detections`` (and asks the world for the
config once), runs :class:`~swarm_runtime.control.controller.DroneController` on it, and publishes only
``swarm/<run>/drone/<id>/cmd``. It exits when the world's liveliness token goes away.

One process may host several drones' agents (``--id 0 --id 1`` or ``--ids 0-9``, for big simulations on
one machine): each then has its own Zenoh session, credentials, keys and controller, exactly as if it
ran alone; only the interpreter is shared (one session shared by several drones deadlocked under the
agents' single-worker Zenoh runtime, measured).
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import threading
import time
from pathlib import Path

import zenoh

from swarm_runtime.control.controller import DroneController
from swarm_runtime.control.types import Detections
from swarm_runtime.errors import DecodeError, SwarmError, TransportError
from swarm_runtime.process import (
    RejectLog,
    client_exit_code,
    emit_status,
    install_signal_handlers,
    setup_logging,
)
from swarm_runtime.scenario import Scenario, scenario_from_map
from swarm_runtime.wire import credentials, discovery, keys, messages, transport

log = logging.getLogger("agent")

#: Test hook: seconds to sleep before each answer (a slow agent, for fault tests).
DELAY_ENV = "SWARM_TEST_AGENT_DELAY"
#: Lockstep: a detections sample older than this on arrival waited behind the callback (a stall): it is
#: parked so that the queue drains, and only the newest parked one is answered. Normal lags are < 1 ms.
LATE_S = 0.05


class Agent:
    """Glue between one drone's controller and its Zenoh session.

    How detections reach the controller depends on the clock mode, for the fewest thread hops that keep
    the guarantees:

    * ``lockstep``: the controller runs inside the subscriber's callback, on Zenoh's own receive thread
      (``Callback(indirect=False)``: no pyo3 thread, no handoff; x1.28 ticks/s at N=3 measured). The world
      sends tick k+1 only after every answer to tick k, so one message is outstanding and each is answered
      once, in order. A sample that arrives late (published more than ``LATE_S`` ago: the process was
      stopped, or the machine overloaded, and samples queued behind the callback) is only parked, so the
      queue drains at once; a thread of this drone answers the newest parked one (:meth:`serve_parked`).
      After a stall the agent thus answers the newest detections, not the backlog.
    * ``realtime``: a ``RingChannel(1)`` holds only the newest detections and a thread of this drone
      answers it (:meth:`serve_ring`): a slow agent answers the newest detections there are, never a
      backlog of old ones.

    Detections replaced before they were answered are counted in ``superseded``.

    Parameters
    ----------
    controller : DroneController
        This drone's task + CBF controller (sequential state: used from one thread at a time).
    publisher : zenoh.Publisher
        On this drone's cmd key.
    key : str
        This drone's detections key (for the reject log).
    delay : float
        Test hook: seconds slept before each answer.
    """

    def __init__(
        self, controller: DroneController, publisher: zenoh.Publisher, key: str, delay: float = 0.0
    ) -> None:
        self.controller = controller
        self.publisher = publisher
        self.key = key
        self.delay = delay
        self.rejects = RejectLog(log)
        self.answered = 0
        self.superseded = 0
        self._last_tick = -1
        self._lock = threading.Lock()  # the controller's: callback and drone thread take turns
        #: Lockstep: park samples older than this (s) for :meth:`serve_parked`; None: answer all at once.
        self.late_s: float | None = None
        self._min_lag: float | None = None
        self._parked: Detections | None = None
        self._park_cond = threading.Condition()
        self._closing = False

    def _late(self, sample: zenoh.Sample) -> bool:
        """Was this sample published more than ``late_s`` ago (it waited behind the callback)?

        Age = receipt time minus the router's timestamp, less the smallest such difference seen so far
        (which absorbs a constant clock offset between hosts).
        """
        ts = sample.timestamp
        if ts is None or self.late_s is None:
            return False
        try:
            # ns from the NTP64 time: a third of the cost of get_time()'s datetime, once a tick
            lag = (time.time_ns() - ts.get_time_as_ntp64().as_nanos()) * 1e-9
        except Exception:  # an unreadable timestamp is no reason to delay the sample
            return False
        if self._min_lag is None or lag < self._min_lag:
            self._min_lag = lag
        return lag - self._min_lag > self.late_s

    def on_sample(self, sample: zenoh.Sample) -> None:
        """Lockstep callback: answer a fresh sample at once, park a late one for the drone thread.

        A late sample is decoded before it is parked, so a bad payload is rejected (and counted) here
        and can never displace good detections waiting in the park: only newer good detections do.
        """
        if not self._late(sample):
            self.on_detections(sample)
            return
        det = self._decode(sample)
        if det is None:
            return
        with self._park_cond:
            if self._parked is not None:
                self.superseded += 1  # one of the two is never answered
                if det.tick <= self._parked.tick:
                    return  # older than what is parked already
            self._parked = det
            self._park_cond.notify()

    def serve_parked(self) -> None:
        """Lockstep: answer the newest parked detections whenever there are some, until :meth:`stop`."""
        while True:
            with self._park_cond:
                while self._parked is None and not self._closing:
                    self._park_cond.wait()
                if self._closing:
                    return
                det, self._parked = self._parked, None
            self.answer(det)

    def stop(self) -> None:
        """End :meth:`serve_parked`."""
        with self._park_cond:
            self._closing = True
            self._park_cond.notify_all()

    def _decode(self, sample: zenoh.Sample) -> Detections | None:
        """The sample's detections; a bad payload is logged once per key, counted and dropped (None)."""
        try:
            return messages.decode_detections(sample.payload.to_bytes())
        except DecodeError as exc:
            self.rejects.reject(self.key, exc)
        except Exception as exc:  # on Zenoh's thread: nothing may escape
            self.rejects.reject(self.key, f"unreadable sample: {exc!r}")
        return None

    def on_detections(self, sample: zenoh.Sample) -> None:
        """Decode and answer one detections sample; a bad payload is logged once per key and dropped."""
        det = self._decode(sample)
        if det is not None:
            self.answer(det)

    def answer(self, det: Detections) -> None:
        """Compute and publish the command for ``det``, unless newer detections were answered already."""
        with self._lock:
            if det.tick <= self._last_tick:
                self.superseded += 1
                return  # never answer older detections after newer ones
            self._last_tick = det.tick
            try:
                cmd = self.controller.step(det)
            except Exception as exc:  # never let one bad tick kill the drone's software
                self.rejects.reject(self.key, f"controller failed: {exc!r}")
                return
            if self.delay:
                time.sleep(self.delay)
            try:
                self.publisher.put(messages.encode_cmd(cmd))
            except Exception as exc:  # the session is closing under us
                self.rejects.reject(self.key, f"cannot publish: {exc!r}")
                return
            self.answered += 1

    def serve_ring(self, subscriber: zenoh.Subscriber) -> None:
        """Realtime: answer the newest detections held by ``subscriber``'s ring until it is undeclared."""
        handler = subscriber.handler  # recv on the handler, not the subscriber: see the notes on borrows
        while True:
            try:
                sample = handler.recv()
            except zenoh.ZError:  # undeclared: this drone is shutting down
                return
            before = self._last_tick
            self.on_detections(sample)
            if before >= 0 and self._last_tick > before + 1:
                self.superseded += self._last_tick - before - 1  # replaced in the ring before an answer


class DroneAgent:
    """One drone's agent over a session of its own: declare, serve, and close.

    Parameters
    ----------
    session : zenoh.Session
        This drone's client session (this object closes it).
    run : str
        Run id.
    drone_id : int
        The drone.
    scenario : Scenario
        The run's scenario, as the world serves it.
    delay : float
        Test hook, see :data:`DELAY_ENV`.
    """

    def __init__(
        self, session: zenoh.Session, run: str, drone_id: int, scenario: Scenario, delay: float = 0.0
    ) -> None:
        self.session = session
        self.run = run
        self.id = drone_id
        self.mode = scenario.mode
        self.publisher = transport.block_publisher(session, keys.cmd(run, drone_id))
        self.agent = Agent(
            scenario.drone_controller(drone_id), self.publisher, keys.detections(run, drone_id), delay
        )
        self.world = discovery.WorldWatch(session, run)
        self._thread: threading.Thread | None = None
        key = keys.detections(run, drone_id)
        if self.mode == "realtime":
            self.subscriber = session.declare_subscriber(key, zenoh.handlers.RingChannel(1))
            self._thread = threading.Thread(
                target=self.agent.serve_ring, args=(self.subscriber,), name=f"drone-{drone_id}", daemon=True
            )
            self._thread.start()
        else:
            self.agent.late_s = LATE_S
            self._thread = threading.Thread(
                target=self.agent.serve_parked, name=f"drone-{drone_id}", daemon=True
            )
            self._thread.start()
            self.subscriber = session.declare_subscriber(
                key, zenoh.handlers.Callback(self.agent.on_sample, indirect=False)
            )
        # The token goes up last: once the world sees it, this agent is ready to answer.
        self.token = session.liveliness().declare_token(keys.drone_alive(run, drone_id))

    def close(self) -> None:
        """Withdraw the token, stop answering, close the session."""
        try:
            self.token.undeclare()
            self.subscriber.undeclare()
            self.agent.stop()
            if self._thread is not None:
                self._thread.join(timeout=5.0)
            self.publisher.undeclare()
            self.world.close()
        except zenoh.ZError as exc:
            log.debug("drone %d: closing: %s", self.id, exc)
        finally:
            self.session.close()


def parse_ids(ids: list[int] | None, ranges: list[str] | None) -> list[int]:
    """The drone ids of ``--id I`` (repeatable) and ``--ids A-B[,C...]``, in order, without duplicates.

    Raises
    ------
    ValueError
        On a malformed range or when no id is given.
    """
    out: list[int] = list(ids or [])
    for text in ranges or []:
        for part in text.split(","):
            part = part.strip()
            if not part:
                continue
            lo, sep, hi = part.partition("-")
            try:
                a, b = int(lo), int(hi) if sep else int(lo)
            except ValueError:
                raise ValueError(f"--ids {text!r}: {part!r} is not an id or a range A-B") from None
            if b < a:
                raise ValueError(f"--ids {text!r}: empty range {part!r}")
            out.extend(range(a, b + 1))
    if not out:
        raise ValueError("give at least one drone: --id I or --ids A-B")
    return list(dict.fromkeys(out))


def load_drone_credentials(path: str | None, ids: list[int]) -> dict[int, credentials.Credentials | None]:
    """Each drone's credentials: from ``path`` or from the environment (one drone only).

    ``path`` may hold one drone's part (``{"user", "password"}``, as ``swarm credentials`` writes
    ``drone-<id>.json``; one drone only) or several drones' (``{"drones": {"<id>": {"user",
    "password"}}}``, as a run's ``run.json`` or the group file ``swarm run`` writes).

    Raises
    ------
    TransportError
        If the file cannot be read or lacks a drone.
    """
    if path is None:
        env = credentials.Credentials.from_env()
        if env is not None and len(ids) > 1:
            raise TransportError("one drone's credentials in the environment cannot serve several drones")
        return dict.fromkeys(ids, env)
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
        if not isinstance(data, dict):
            raise ValueError("not a JSON object")
        if "drones" not in data:
            if len(ids) > 1:
                raise ValueError("several drones need a 'drones' map of id -> {user, password}")
            return {ids[0]: credentials.Credentials.from_dict(data)}
        drones = dict(data["drones"])
        out: dict[int, credentials.Credentials | None] = {}
        for i in ids:
            if str(i) not in drones:
                raise ValueError(f"no credentials for drone {i}")
            out[i] = credentials.Credentials.from_dict(drones[str(i)])
        return out
    except (OSError, ValueError, TypeError) as exc:
        raise TransportError(f"credentials file {path}: {exc}") from exc


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="swarm agent", description="Run one drone's agent (or several drones').")
    p.add_argument("--id", type=int, action="append", help="drone id (repeat for several drones)")
    p.add_argument("--ids", action="append", help="drone ids as ranges, e.g. 0-9 or 0-4,7")
    p.add_argument("--connect", required=True, help="the world's Zenoh endpoint, e.g. tcp/10.0.0.1:7447")
    p.add_argument("--run", help="run id (default: the one run served at the endpoint)")
    p.add_argument(
        "--credentials",
        help="credentials file: one drone's, or a 'drones' map for several (default: $SWARM_ZENOH_USER/PASSWORD)",
    )
    p.add_argument("--start-timeout", type=float, default=60.0, help="bound on finding the world, s")
    return p


def _start_drone(
    args: argparse.Namespace, drone_id: int, creds: credentials.Credentials | None
) -> DroneAgent:
    """Connect, find the run and its scenario, declare: one drone's agent, on a session of its own."""
    session = discovery.connect(args.connect, creds, what=f"drone {drone_id}", timeout=args.start_timeout)
    try:
        run, config = discovery.join_run(session, args.run, timeout=args.start_timeout)
        scenario = scenario_from_map(config, source="config")
        if drone_id not in scenario.drone_ids:
            raise _NoSuchDroneError(f"run {run} has no drone {drone_id} (drones: {list(scenario.drone_ids)})")
        delay = float(os.environ.get(DELAY_ENV, "0") or 0)
        drone = DroneAgent(session, run, drone_id, scenario, delay)
    except BaseException:
        session.close()
        raise
    emit_status("ready", run=run, drone=drone_id)
    log.info(
        "drone %d ready in run %s (%s, %s, cbf %s)",
        drone_id,
        run,
        scenario.mode,
        scenario.task.kind,
        scenario.cbf_enabled,
    )
    return drone


class _NoSuchDroneError(SwarmError):
    """The run has no drone of that id."""


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``python -m drone_agent`` and ``swarm agent``."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        ids = parse_ids(args.id, args.ids)
    except ValueError as exc:
        parser.error(str(exc))
    setup_logging(f"agent-{ids[0]}" if len(ids) == 1 else f"agents-{ids[0]}-{ids[-1]}")
    stop = threading.Event()
    install_signal_handlers(stop)
    drones: list[DroneAgent] = []
    try:
        creds = load_drone_credentials(args.credentials, ids)
        for i in ids:
            drones.append(_start_drone(args, i, creds[i]))
        while not stop.is_set() and not all(d.world.gone.is_set() for d in drones):
            stop.wait(0.2)
        for d in drones:
            a = d.agent
            log.info(
                "drone %d: world gone: answered %d ticks, rejected %d samples (%d detections superseded)",
                d.id,
                a.answered,
                a.rejects.total,
                a.superseded,
            )
        return 0
    except _NoSuchDroneError as exc:
        log.error("%s", exc)
        return 2
    except SwarmError as exc:
        return client_exit_code(log, exc)
    finally:
        for d in drones:
            d.close()
