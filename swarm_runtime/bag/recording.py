"""MCAP writing, reading and recovery: the recording layer of DESIGN.md ("MCAP layout").

A recording holds one channel per Zenoh key (topic = the full key, ``message_encoding = "msgpack"``), one
``jsonschema`` schema per message kind (keys that carry no message kind, such as liveliness tokens, get
``schema_id = 0``), the resolved scenario as a metadata record ``scenario`` (key ``toml``) and as an
attachment ``scenario.toml``. ``log_time`` is the recorder's wall clock at receipt (ns) and
``publish_time`` the sender's time when the sample carries one, else ``log_time``.

Three entry points:

* :class:`RecordingWriter` writes a recording; it closes a chunk every ``chunk_size`` bytes and at least
  every ``flush_every`` messages, so a recorder killed mid-run loses at most the chunk it had open.
* :class:`Recording` reads one back for analysis, including a truncated one (a recorder that was killed):
  it then reads every complete chunk and sets :attr:`Recording.truncated`.
* :func:`recover` rebuilds a finished, indexed MCAP file from a possibly truncated one.

This module imports neither Zenoh nor anything from the controller: only :mod:`mcap`, :mod:`messages`,
:mod:`keys` and :mod:`errors`.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import tempfile
import threading
import time
from collections import Counter, deque
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, NamedTuple

from mcap.exceptions import UnsupportedCompressionError
from mcap.reader import SeekingReader
from mcap.records import (
    Attachment,
    Channel,
    Chunk,
    DataEnd,
    Footer,
    Header,
    McapRecord,
    Message,
    Metadata,
    Schema,
)
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType, Writer

from swarm_runtime.errors import DecodeError, RecordingError
from swarm_runtime.wire import keys, messages

_log = logging.getLogger("recording")

__all__ = [
    "ATTACHMENT_MEDIA_TYPE",
    "ATTACHMENT_NAME",
    "MESSAGE_ENCODING",
    "PROFILE",
    "RECORDER_METADATA",
    "SCENARIO_METADATA",
    "SCHEMA_ENCODING",
    "ChannelInfo",
    "RecordedMessage",
    "Recording",
    "QueuedWriter",
    "RecordingWriter",
    "RecoverReport",
    "recover",
]

#: Metadata record written at close: messages, channels, and who wrote the file ("world" / "swarm record").
RECORDER_METADATA = "recorder"
#: MCAP header profile of a swarm recording.
PROFILE = "swarm"
#: Message encoding of every channel.
MESSAGE_ENCODING = "msgpack"
#: Encoding of every schema.
SCHEMA_ENCODING = "jsonschema"
#: Name of the metadata record holding the scenario (under the key ``toml``).
SCENARIO_METADATA = "scenario"
#: Name and media type of the scenario attachment.
ATTACHMENT_NAME = "scenario.toml"
ATTACHMENT_MEDIA_TYPE = "application/toml"

_MAGIC = bytes((137, 77, 67, 65, 80, 48, 13, 10))


def _default_library() -> str:
    # Imported lazily: the package __init__ may one day import this module.
    from swarm_runtime import __version__

    return f"swarm_runtime {__version__}"


# ================================================================================================ writing


class RecordingWriter:
    """Write a swarm recording (MCAP) incrementally; a context manager.

    Parameters
    ----------
    path : str or os.PathLike
        File to create (overwritten if it exists; missing parent directories are created).
    scenario_toml : str, optional
        The resolved scenario as TOML text; same as calling :meth:`set_scenario` right away.
    chunk_size : int
        Uncompressed chunk size in bytes at which a chunk is closed and written (default 64 KiB).
        Smaller chunks lose less when the process is killed, at some cost in compression.
    flush_every : int
        Close the open chunk and flush the file every this many messages (0: only by size).
    profile : str
        MCAP header profile.
    library : str, optional
        MCAP header library string; default ``"swarm_runtime <version>"``.

    Raises
    ------
    RecordingError
        If the file cannot be created or a parameter is invalid.

    Notes
    -----
    Channels and schemas are created on a key's first message. Sequence numbers count the messages of
    each channel from 0. Nothing here is thread-safe: call it from one thread.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        scenario_toml: str | None = None,
        chunk_size: int = 64 * 1024,
        flush_every: int = 1000,
        profile: str = PROFILE,
        library: str | None = None,
    ) -> None:
        if isinstance(chunk_size, bool) or not isinstance(chunk_size, int) or chunk_size < 1:
            raise RecordingError(f"chunk_size must be a positive integer, got {chunk_size!r}")
        if isinstance(flush_every, bool) or not isinstance(flush_every, int) or flush_every < 0:
            raise RecordingError(f"flush_every must be an integer >= 0, got {flush_every!r}")
        self._path = Path(path)
        self._flush_every = flush_every
        self._closed = False
        self._scenario_set = False
        # topic -> [channel_id, next sequence number]
        self._channels: dict[str, list[int]] = {}
        self._schema_ids: dict[str, int] = {}
        self._total = 0
        self._since_flush = 0
        try:
            self._path.parent.mkdir(parents=True, exist_ok=True)
            self._fh: IO[bytes] = open(self._path, "wb")  # noqa: SIM115 - closed in close()
        except OSError as exc:
            raise RecordingError(f"{self._path}: cannot create recording ({exc.strerror or exc})") from exc
        try:
            try:
                self._writer = Writer(self._fh, chunk_size=chunk_size, compression=CompressionType.ZSTD)
            except UnsupportedCompressionError:
                self._writer = Writer(self._fh, chunk_size=chunk_size, compression=CompressionType.NONE)
            self._writer.start(
                profile=profile, library=library if library is not None else _default_library()
            )
            self._fh.flush()
        except Exception as exc:
            self._fh.close()
            self._closed = True
            raise RecordingError(f"{self._path}: cannot start recording ({exc})") from exc
        if scenario_toml is not None:
            self.set_scenario(scenario_toml)

    # -------------------------------------------------------------------------------------- properties

    @property
    def path(self) -> Path:
        """The file being written."""
        return self._path

    @property
    def closed(self) -> bool:
        """True once :meth:`close` has run."""
        return self._closed

    @property
    def counts(self) -> dict[str, int]:
        """Messages written so far, per topic."""
        return {topic: state[1] for topic, state in self._channels.items()}

    @property
    def total(self) -> int:
        """Messages written so far, all topics."""
        return self._total

    # -------------------------------------------------------------------------------------- writing

    def _check_open(self, what: str) -> None:
        if self._closed:
            raise RecordingError(f"{self._path}: cannot {what}: the recording is closed")

    def _add_channel(self, key: str) -> list[int]:
        kind = keys.message_kind(key)
        schema_id = 0
        if kind is not None and kind in messages.SCHEMAS:
            schema_id = self._schema_ids.get(kind, 0)
            if schema_id == 0:
                schema = messages.SCHEMAS[kind]
                schema_id = self._writer.register_schema(
                    name=str(schema.get("title", kind)),
                    encoding=SCHEMA_ENCODING,
                    data=json.dumps(schema).encode(),
                )
                self._schema_ids[kind] = schema_id
        channel_id = self._writer.register_channel(
            topic=key, message_encoding=MESSAGE_ENCODING, schema_id=schema_id, metadata={}
        )
        state = [channel_id, 0]
        self._channels[key] = state
        return state

    def write(
        self, key: str, payload: bytes, *, log_time_ns: int, publish_time_ns: int | None = None
    ) -> None:
        """Append one sample.

        Parameters
        ----------
        key : str
            The Zenoh key; it becomes the topic (a channel is created on its first message).
        payload : bytes
            The msgpack payload, stored as is (bytearray and memoryview are accepted).
        log_time_ns : int
            Receipt time (recorder wall clock), ns.
        publish_time_ns : int, optional
            The sender's time, ns; defaults to ``log_time_ns``.

        Raises
        ------
        RecordingError
            If the recording is closed, a time is negative, or the file cannot be written.
        """
        self._check_open("write")
        if publish_time_ns is None:
            publish_time_ns = log_time_ns
        if log_time_ns < 0 or publish_time_ns < 0:
            raise RecordingError(f"{key}: negative timestamp (log {log_time_ns}, publish {publish_time_ns})")
        if not isinstance(payload, bytes):
            payload = bytes(payload)
        try:
            state = self._channels.get(key)
            if state is None:
                if not isinstance(key, str):
                    raise RecordingError(f"key must be a str, got {type(key).__name__}")
                state = self._add_channel(key)
            self._writer.add_message(
                channel_id=state[0],
                log_time=int(log_time_ns),
                data=payload,
                publish_time=int(publish_time_ns),
                sequence=state[1],
            )
            state[1] += 1
            self._total += 1
            self._since_flush += 1
            if self._flush_every and self._since_flush >= self._flush_every:
                self._writer.flush()
                self._since_flush = 0
        except OSError as exc:
            raise RecordingError(f"{self._path}: write failed ({exc.strerror or exc})") from exc

    def flush(self) -> None:
        """Close the open chunk and flush the file (what a recorder calls on a timer at low rates)."""
        self._check_open("flush")
        try:
            self._writer.flush()
        except OSError as exc:
            raise RecordingError(f"{self._path}: flush failed ({exc.strerror or exc})") from exc
        self._since_flush = 0

    def set_scenario(self, toml_text: str) -> None:
        """Store the resolved scenario: metadata ``scenario`` ``{"toml": text}`` and attachment ``scenario.toml``.

        May be called once, at any time before :meth:`close` (the recorder learns the scenario from the
        config message). Call it early: only records written before a crash survive it.

        Raises
        ------
        RecordingError
            If the scenario was already set, the recording is closed, or ``toml_text`` is not a str.
        """
        self._check_open("set the scenario")
        if self._scenario_set:
            raise RecordingError(f"{self._path}: the scenario was already set (it may be set once)")
        if not isinstance(toml_text, str):
            raise RecordingError(f"scenario must be TOML text (str), got {type(toml_text).__name__}")
        now = time.time_ns()
        try:
            self._writer.add_metadata(SCENARIO_METADATA, {"toml": toml_text})
            self._writer.add_attachment(
                create_time=now,
                log_time=now,
                name=ATTACHMENT_NAME,
                media_type=ATTACHMENT_MEDIA_TYPE,
                data=toml_text.encode("utf-8"),
            )
            self._writer.flush()
        except OSError as exc:
            raise RecordingError(f"{self._path}: cannot write the scenario ({exc.strerror or exc})") from exc
        self._scenario_set = True

    def add_metadata(self, name: str, data: Mapping[str, Any]) -> None:
        """Add a metadata record, e.g. recorder statistics at close.

        Parameters
        ----------
        name : str
            Record name (``scenario`` is reserved for :meth:`set_scenario`).
        data : mapping
            Key-value pairs; keys and values are stored as strings (non-str values go through ``str``).

        Raises
        ------
        RecordingError
            If the recording is closed or ``name`` is ``scenario``.
        """
        self._check_open("add metadata")
        if name == SCENARIO_METADATA:
            raise RecordingError(f"metadata name {SCENARIO_METADATA!r} is reserved: use set_scenario()")
        record = {str(k): v if isinstance(v, str) else str(v) for k, v in data.items()}
        try:
            self._writer.add_metadata(str(name), record)
            self._fh.flush()
        except OSError as exc:
            raise RecordingError(f"{self._path}: cannot write metadata ({exc.strerror or exc})") from exc

    def close(self) -> None:
        """Finish the file (last chunk, summary, indexes, footer) and close it; idempotent."""
        if self._closed:
            return
        self._closed = True
        try:
            self._writer.finish()
        except OSError as exc:
            raise RecordingError(f"{self._path}: cannot finish recording ({exc.strerror or exc})") from exc
        finally:
            self._fh.close()

    def __enter__(self) -> RecordingWriter:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def __repr__(self) -> str:
        state = "closed" if self._closed else "open"
        return f"RecordingWriter({str(self._path)!r}, {state}, {self._total} messages)"


