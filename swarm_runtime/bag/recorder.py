"""The recorder process (``swarm record``): every sample of a run into one MCAP file, losing none.

It subscribes to ``swarm/<run>/**`` before announcing itself, stamps and queues each sample as it arrives
(log time = its wall clock at receipt; publish time = the router's timestamp when the sample carries one)
and writes the queue from a thread of its own, so that a slow disk never stalls Zenoh's delivery; it
flushes the open chunk at least every second, records liveliness changes of the run's processes, and finishes
the file when the world's token goes away, or on SIGINT / SIGTERM.
"""

from __future__ import annotations

import argparse
import logging
import threading
import time

import msgpack
import zenoh

from swarm_runtime.bag.recording import QueuedWriter, RecordingWriter
from swarm_runtime.errors import SwarmError
from swarm_runtime.process import client_exit_code, emit_status, install_signal_handlers, setup_logging
from swarm_runtime.scenario import scenario_from_map
from swarm_runtime.wire import discovery, keys

log = logging.getLogger("recorder")

#: After the world's token goes, keep draining this long: samples routed just before it may still land.
DRAIN_S = 0.3
#: Flush the open chunk at least this often, s (a kill loses at most this much at low rates).
FLUSH_EVERY_S = 1.0


def sample_publish_time_ns(sample: zenoh.Sample) -> int | None:
    """The sample's Zenoh timestamp in ns since the epoch, if it carries one.

    Read as the NTP64 time's nanoseconds (``get_time_as_ntp64().as_nanos()``: 3 us a sample here, where
    ``get_time()``'s datetime took 10-18 us, on the world's tick thread for every command)."""
    ts = sample.timestamp
    if ts is None:
        return None
    try:
        return int(ts.get_time_as_ntp64().as_nanos())
    except Exception:  # a timestamp we cannot read is no reason to lose the sample
        return None


class Recorder:
    """Writes samples of one run into a :class:`RecordingWriter` through a :class:`QueuedWriter`.

    Zenoh's callbacks only stamp each sample and queue it; the queued writer's thread does the file I/O
    (a callback that waits on the disk stalls Zenoh's delivery to this session).
    """

    def __init__(self, writer: RecordingWriter) -> None:
        self.queue = QueuedWriter(writer, flush_every_s=FLUSH_EVERY_S, name="recorder-writer")
        self.writer = writer

    @property
    def closed(self) -> bool:
        return self.queue.closed

    @property
    def write_errors(self) -> int:
        return self.queue.write_errors

    def on_sample(self, sample: zenoh.Sample) -> None:
        self.queue.put(
            str(sample.key_expr), sample.payload.to_bytes(), time.time_ns(), sample_publish_time_ns(sample)
        )

    def on_liveliness(self, sample: zenoh.Sample) -> None:
        alive = sample.kind == zenoh.SampleKind.PUT
        self.queue.put(str(sample.key_expr), msgpack.packb({"alive": alive}), time.time_ns(), None)

    def flush(self) -> None:
        """Write what is queued and close the open chunk, so a kill loses as little as possible."""
        self.queue.flush()

    def close(self) -> None:
        """Stop taking samples, write what is queued, and finish the file (summary, index, metadata)."""
        self.queue.close(written_by="swarm record")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="swarm record", description="Record every message of a run to MCAP.")
    p.add_argument("--connect", required=True, help="the world's Zenoh endpoint")
    p.add_argument("--out", required=True, help="MCAP file to write")
    p.add_argument("--run", help="run id (default: the one run served at the endpoint)")
    p.add_argument("--credentials", help="recorder credentials file (default: $SWARM_ZENOH_USER/PASSWORD)")
    p.add_argument("--start-timeout", type=float, default=60.0, help="bound on finding the world, s")
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``python -m swarm_runtime.bag.recorder`` and ``swarm record``."""
    args = build_parser().parse_args(argv)
    setup_logging("recorder")
    stop = threading.Event()
    install_signal_handlers(stop)
    try:
        creds = discovery.load_credentials(args.credentials)
        session = discovery.connect(args.connect, creds, what="recorder", timeout=args.start_timeout)
    except SwarmError as exc:
        log.error("%s", exc)
        return 1
    recorder: Recorder | None = None
    try:
        run, config = discovery.join_run(session, args.run, timeout=args.start_timeout)
        scenario_toml = scenario_from_map(config, source="config").to_toml()
        recorder = Recorder(RecordingWriter(args.out, scenario_toml=scenario_toml))
        with (
            discovery.WorldWatch(session, run) as world,
            session.declare_subscriber(keys.run_all(run), recorder.on_sample),
            session.liveliness().declare_subscriber(keys.run_all(run), recorder.on_liveliness, history=True),
        ):
            token = session.liveliness().declare_token(keys.recorder_alive(run))
            emit_status("ready", run=run, out=args.out)
            log.info("recording run %s to %s", run, args.out)
            try:
                while not world.gone.wait(FLUSH_EVERY_S) and not stop.is_set():
                    recorder.flush()
                if world.gone.is_set():
                    time.sleep(DRAIN_S)
            finally:
                token.undeclare()
        recorder.close()
        log.info(
            "wrote %d messages on %d channels to %s",
            recorder.writer.total,
            len(recorder.writer.counts),
            args.out,
        )
        emit_status("closed", messages=recorder.writer.total, out=args.out)
        return 0
    except SwarmError as exc:
        return client_exit_code(log, exc)
    finally:
        if recorder is not None:
            recorder.close()
        session.close()


if __name__ == "__main__":
    raise SystemExit(main())
