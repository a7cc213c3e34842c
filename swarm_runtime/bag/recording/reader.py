"""Reading a recording back for analysis: :class:`Recording`, including a truncated one (a recorder that
was killed): it then reads every complete chunk and sets :attr:`Recording.truncated`."""

from __future__ import annotations

import os
from collections import Counter
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

from mcap.reader import SeekingReader
from mcap.records import (
    Attachment,
    Channel,
    Message,
    Metadata,
    Schema,
)

from swarm_runtime.bag.recording.layout import (
    ATTACHMENT_NAME,
    PROFILE,
    SCENARIO_METADATA,
)
from swarm_runtime.bag.recording.scan import ScanState, check_file, scan
from swarm_runtime.errors import DecodeError, RecordingError
from swarm_runtime.wire import keys, messages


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
        self._size = check_file(self.path)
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
        state = ScanState(size=self._size)
        cached: list[tuple[int, int, Message]] = []
        counts: Counter[int] = Counter()
        try:
            with open(self.path, "rb") as fh:
                for record, in_data in scan(fh, state):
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
            drone_id = keys.drone_of(msg.topic)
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
