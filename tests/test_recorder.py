"""The recorder's queue: Zenoh's callback never waits on the disk, and nothing queued is lost."""

from __future__ import annotations

import threading
import time
from pathlib import Path
from types import SimpleNamespace

from swarm_runtime.bag.recorder import Recorder
from swarm_runtime.bag.recording import Recording, RecordingWriter


class _Payload:
    def __init__(self, data: bytes) -> None:
        self._data = data

    def to_bytes(self) -> bytes:
        return self._data


def _sample(key: str, data: bytes) -> SimpleNamespace:
    return SimpleNamespace(key_expr=key, payload=_Payload(data), timestamp=None)


class _StallingWriter(RecordingWriter):
    """A real writer whose first write stalls, as a disk under load does."""

    def __init__(self, path: Path, stall_s: float) -> None:
        super().__init__(path)
        self.stall_s = stall_s
        self.stalled = threading.Event()

    def write(self, *args, **kwargs) -> None:
        if not self.stalled.is_set():
            self.stalled.set()
            time.sleep(self.stall_s)
        super().write(*args, **kwargs)


def test_a_stalled_disk_does_not_stall_the_callback_and_loses_nothing(tmp_path: Path) -> None:
    out = tmp_path / "stall.mcap"
    recorder = Recorder(_StallingWriter(out, stall_s=1.0))
    keys = [f"swarm/r/drone/{i}/cmd" for i in range(3)]
    slowest = 0.0
    n = 2000
    for k in range(n):
        t0 = time.perf_counter()
        recorder.on_sample(_sample(keys[k % 3], b"\x81\xa1k" + k.to_bytes(4, "big")))
        slowest = max(slowest, time.perf_counter() - t0)
        if k == 10:
            assert recorder.writer.stalled.wait(5.0)  # the writer thread is now inside its 1 s stall
    # Every callback returned at once, although the writer spent a second on one write.
    assert slowest < 0.2, slowest
    recorder.close()
    rec = Recording.open(out)
    assert not rec.truncated
    got = [m.payload for m in rec.messages()]
    assert len(got) == n
    assert sorted(got) == sorted(b"\x81\xa1k" + k.to_bytes(4, "big") for k in range(n))


def test_samples_after_close_are_not_taken(tmp_path: Path) -> None:
    out = tmp_path / "closed.mcap"
    recorder = Recorder(RecordingWriter(out))
    recorder.on_sample(_sample("swarm/r/world/state", b"\x80"))
    recorder.close()
    recorder.on_sample(_sample("swarm/r/world/state", b"\x80"))  # ignored, no error
    recorder.close()  # idempotent
    assert len(list(Recording.open(out).messages())) == 1


def test_a_stop_signal_during_the_queue_write_loses_no_sample(tmp_path: Path) -> None:
    """The world writes its recording queue on its main thread, where the processes' SIGTERM handler raises
    SystemExit. A signal that lands while a sample is being written is held until the batch is written
    (process.stop_signals_deferred, as the world wraps its write): no sample taken off the queue is lost (an
    interrupted run's recording once missed one command so), and the stop still comes, right after."""
    import os
    import signal

    from swarm_runtime.bag.recording import QueuedWriter
    from swarm_runtime.process import install_signal_handlers, stop_signals_deferred

    out = tmp_path / "interrupted.mcap"
    queued = QueuedWriter(RecordingWriter(out), threaded=False)
    real_write = queued.writer.write
    calls = []

    def write_and_get_killed(*args, **kwargs):
        calls.append(args[0])
        if len(calls) == 1:
            os.kill(os.getpid(), signal.SIGTERM)  # lands in the middle of the batch
            time.sleep(0.05)  # time for the handler to run here, mid-write
        return real_write(*args, **kwargs)

    queued.writer.write = write_and_get_killed  # type: ignore[method-assign]
    previous = {sig: signal.getsignal(sig) for sig in (signal.SIGTERM, signal.SIGINT)}
    install_signal_handlers()
    try:
        for k in range(5):
            queued.put(f"swarm/r/drone/{k}/cmd", b"\x80", time.time_ns())
        stopped = False
        try:
            with stop_signals_deferred():
                queued.write_pending()
        except SystemExit as exc:
            stopped = exc.code == 128 + signal.SIGTERM
        assert stopped, "the held SIGTERM was never raised"
        assert len(calls) == 5  # the whole batch was written before it
        queued.close()
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    rec = Recording.open(out)
    assert sorted(m.topic for m in rec.messages()) == [f"swarm/r/drone/{k}/cmd" for k in range(5)]
