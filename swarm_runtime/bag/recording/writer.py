"""Writing a recording: :class:`RecordingWriter`, and :class:`QueuedWriter` that feeds it from a thread.

:class:`RecordingWriter` closes a chunk every ``chunk_size`` bytes and at least every ``flush_every``
messages, so a recorder killed mid-run loses at most the chunk it had open.
"""

from __future__ import annotations

import json
import logging
import os
import struct
import threading
import time
from collections import deque
from collections.abc import Mapping
from pathlib import Path
from typing import IO, Any

from mcap.exceptions import UnsupportedCompressionError
from mcap.writer import CompressionType, Writer

from swarm_runtime.bag.recording.layout import (
    ATTACHMENT_MEDIA_TYPE,
    ATTACHMENT_NAME,
    MESSAGE_ENCODING,
    PROFILE,
    RECORDER_METADATA,
    SCENARIO_METADATA,
    SCHEMA_ENCODING,
    default_library,
)
from swarm_runtime.errors import RecordingError
from swarm_runtime.wire import keys, messages

_log = logging.getLogger("recording")

#: An MCAP Message record's head: opcode 0x05, record length, channel id, sequence, log time, publish time.
_MESSAGE_HEAD = struct.Struct("<BQHIQQ")
_MESSAGE_FIELDS = 2 + 4 + 8 + 8  # the record's length less the payload


class _MessageAppender:
    """What ``mcap.writer.Writer.add_message`` does to a chunked writer, in one ``struct.pack``.

    The mcap library builds each message through a dataclass and six small writes (12-16 us a message
    here, on the world's tick thread for every sample); this appends the same bytes to the open chunk and
    keeps the same statistics, chunk bounds and message index, then lets the writer close the chunk when
    it is due, as ``add_message`` does. It reaches the writer's private state (mcap 1.6's names): built
    only when every part is there, else :meth:`RecordingWriter.write` keeps ``add_message``.
    ``tests/test_lockstep_transport.py`` checks that both give byte-identical files.
    """

    def __init__(self, writer: Writer) -> None:
        self._stats = writer._Writer__statistics  # type: ignore[attr-defined]
        self._chunk = writer._Writer__chunk_builder  # type: ignore[attr-defined]
        self._maybe_finalize = writer._Writer__maybe_finalize_chunk  # type: ignore[attr-defined]
        if self._chunk is None:
            raise AttributeError("not chunked")
        from mcap.records import MessageIndex

        self._index = MessageIndex
        self._records = self._chunk.record_writer
        self._records._buffer.write  # noqa: B018 - present, or AttributeError now rather than later

    def add(self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int) -> None:
        stats, chunk = self._stats, self._chunk
        if stats.message_count == 0 or log_time < stats.message_start_time:
            stats.message_start_time = log_time
        if log_time > stats.message_end_time:
            stats.message_end_time = log_time
        stats.channel_message_counts[channel_id] += 1
        stats.message_count += 1
        if chunk.num_messages == 0 or log_time < chunk.message_start_time:
            chunk.message_start_time = log_time
        if log_time > chunk.message_end_time:
            chunk.message_end_time = log_time
        index = chunk.message_indices.get(channel_id)
        if not index:
            index = chunk.message_indices[channel_id] = self._index(channel_id=channel_id, records=[])
        buf = self._records._buffer
        index.records.append((log_time, buf.tell()))
        chunk.num_messages += 1
        buf.write(
            _MESSAGE_HEAD.pack(5, _MESSAGE_FIELDS + len(data), channel_id, sequence, log_time, publish_time)
        )
        buf.write(data)
        self._maybe_finalize()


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
            self._writer.start(profile=profile, library=library if library is not None else default_library())
            self._fh.flush()
        except Exception as exc:
            self._fh.close()
            self._closed = True
            raise RecordingError(f"{self._path}: cannot start recording ({exc})") from exc
        self._append: _MessageAppender | None = None
        try:
            self._append = _MessageAppender(self._writer)
        except AttributeError:  # another mcap version: its own add_message
            self._append = None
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
            if self._append is not None:
                self._append.add(state[0], int(log_time_ns), payload, int(publish_time_ns), state[1])
            else:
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