class QueuedWriter:
    """A :class:`RecordingWriter` fed through a queue and written by a thread of its own.

    Whoever has a sample (a Zenoh callback in ``swarm record``, the world's main loop in ``swarm world
    --record``) only appends it: the file I/O and compression happen on the writer thread, so a slow
    disk never stalls a callback or a tick (a ~1 s disk stall under load had lost a second of samples
    when callbacks wrote directly). The writer thread also closes the open chunk at least every
    ``flush_every_s`` so that a kill loses little. The queue is unbounded: a minute's stall holds a few MB.

    Parameters
    ----------
    writer : RecordingWriter
        The open recording; this object owns it from now on.
    flush_every_s : float
        Bound on the age of the open chunk, s.
    name : str
        The writer thread's name.
    threaded : bool
        Write from a thread of its own (default), or only in :meth:`write_pending`.

    Notes
    -----
    With ``threaded=False`` there is no thread: the owner calls :meth:`write_pending` at a moment it would
    otherwise wait (the world does, between publishing a tick's detections and blocking for the answers).
    That avoids a second Python thread contending for the GIL with a latency-bound loop (measured: the
    world's writer thread, woken each tick, held the main loop up as the commands came in).
    """

    def __init__(
        self,
        writer: RecordingWriter,
        flush_every_s: float = 1.0,
        name: str = "mcap-writer",
        threaded: bool = True,
    ) -> None:
        self.writer = writer
        self.flush_every_s = flush_every_s
        self.closed = False
        self.write_errors = 0
        self.lock = threading.Lock()  # the writer's: the writer thread, flush and close take it
        self._queue: deque[tuple[str, bytes, int, int | None]] = deque()
        self._wake = threading.Event()
        self._stopping = False
        self._last_flush = time.monotonic()
        self._thread: threading.Thread | None = None
        if threaded:
            self._thread = threading.Thread(target=self._write_loop, name=name, daemon=True)
            self._thread.start()

    def put(
        self,
        key: str,
        payload: bytes,
        log_time_ns: int,
        publish_time_ns: int | None = None,
        wake: bool = True,
    ) -> None:
        """Queue one sample (``wake=False``: leave it for the next :meth:`kick`, one thread wake a batch)."""
        if not self.closed:
            self._queue.append((key, payload, log_time_ns, publish_time_ns))
            if wake:
                self._wake.set()

    def kick(self) -> None:
        """Wake the writer thread for what is queued."""
        self._wake.set()

    def write_pending(self) -> None:
        """Write what is queued on the caller's thread, and close the open chunk when it is due."""
        self._write_queued()
        if time.monotonic() - self._last_flush >= self.flush_every_s:
            self.flush()

    def _write_loop(self) -> None:
        while not self._stopping:
            self._wake.wait(self.flush_every_s)
            self._wake.clear()
            self.write_pending()

    def _write_queued(self) -> None:
        with self.lock:
            while self._queue:
                key, payload, log_time_ns, publish_time_ns = self._queue.popleft()
                if self.writer.closed:
                    continue
                try:
                    self.writer.write(key, payload, log_time_ns=log_time_ns, publish_time_ns=publish_time_ns)
                except RecordingError as exc:  # counted; the rest of the run is still recorded
                    self.write_errors += 1
                    if self.write_errors == 1:
                        _log.error("could not record a sample: %s", exc)

    def flush(self) -> None:
        """Write what is queued and close the open chunk, so a kill loses as little as possible."""
        self._write_queued()
        with self.lock:
            self._last_flush = time.monotonic()
            if not self.writer.closed:
                self.writer.flush()

    def close(self, written_by: str | None = None) -> None:
        """Stop taking samples, write what is queued, and finish the file.

        With ``written_by`` (``"world"`` or ``"swarm record"``), a metadata record ``recorder`` says what
        was written (``messages``, ``channels``) and by whom (``by``)."""
        if self.closed:
            return
        self.closed = True
        self._stopping = True
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout=10.0)
        self._write_queued()
        with self.lock:
            if self.writer.closed:
                return
            if written_by is not None:
                w = self.writer
                w.add_metadata(
                    RECORDER_METADATA,
                    {"messages": str(w.total), "channels": str(len(w.counts)), "by": written_by},
                )
            self.writer.close()


