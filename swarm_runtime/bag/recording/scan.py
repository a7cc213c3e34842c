"""Sequential scan of a possibly truncated MCAP file: what the reader of a cut file and recovery share."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO

from mcap.records import (
    Chunk,
    DataEnd,
    Footer,
    Header,
    McapRecord,
)
from mcap.stream_reader import StreamReader, breakup_chunk

from swarm_runtime.bag.recording.layout import MAGIC
from swarm_runtime.errors import RecordingError


@dataclass
class ScanState:
    """What a sequential scan of a (possibly truncated) MCAP found, filled in while iterating."""

    size: int
    header: Header | None = None
    chunks: int = 0
    corrupt_chunks: int = 0
    data_end: bool = False
    footer: bool = False
    complete: bool = False  # footer and trailing magic read
    good_end: int = 0  # file offset just past the last complete record
    error: str | None = None

    @property
    def truncated(self) -> bool:
        return not self.complete

    @property
    def lost_bytes(self) -> int:
        # Bytes after the last complete record; none count once the data section is complete (a cut
        # summary loses no data: it is rebuilt).
        if self.complete or self.data_end:
            return 0
        return max(0, self.size - self.good_end)


def check_file(path: Path) -> int:
    """Return the size of ``path`` if it exists, is a file, is non-empty and starts with the MCAP magic."""
    if not path.exists():
        raise RecordingError(f"{path}: no such file")
    if not path.is_file():
        raise RecordingError(f"{path}: not a regular file")
    size = path.stat().st_size
    if size == 0:
        raise RecordingError(f"{path}: empty file (not an MCAP recording)")
    try:
        with open(path, "rb") as fh:
            head = fh.read(len(MAGIC))
    except OSError as exc:
        raise RecordingError(f"{path}: cannot read ({exc.strerror or exc})") from exc
    if head != MAGIC:
        raise RecordingError(f"{path}: not an MCAP file (bad magic {head[:8]!r})")
    return size


def scan(fh: IO[bytes], state: ScanState) -> Iterator[tuple[McapRecord, bool]]:
    """Yield ``(record, in_data_section)`` for every complete record of ``fh``, chunks broken up.

    Stops quietly at the first record that cannot be read (a truncated tail, garbage) and notes why in
    ``state``. A chunk is yielded only once it has been read whole, so its messages come all or none.
    """
    reader = StreamReader(fh, emit_chunks=True, record_size_limit=max(state.size, 1))
    records = reader.records
    state.good_end = len(MAGIC)
    while True:
        try:
            record = next(records)
        except StopIteration:
            state.complete = state.footer
            state.good_end = fh.tell()
            return
        except Exception as exc:  # EndOfFile, struct.error, RecordLengthLimitExceeded, InvalidMagic, ...
            state.error = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
            return
        state.good_end = fh.tell()
        in_data = not state.data_end
        if isinstance(record, Chunk):
            try:
                inner = breakup_chunk(record, validate_crc=True)
            except Exception:
                state.corrupt_chunks += 1
                continue
            state.chunks += 1
            for item in inner:
                yield item, in_data
            continue
        if isinstance(record, Header):
            state.header = record
        elif isinstance(record, DataEnd):
            state.data_end = True
        elif isinstance(record, Footer):
            state.footer = True
        yield record, in_data
