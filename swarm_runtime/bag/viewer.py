"""``swarm view``: a run served live to Foxglove over its WebSocket protocol, by a read-only Zenoh client.

The viewer connects to the run's router like the recorder (its own ``viewer`` credentials may read
everything of the run and write nothing), subscribes to ``swarm/<run>/**`` and serves what
:class:`~swarm_runtime.bag.scene.SceneBuilder` makes of it (the same scene and channels as ``swarm export
--foxglove``) with ``foxglove-sdk``'s WebSocket server.

It never slows the run. Its Zenoh callback only appends the sample to a bounded queue (full: the oldest
is dropped and counted) and returns; a worker thread drains the queue into the newest sample per key and,
at most ``--rate`` times a second, decodes those newest samples and logs them (a lockstep run ticks
faster than any screen: older samples of a key are superseded, and counted; a flight's supervisor events,
``world/events``, are never superseded: each is published). The server keeps a bounded
backlog per client and drops a slow client's oldest messages itself, so no client can hold the viewer
up either. It exits when the world's liveliness token goes, or on SIGINT / SIGTERM, and then reports what
it received, published and dropped (a log line and an ``@swarm`` status line ``closed``).
"""

from __future__ import annotations

import argparse
import logging
import socket
import threading
import time
from collections import deque
from dataclasses import asdict, dataclass
from typing import Any

import zenoh

from swarm_runtime.bag.scene import Item, SceneBuilder
from swarm_runtime.bag.scene_channels import FoxgloveChannels, write_layout
from swarm_runtime.errors import DecodeError, SwarmError
from swarm_runtime.process import (
    RejectLog,
    client_exit_code,
    emit_status,
    install_signal_handlers,
    setup_logging,
)
from swarm_runtime.scenario import scenario_from_map
from swarm_runtime.wire import discovery, keys, messages
from swarm_runtime.wire.vehicle_messages import decode_vehicle_report

__all__ = ["DEFAULT_PORT", "DEFAULT_RATE", "LiveView", "ViewCounts", "app_url", "main"]

log = logging.getLogger("viewer")

#: Foxglove's usual WebSocket port.
DEFAULT_PORT = 8765
#: Scene updates a second at most.
DEFAULT_RATE = 30.0
#: Samples the Zenoh callback may queue before the oldest is dropped.
QUEUE_SIZE = 8192
#: After the world's token goes, keep draining this long: samples routed just before it may still land.
DRAIN_S = 0.3
#: Messages the server buffers per client before it drops that client's oldest.
CLIENT_BACKLOG = 1024
#: Bound on stopping the server at exit, s.
STOP_TIMEOUT_S = 2.0

_ORDER = {"detections": 0, "cmd": 1, "world/state": 2, "world/vehicles": 3, "world/events": 4}
#: Keys whose every sample is published (a decision is not superseded by the next one).
_EVERY_SAMPLE = "/world/events"


def app_url(host: str, port: int) -> str:
    """The Foxglove app URL that opens the WebSocket at ``ws://host:port`` (a wildcard bind address is
    named by this machine's host name, which a browser can reach)."""
    if host in ("", "0.0.0.0", "::"):
        host = socket.gethostname()
    return f"https://app.foxglove.dev/?ds=foxglove-websocket&ds.url=ws://{host}:{port}"


@dataclass
class ViewCounts:
    """What the viewer did with the samples it received.

    ``received = published + superseded + dropped_queue + ignored + rejected`` once it has stopped.
    """

    received: int = 0
    published: int = 0
    superseded: int = 0
    dropped_queue: int = 0
    ignored: int = 0
    rejected: int = 0
    scenes: int = 0