# ================================================================================================ scanning


@dataclass
class _ScanState:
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


def _check_file(path: Path) -> int:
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
            head = fh.read(len(_MAGIC))
    except OSError as exc:
        raise RecordingError(f"{path}: cannot read ({exc.strerror or exc})") from exc
    if head != _MAGIC:
        raise RecordingError(f"{path}: not an MCAP file (bad magic {head[:8]!r})")
    return size


def _scan(fh: IO[bytes], state: _ScanState) -> Iterator[tuple[McapRecord, bool]]:
    """Yield ``(record, in_data_section)`` for every complete record of ``fh``, chunks broken up.

    Stops quietly at the first record that cannot be read (a truncated tail, garbage) and notes why in
    ``state``. A chunk is yielded only once it has been read whole, so its messages come all or none.
    """
    reader = StreamReader(fh, emit_chunks=True, record_size_limit=max(state.size, 1))
    records = reader.records
    state.good_end = len(_MAGIC)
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


# ================================================================================================ reading


class ChannelInfo(NamedTuple):
    """One channel of a recording."""

    topic: str
    message_encoding: str
    schema_name: str
    schema_encoding: str
    count: int


@dataclass(frozen=True)
class RecordedMessage:
    """One recorded sample.

    Attributes
    ----------
    topic : str
        The Zenoh key it was received on.
    kind : str or None
        Its message kind (``detections``, ``cmd``, ``world_state``, ``config``), None for other keys.
    log_time_ns, publish_time_ns : int
        Receipt time and sender time, ns.
    sequence : int
        Its index on its channel, from 0.
    payload : bytes
        The msgpack payload as received.
    """

    topic: str
    kind: str | None
    log_time_ns: int
    publish_time_ns: int
    sequence: int
    payload: bytes = field(repr=False)

    def decode(self) -> Any:
        """Decode the payload with :func:`messages.decode`.

        Raises
        ------
        DecodeError
            If the payload does not decode, or the topic carries no message kind.
        """
        if self.kind is None:
            raise DecodeError("unknown", f"topic {self.topic!r} carries no message kind")
        return messages.decode(self.kind, self.payload)


