"""The drone agent process: its own detections in, its own command out; nothing else crosses its wire.

It subscribes only to ``swarm/<run>/drone/<id>/detections`` (and asks the world for the config once),
runs :class:`~swarm_runtime.controller.DroneController` on the newest message, and publishes only
``swarm/<run>/drone/<id>/cmd``. It exits when the world's liveliness token goes away.
"""

from __future__ import annotations

import argparse
import logging
import os
import threading
import time

import zenoh

from swarm_runtime import discovery, keys, messages, transport
from swarm_runtime.controller import DroneController
from swarm_runtime.errors import DecodeError, ScenarioError, SwarmError
from swarm_runtime.messages import Detections
from swarm_runtime.process import RejectLog, emit_status, install_signal_handlers, setup_logging
from swarm_runtime.scenario import scenario_from_map

log = logging.getLogger("agent")

#: Test hook: seconds to sleep before each answer (a slow agent, for fault tests).
DELAY_ENV = "SWARM_TEST_AGENT_DELAY"


class Agent:
    """Glue between the controller and Zenoh for one drone.

    Zenoh's callback only decodes the detections and parks the newest one (it returns at once, so the
    session's receive thread is never held up); :meth:`serve`, on the main thread, answers them one at a
    time. An agent slower than the world (overloaded, or stopped and resumed) therefore answers the newest
    detections it has, never a backlog of old ones: every command it sends is computed from the freshest
    information it could have. Detections replaced before they were answered are counted in
    ``superseded``. In lockstep at most one is ever outstanding, so nothing changes there.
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
        self._cond = threading.Condition()
        self._newest: Detections | None = None

    def on_detections(self, sample: zenoh.Sample) -> None:
        """Decode and park as the newest detections; a bad payload is logged once per key and dropped."""
        try:
            det = messages.decode_detections(sample.payload.to_bytes())
        except DecodeError as exc:
            self.rejects.reject(self.key, exc)
            return
        with self._cond:
            if self._newest is not None:
                self.superseded += 1
                if det.tick < self._newest.tick:
                    return  # never trade newer detections for older ones
            self._newest = det
            self._cond.notify()

    def take(self, timeout: float) -> Detections | None:
        """The newest unanswered detections, waiting at most ``timeout`` s for some (None if none came)."""
        with self._cond:
            if self._newest is None:
                self._cond.wait(timeout)
            det, self._newest = self._newest, None
            return det

    def answer(self, det: Detections) -> None:
        """Control and publish the command for ``det``."""
        try:
            cmd = self.controller.step(det)  # the warm start is sequential state: one thread only
        except Exception as exc:  # never let one bad tick kill the drone's software
            self.rejects.reject(self.key, f"controller failed: {exc!r}")
            return
        if self.delay:
            time.sleep(self.delay)
        self.publisher.put(messages.encode_cmd(cmd))
        self.answered += 1

    def serve(self, world: discovery.WorldWatch, stop: threading.Event, poll: float = 0.2) -> None:
        """Answer detections until the world is gone or ``stop`` is set (checked every ``poll`` s)."""
        while not world.gone.is_set() and not stop.is_set():
            det = self.take(poll)
            if det is not None:
                self.answer(det)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="swarm agent", description="Run one drone's agent.")
    p.add_argument("--id", type=int, required=True, help="drone id")
    p.add_argument("--connect", required=True, help="the world's Zenoh endpoint, e.g. tcp/10.0.0.1:7447")
    p.add_argument("--run", help="run id (default: the one run served at the endpoint)")
    p.add_argument(
        "--credentials", help="this drone's credentials file (default: $SWARM_ZENOH_USER/PASSWORD)"
    )
    p.add_argument("--start-timeout", type=float, default=60.0, help="bound on finding the world, s")
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``python -m drone_agent`` and ``swarm agent``."""
    args = build_parser().parse_args(argv)
    log_ = setup_logging(f"agent-{args.id}")
    stop = threading.Event()
    install_signal_handlers(stop)
    try:
        creds = discovery.load_credentials(args.credentials)
        session = discovery.connect(args.connect, creds, what=f"drone {args.id}", timeout=args.start_timeout)
    except SwarmError as exc:
        log_.error("%s", exc)
        return 1
    try:
        run = (
            keys.check_run_id(args.run)
            if args.run
            else discovery.discover_run(session, timeout=args.start_timeout)
        )
        scenario = scenario_from_map(
            discovery.fetch_config(session, run, timeout=args.start_timeout), source="config"
        )
        if args.id not in scenario.drone_ids:
            log_.error("run %s has no drone %d (drones: %s)", run, args.id, list(scenario.drone_ids))
            return 2
        controller = DroneController(scenario, args.id)
        delay = float(os.environ.get(DELAY_ENV, "0") or 0)
        publisher = transport.block_publisher(session, keys.cmd(run, args.id))
        agent = Agent(controller, publisher, keys.detections(run, args.id), delay)
        with (
            discovery.WorldWatch(session, run) as world,
            session.declare_subscriber(keys.detections(run, args.id), agent.on_detections),
        ):
            # The token goes up last: once the world sees it, this agent is ready to answer.
            token = session.liveliness().declare_token(keys.drone_alive(run, args.id))
            emit_status("ready", run=run, drone=args.id)
            log_.info(
                "drone %d ready in run %s (%s, cbf %s)",
                args.id,
                run,
                scenario.task.kind,
                scenario.cbf_enabled,
            )
            try:
                agent.serve(world, stop)
            finally:
                token.undeclare()
                publisher.undeclare()
        log_.info(
            "world gone: answered %d ticks, rejected %d samples (%d detections superseded before an answer)",
            agent.answered,
            agent.rejects.total,
            agent.superseded,
        )
        return 0
    except ScenarioError as exc:
        log_.error("the run's config is not a valid scenario: %s", exc)
        return 2
    except SwarmError as exc:
        log_.error("%s", exc)
        return 1
    finally:
        session.close()