class LiveView:
    """The viewer's pipeline: bounded queue -> newest sample per key -> scene builder, at most ``rate`` Hz.

    Parameters
    ----------
    builder : SceneBuilder
        Makes the Foxglove messages.
    sink : FoxgloveChannels
        Where they are logged (a context served by the WebSocket server).
    rate : float
        Scene updates a second at most (> 0).
    queue_size : int, optional
        Bound of the queue the Zenoh callback fills.
    """

    def __init__(
        self, builder: SceneBuilder, sink: FoxgloveChannels, rate: float, queue_size: int = QUEUE_SIZE
    ) -> None:
        self.builder = builder
        self.sink = sink
        self.period = 1.0 / rate
        self.counts = ViewCounts()
        self.rejects = RejectLog(log)
        self._queue: deque[tuple[str, Any]] = deque(maxlen=queue_size)
        self._latest: dict[str, Any] = {}  # key -> the payload (zenoh.ZBytes) of its newest sample
        self._every: list[tuple[str, Any]] = []  # samples of keys whose every sample is published
        self._wake = threading.Event()
        self._stopping = False
        self._initial: tuple[tuple[int, int], ...] | None = None  # handed to the builder by the worker
        self._thread = threading.Thread(target=self._work, name="viewer-scene", daemon=True)
        self._thread.start()

    def on_sample(self, sample: zenoh.Sample) -> None:
        """Zenoh's callback: queue and return (never blocks, never decodes)."""
        q = self._queue
        if len(q) == q.maxlen:
            self.counts.dropped_queue += 1
        q.append((str(sample.key_expr), sample.payload))  # copied out only if it is published
        self.counts.received += 1
        # No wake-up per sample: the worker drains once a frame (waking it for each sample cost the
        # run's processes the GIL and a thread switch per sample).

    def set_initial_edges(self, edges: tuple[tuple[int, int], ...]) -> None:
        """The run's initial edges, learnt after the samples began to flow: the worker hands them to the
        builder before its next frame (the builder is the worker's alone)."""
        self._initial = edges

    def _drain(self) -> None:
        latest, q = self._latest, self._queue
        while q:
            try:
                key, payload = q.popleft()
            except IndexError:  # pragma: no cover - emptied between the test and the pop
                break
            if key.endswith(_EVERY_SAMPLE):
                self._every.append((key, payload))
                continue
            if key in latest:
                self.counts.superseded += 1
            latest[key] = payload

    def _work(self) -> None:
        next_frame = time.monotonic()
        while not self._stopping:
            self._wake.wait(max(0.0, next_frame - time.monotonic()))  # set only to stop
            self._drain()
            next_frame = time.monotonic() + self.period
            if self._latest or self._every:
                self._publish()

    def _publish(self) -> None:
        """Decode the newest sample of every key and log what it makes: detections, then commands, then
        the world state (whose QP summary uses the commands just seen), then a flight's vehicle reports
        and every supervisor event since the last frame, in order."""
        latest, self._latest = self._latest, {}
        every, self._every = self._every, []
        if self._initial is not None:
            self.builder.set_initial(self._initial)
            self._initial = None
        parsed = []
        for n, (key, zbytes) in enumerate([*latest.items(), *every]):
            try:
                _, kind, drone = keys.parse(key)
            except ValueError:
                kind, drone = "", None
            if kind not in _ORDER:
                self.counts.ignored += 1
                continue
            parsed.append((_ORDER[kind], drone if drone is not None else -1, n, kind, key, zbytes.to_bytes()))
        items: list[Item] = []
        scene = False
        for _, drone, _, kind, key, payload in sorted(parsed):
            try:
                if kind == "detections":
                    items += self.builder.detections(drone, messages.decode_detections(payload))
                elif kind == "cmd":
                    items += self.builder.command(drone, messages.decode_cmd(payload))
                elif kind == "world/vehicles":
                    items += self.builder.vehicles(decode_vehicle_report(payload))
                elif kind == "world/events":
                    items += self.builder.event(messages.decode_world_event(payload), time.time_ns())
                else:
                    ws = messages.decode_world_state(payload)
                    now = time.time_ns()
                    items += [self.builder.room(now), *self.builder.world_state(ws, now)]
                    scene = True
            except DecodeError as exc:
                self.counts.rejected += 1
                self.rejects.reject(key, exc)
                continue
            self.counts.published += 1
        self.sink.log(items)
        self.counts.scenes += int(scene)

    def close(self) -> ViewCounts:
        """Stop the worker after it has published what is queued; the counts."""
        self._stopping = True
        self._wake.set()
        self._thread.join(timeout=10.0)
        self._drain()
        if self._latest or self._every:
            self._publish()
        return self.counts


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="swarm view", description="Serve a run live to Foxglove (WebSocket), read-only."
    )
    p.add_argument("--connect", required=True, help="the world's Zenoh endpoint")
    p.add_argument("--run", help="run id (default: the one run served at the endpoint)")
    p.add_argument("--port", type=int, default=DEFAULT_PORT, help="WebSocket port (0: any free port)")
    p.add_argument("--host", default="127.0.0.1", help="WebSocket host to bind (0.0.0.0: every interface)")
    p.add_argument("--credentials", help="viewer credentials file (default: $SWARM_ZENOH_USER/PASSWORD)")
    p.add_argument("--rate", type=float, default=DEFAULT_RATE, help="scene updates a second at most")
    p.add_argument("--layout", metavar="FILE", help="also write the Foxglove layout (JSON) to FILE")
    p.add_argument("--start-timeout", type=float, default=60.0, help="bound on finding the world, s")
    return p


