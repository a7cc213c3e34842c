"""Recovery: :func:`recover` rebuilds a finished, indexed MCAP file from a possibly truncated one."""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

from mcap.records import (
    Attachment,
    Channel,
    Header,
    Message,
    Metadata,
    Schema,
)
from mcap.writer import CompressionType, Writer

from swarm_runtime.bag.recording.layout import default_library
from swarm_runtime.bag.recording.scan import ScanState, check_file, scan
from swarm_runtime.errors import RecordingError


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
    size = check_file(src_path)
    state = ScanState(size=size)
    counts = Counter[str]()
    schema_map: dict[int, int] = {}
    channel_map: dict[int, int] = {}
    dst_path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{dst_path.name}.", suffix=".tmp", dir=dst_path.parent)
    try:
        with open(src_path, "rb") as fin, os.fdopen(fd, "wb") as fout:
            writer = Writer(fout, chunk_size=chunk_size, compression=CompressionType.ZSTD)
            started = False
            for record, in_data in scan(fin, state):
                if isinstance(record, Header):
                    writer.start(profile=record.profile, library=record.library)
                    started = True
                    continue
                if not in_data:
                    continue
                if not started:  # no header record: MCAP requires one first
                    writer.start(profile="", library=default_library())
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
                writer.start(profile="", library=default_library())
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