class Recording:
    """A swarm recording opened for analysis (use :meth:`open`).

    Attributes
    ----------
    path : Path
        The file.
    truncated : bool
        True if the file has no valid footer (the recorder was killed): only its complete chunks are read.
    scenario_toml : str or None
        The scenario as recorded (metadata ``scenario``, else the ``scenario.toml`` attachment).
    metadata : dict[str, dict[str, str]]
        Metadata records by name (the last one wins if a name repeats).
    attachments : dict[str, bytes]
        Attachments by name.
    profile, library : str
        The MCAP header fields ("" if the header is missing).
    read_error : str or None
        For a truncated file, why reading stopped.
    """

    def __init__(self) -> None:  # use Recording.open
        self.path: Path = Path()
        self.truncated: bool = False
        self.scenario_toml: str | None = None
        self.metadata: dict[str, dict[str, str]] = {}
        self.attachments: dict[str, bytes] = {}
        self.profile: str = ""
        self.library: str = ""
        self.read_error: str | None = None
        self._size = 0
        self._indexed = False
        self._schemas: dict[int, Schema] = {}
        self._channels: dict[int, Channel] = {}
        self._counts: dict[int, int] = {}
        self._start_ns: int | None = None
        self._end_ns: int | None = None
        self._cached: list[tuple[int, int, Message]] | None = None  # (log_time, file order, message)
        self._orphans = 0
        self._decoded: dict[str, list[tuple[RecordedMessage, Any]]] = {}
        self._decode_errors: dict[str, int] = {}
        self.decode_error_reasons: dict[str, str] = {}

    # -------------------------------------------------------------------------------------- opening

    @classmethod
    def open(cls, path: str | os.PathLike[str]) -> Recording:
        """Open a recording.

        A finished file is read through its index; a truncated one (no valid footer) is scanned
        sequentially up to its last complete record, and :attr:`truncated` is set.

        Raises
        ------
        RecordingError
            If the file is missing, empty, not an MCAP file, or not a swarm recording (no ``scenario``
            metadata, no ``swarm/`` topic and not the ``swarm`` profile).
        """
        self = cls()
        self.path = Path(path)
        self._size = _check_file(self.path)
        if not self._open_indexed():
            self._open_scanned()
        self._finish_open()
        return self

    def _open_indexed(self) -> bool:
        try:
            with open(self.path, "rb") as fh:
                reader = SeekingReader(fh, record_size_limit=self._size)
                summary = reader.get_summary()
                if summary is None or summary.statistics is None:
                    return False
                stats = summary.statistics
                if stats.metadata_count != len(summary.metadata_indexes) or stats.attachment_count != len(
                    summary.attachment_indexes
                ):
                    return False
                header = reader.get_header()
                metadata = [(m.name, dict(m.metadata)) for m in reader.iter_metadata()]
                attachments = [(a.name, bytes(a.data)) for a in reader.iter_attachments()]
        except Exception:
            return False
        self._indexed = True
        self.profile, self.library = header.profile, header.library
        self._schemas = dict(summary.schemas)
        self._channels = dict(summary.channels)
        self._counts = {cid: int(stats.channel_message_counts.get(cid, 0)) for cid in self._channels}
        if stats.message_count:
            self._start_ns, self._end_ns = stats.message_start_time, stats.message_end_time
        for name, data in metadata:
            self.metadata[name] = data
        for name, blob in attachments:
            self.attachments[name] = blob
        return True

    def _open_scanned(self) -> None:
        state = _ScanState(size=self._size)
        cached: list[tuple[int, int, Message]] = []
        counts: Counter[int] = Counter()
        try:
            with open(self.path, "rb") as fh:
                for record, in_data in _scan(fh, state):
                    if not in_data:
                        continue  # the summary section only repeats what the data section holds
                    if isinstance(record, Message):
                        if record.channel_id not in self._channels:
                            self._orphans += 1
                            continue
                        cached.append((record.log_time, len(cached), record))
                        counts[record.channel_id] += 1
                    elif isinstance(record, Channel):
                        self._channels.setdefault(record.id, record)
                    elif isinstance(record, Schema):
                        self._schemas.setdefault(record.id, record)
                    elif isinstance(record, Metadata):
                        self.metadata[record.name] = dict(record.metadata)
                    elif isinstance(record, Attachment):
                        self.attachments[record.name] = bytes(record.data)
        except OSError as exc:
            raise RecordingError(f"{self.path}: cannot read ({exc.strerror or exc})") from exc
        cached.sort(key=lambda item: (item[0], item[1]))
        self._cached = cached
        self._counts = {cid: counts.get(cid, 0) for cid in self._channels}
        if cached:
            self._start_ns, self._end_ns = cached[0][0], max(item[0] for item in cached)
        if state.header is not None:
            self.profile, self.library = state.header.profile, state.header.library
        self.truncated = state.truncated
        self.read_error = state.error

    def _finish_open(self) -> None:
        scenario = self.metadata.get(SCENARIO_METADATA, {}).get("toml")
        if scenario is None and ATTACHMENT_NAME in self.attachments:
            try:
                scenario = self.attachments[ATTACHMENT_NAME].decode("utf-8")
            except UnicodeDecodeError:
                scenario = None
        self.scenario_toml = scenario
        swarm_topics = any(ch.topic.startswith(keys.PREFIX + "/") for ch in self._channels.values())
        if SCENARIO_METADATA not in self.metadata and not swarm_topics and self.profile != PROFILE:
            what = "truncated MCAP file" if self.truncated else "MCAP file"
            topics = sorted({ch.topic for ch in self._channels.values()})
            shown = ", ".join(topics[:5]) + (", ..." if len(topics) > 5 else "") if topics else "no topics"
            raise RecordingError(
                f"{self.path}: not a swarm recording (a {what} with no {SCENARIO_METADATA!r} metadata and "
                f"no {keys.PREFIX}/ topic; it has {shown})"
            )

    # -------------------------------------------------------------------------------------- summary

    @property
    def channels(self) -> list[ChannelInfo]:
        """``(topic, message_encoding, schema_name, schema_encoding, count)`` per channel, by channel id."""
        out = []
        for cid in sorted(self._channels):
            ch = self._channels[cid]
            schema = self._schemas.get(ch.schema_id) if ch.schema_id else None
            out.append(
                ChannelInfo(
                    ch.topic,
                    ch.message_encoding,
                    schema.name if schema else "",
                    schema.encoding if schema else "",
                    self._counts.get(cid, 0),
                )
            )
        return out

    @property
    def topics(self) -> list[str]:
        """The topics, by channel id."""
        return [self._channels[cid].topic for cid in sorted(self._channels)]

    @property
    def counts(self) -> dict[str, int]:
        """Messages per topic."""
        return {info.topic: info.count for info in self.channels}

    @property
    def total(self) -> int:
        """Messages in the recording (readable ones, for a truncated file)."""
        return sum(self._counts.values())

    @property
    def run_id(self) -> str | None:
        """The run id, from the topics (the run with most messages if several); None if no swarm key."""
        runs: Counter[str] = Counter()
        for cid, ch in self._channels.items():
            try:
                run, _, _ = keys.parse(ch.topic)
            except ValueError:
                continue
            runs[run] += self._counts.get(cid, 0) + 1
        return runs.most_common(1)[0][0] if runs else None

    @property
    def start_ns(self) -> int | None:
        """Log time of the first message, ns (None if there are none)."""
        return self._start_ns

    @property
    def end_ns(self) -> int | None:
        """Log time of the last message, ns (None if there are none)."""
        return self._end_ns

    @property
    def orphan_messages(self) -> int:
        """Messages of a truncated file skipped because their channel record was lost."""
        return self._orphans

    # -------------------------------------------------------------------------------------- messages

    def messages(
        self,
        topics: Iterable[str] | None = None,
        kinds: Iterable[str] | None = None,
        *,
        starting_at: int | None = None,
        ending_before: int | None = None,
    ) -> Iterator[RecordedMessage]:
        """Iterate over messages in log-time order (file order among equal times).

        Parameters
        ----------
        topics : iterable of str, optional
            Only these topics.
        kinds : iterable of str, optional
            Only topics of these message kinds (``detections``, ``cmd``, ``world_state``, ``config``).
        starting_at, ending_before : int, optional
            Log-time bounds, ns: ``[starting_at, ending_before)``.

        Raises
        ------
        RecordingError
            If the file cannot be read (it changed, or a chunk of a finished file is corrupt).
        """
        wanted = self._select(topics, kinds)
        if wanted is not None and not wanted:
            return
        kinds_of = {cid: (ch.topic, keys.message_kind(ch.topic)) for cid, ch in self._channels.items()}
        if self._cached is not None:
            for log_time, _, msg in self._cached:
                if starting_at is not None and log_time < starting_at:
                    continue
                if ending_before is not None and log_time >= ending_before:
                    continue
                if wanted is not None and msg.channel_id not in wanted:
                    continue
                topic, kind = kinds_of[msg.channel_id]
                yield RecordedMessage(topic, kind, msg.log_time, msg.publish_time, msg.sequence, msg.data)
            return
        wanted_topics = None if wanted is None else sorted({self._channels[c].topic for c in wanted})
        try:
            with open(self.path, "rb") as fh:
                reader = SeekingReader(fh, record_size_limit=self._size)
                for _, channel, msg in reader.iter_messages(
                    topics=wanted_topics,
                    log_time_order=True,
                    starting_at=starting_at,
                    ending_before=ending_before,
                ):
                    topic, kind = kinds_of.get(channel.id, (channel.topic, keys.message_kind(channel.topic)))
                    yield RecordedMessage(topic, kind, msg.log_time, msg.publish_time, msg.sequence, msg.data)
        except Exception as exc:  # OSError, mcap errors, struct.error, decompression errors
            raise RecordingError(f"{self.path}: cannot read messages ({type(exc).__name__}: {exc})") from exc

    def _select(self, topics: Iterable[str] | None, kinds: Iterable[str] | None) -> set[int] | None:
        if topics is None and kinds is None:
            return None
        topic_set = None if topics is None else ({topics} if isinstance(topics, str) else set(topics))
        kind_set = None if kinds is None else ({kinds} if isinstance(kinds, str) else set(kinds))
        out = set()
        for cid, ch in self._channels.items():
            if topic_set is not None and ch.topic not in topic_set:
                continue
            if kind_set is not None and keys.message_kind(ch.topic) not in kind_set:
                continue
            out.add(cid)
        return out

    # -------------------------------------------------------------------------------------- decoded

    def _decode_kind(self, kind: str) -> list[tuple[RecordedMessage, Any]]:
        if kind not in self._decoded:
            out: list[tuple[RecordedMessage, Any]] = []
            errors = 0
            for msg in self.messages(kinds=[kind]):
                try:
                    out.append((msg, msg.decode()))
                except DecodeError as exc:
                    errors += 1
                    self.decode_error_reasons.setdefault(msg.topic, str(exc))
            self._decoded[kind] = out
            self._decode_errors[kind] = errors
        return self._decoded[kind]

    @property
    def decode_errors(self) -> int:
        """Payloads that did not decode, among the kinds decoded so far (see :attr:`decode_error_reasons`)."""
        return sum(self._decode_errors.values())

    def _per_drone(self, kind: str) -> dict[int, list[tuple[int, Any]]]:
        out: dict[int, list[tuple[int, Any]]] = {}
        for msg, value in self._decode_kind(kind):
            try:
                _, _, drone_id = keys.parse(msg.topic)
            except ValueError:
                continue
            if drone_id is None:
                continue
            out.setdefault(drone_id, []).append((value.tick, value))
        for rows in out.values():
            rows.sort(key=lambda row: row[0])
        return dict(sorted(out.items()))

    def detections(self) -> dict[int, list[tuple[int, messages.Detections]]]:
        """Decoded detections per drone id, as ``(tick, Detections)`` sorted by tick.

        Undecodable payloads are skipped and counted in :attr:`decode_errors`.
        """
        return self._per_drone("detections")

    def commands(self) -> dict[int, list[tuple[int, messages.Command]]]:
        """Decoded commands per drone id, as ``(tick, Command)`` sorted by tick.

        Undecodable payloads are skipped and counted in :attr:`decode_errors`.
        """
        return self._per_drone("cmd")

    def world_states(self) -> list[messages.WorldState]:
        """Decoded world states sorted by tick; undecodable payloads are skipped and counted."""
        return sorted((value for _, value in self._decode_kind("world_state")), key=lambda ws: ws.tick)

    def config(self) -> dict[str, Any] | None:
        """The first decodable config message (the scenario as a map), or None."""
        rows = self._decode_kind("config")
        return rows[0][1] if rows else None

    def __enter__(self) -> Recording:
        return self

    def __exit__(self, *exc_info: object) -> None:
        return None

    def __repr__(self) -> str:
        flag = ", truncated" if self.truncated else ""
        return f"Recording({str(self.path)!r}, {len(self._channels)} channels, {self.total} messages{flag})"


