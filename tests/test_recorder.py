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