def _start_server(host: str, port: int, run: str, context: Any) -> Any:
    import foxglove

    return foxglove.start_server(
        name=f"swarm {run}",
        host=host,
        port=port,
        context=context,
        message_backlog_size=CLIENT_BACKLOG,
    )


def _stop_server(server: Any, timeout: float = STOP_TIMEOUT_S) -> None:
    """Stop the WebSocket server, waiting at most ``timeout`` s: the server's stop waits for every client to
    take what it has queued, and a client that stopped reading held it 30 s (measured)."""
    stopper = threading.Thread(target=server.stop, name="viewer-stop", daemon=True)
    stopper.start()
    stopper.join(timeout)
    if stopper.is_alive():
        log.warning("a client has not taken its data after %.0f s: leaving without it", timeout)


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``python -m swarm_runtime.bag.viewer`` and ``swarm view``."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not args.rate > 0:
        parser.error(f"--rate must be > 0, got {args.rate}")
    setup_logging("viewer")
    stop = threading.Event()
    install_signal_handlers(stop)
    try:
        creds = discovery.load_credentials(args.credentials)
        session = discovery.connect(args.connect, creds, what="viewer", timeout=args.start_timeout)
    except SwarmError as exc:
        log.error("%s", exc)
        return 1
    view: LiveView | None = None
    server = None
    sink: FoxgloveChannels | None = None
    try:
        run, config = discovery.join_run(session, args.run, timeout=args.start_timeout)
        scenario = scenario_from_map(config, source="config")
        if args.layout:  # over the run's drones: known once its config is
            try:
                write_layout(args.layout, scenario.drone_ids)
            except OSError as exc:
                log.error("cannot write the layout %s: %s", args.layout, exc.strerror or exc)
                return 2
        import foxglove

        context = foxglove.Context()
        builder = SceneBuilder(scenario)
        # Guarded pairs are tick 0's, not those of the first tick we see: ask the world for them (a run
        # not started yet has none to give; then we see its tick 0 ourselves, or ask again below).
        initial = discovery.initial_state(session, run)
        if initial is not None:
            builder.set_initial(initial.edges)
        sink = FoxgloveChannels(context, builder.topics())
        try:
            server = _start_server(args.host, args.port, run, context)
        except Exception as exc:  # the sdk's error: port taken, bad host
            log.error("cannot serve on %s:%d: %s", args.host, args.port, exc)
            return 1
        url = app_url(args.host, server.port)
        view = LiveView(builder, sink, args.rate)
        with (
            discovery.WorldWatch(session, run) as world,
            session.declare_subscriber(keys.run_all(run), view.on_sample),
        ):
            if initial is None and (initial := discovery.initial_state(session, run)) is not None:
                view.set_initial_edges(initial.edges)  # tick 0 went out between the query and now
            print(f"swarm view: run {run} at ws://{args.host}:{server.port}; open {url}", flush=True)
            emit_status("ready", run=run, port=server.port, url=url, ws=f"ws://{args.host}:{server.port}")
            world.wait_gone(stop)
            if world.gone.is_set():
                time.sleep(DRAIN_S)
        return 0
    except SwarmError as exc:
        return client_exit_code(log, exc)
    finally:
        if view is not None:
            counts = view.close()
            log.info(
                "received %d samples: published %d (%d scenes), superseded by newer %d (--rate %g), "
                "dropped %d (queue full), ignored %d, rejected %d; %.2f s of CPU",
                counts.received,
                counts.published,
                counts.scenes,
                counts.superseded,
                args.rate,
                counts.dropped_queue,
                counts.ignored,
                counts.rejected,
                time.process_time(),
            )
            cpu_s = time.process_time()
            emit_status("closed", **asdict(counts), cpu_s=round(cpu_s, 3))
        if sink is not None:
            sink.close()
        if server is not None:
            _stop_server(server)
        session.close()


if __name__ == "__main__":
    raise SystemExit(main())