# ================================================================================================ recovery


@dataclass(frozen=True)
class RecoverReport:
    """What :func:`recover` kept.

    Attributes
    ----------
    messages_kept, chunks_kept, metadata_kept, attachments_kept : int
        Records copied to the new file (chunks: complete source chunks read).
    truncated : bool
        The source had no valid footer (it was cut, e.g. its writer was killed).
    lost_bytes : int
        Bytes of the source's data section after its last complete record (0 if the data section is
        whole, even when the summary after it was cut).
    schemas_kept, channels_kept : int
        Schemas and channels copied.
    corrupt_chunks : int
        Complete chunks that failed to decompress or their CRC check, skipped.
    orphan_messages : int
        Messages skipped because their channel record was lost.
    error : str or None
        Why reading the source stopped early, if it did.
    """

    messages_kept: int
    chunks_kept: int
    truncated: bool
    lost_bytes: int
    metadata_kept: int
    attachments_kept: int
    schemas_kept: int = 0
    channels_kept: int = 0
    corrupt_chunks: int = 0
    orphan_messages: int = 0
    error: str | None = None

    @property
    def lossy(self) -> bool:
        """True if the source was cut with bytes of data lost after its last complete record."""
        return self.truncated and self.lost_bytes > 0


def recover(
    src: str | os.PathLike[str], dst: str | os.PathLike[str], *, chunk_size: int = 1024 * 1024
) -> RecoverReport:
    """Rebuild an indexed, finished MCAP file from a possibly truncated one.

    Every complete record of ``src`` is copied to ``dst``: the messages of each complete chunk, schemas,
    channels, metadata and attachments, keeping ids' meaning, times and sequence numbers; the header's
    profile and library are kept. ``dst`` is written to a temporary file and renamed into place, so it
    may equal ``src``. Works on any MCAP file, swarm or not.

    Parameters
    ----------
    src : path
        The source file.
    dst : path
        The file to write.
    chunk_size : int
        Chunk size of the new file.

    Returns
    -------
    RecoverReport

    Raises
    ------
    RecordingError
        If ``src`` is missing, empty or not an MCAP file, or ``dst`` cannot be written.
    """
    src_path, dst_path = Path(src), Path(dst)
    size = _check_file(src_path)
    state = _ScanState(size=size)
    counts = Counter[str]()
    schema_map: dict[int, int] = {}
    channel_map: dict[int, int] = {}
    dst_path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{dst_path.name}.", suffix=".tmp", dir=dst_path.parent)
    try:
        with open(src_path, "rb") as fin, os.fdopen(fd, "wb") as fout:
            writer = Writer(fout, chunk_size=chunk_size, compression=CompressionType.ZSTD)
            started = False
            for record, in_data in _scan(fin, state):
                if isinstance(record, Header):
                    writer.start(profile=record.profile, library=record.library)
                    started = True
                    continue
                if not in_data:
                    continue
                if not started:  # no header record: MCAP requires one first
                    writer.start(profile="", library=_default_library())
                    started = True
                if isinstance(record, Message):
                    new_id = channel_map.get(record.channel_id)
                    if new_id is None:
                        counts["orphans"] += 1
                        continue
                    writer.add_message(
                        channel_id=new_id,
                        log_time=record.log_time,
                        data=record.data,
                        publish_time=record.publish_time,
                        sequence=record.sequence,
                    )
                    counts["messages"] += 1
                elif isinstance(record, Schema):
                    if record.id not in schema_map and record.id != 0:
                        schema_map[record.id] = writer.register_schema(
                            name=record.name, encoding=record.encoding, data=record.data
                        )
                elif isinstance(record, Channel):
                    if record.id not in channel_map:
                        schema_id = schema_map.get(record.schema_id, 0) if record.schema_id else 0
                        channel_map[record.id] = writer.register_channel(
                            topic=record.topic,
                            message_encoding=record.message_encoding,
                            schema_id=schema_id,
                            metadata=dict(record.metadata),
                        )
                elif isinstance(record, Metadata):
                    writer.add_metadata(record.name, dict(record.metadata))
                    counts["metadata"] += 1
                elif isinstance(record, Attachment):
                    writer.add_attachment(
                        create_time=record.create_time,
                        log_time=record.log_time,
                        name=record.name,
                        media_type=record.media_type,
                        data=record.data,
                    )
                    counts["attachments"] += 1
            if not started:
                writer.start(profile="", library=_default_library())
            writer.finish()
        os.chmod(tmp_name, 0o644)
        os.replace(tmp_name, dst_path)
    except OSError as exc:
        _unlink_quietly(tmp_name)
        raise RecordingError(f"cannot recover {src_path} into {dst_path} ({exc.strerror or exc})") from exc
    except BaseException:
        _unlink_quietly(tmp_name)
        raise
    return RecoverReport(
        messages_kept=counts["messages"],
        chunks_kept=state.chunks,
        truncated=state.truncated,
        lost_bytes=state.lost_bytes,
        metadata_kept=counts["metadata"],
        attachments_kept=counts["attachments"],
        schemas_kept=len(schema_map),
        channels_kept=len(channel_map),
        corrupt_chunks=state.corrupt_chunks,
        orphan_messages=counts["orphans"],
        error=state.error,
    )


def _unlink_quietly(name: str) -> None:
    with contextlib.suppress(OSError):
        os.unlink(name)
