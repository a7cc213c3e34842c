"""MCAP writing, reading and recovery: the recording layer of DESIGN.md ("MCAP layout").

* :mod:`.layout`: the names and encodings of the layout, shared by all three;
* :mod:`.writer`: :class:`RecordingWriter` writes a recording (and :class:`QueuedWriter` feeds it from a
  thread of its own);
* :mod:`.reader`: :class:`Recording` reads one back for analysis, including a truncated one;
* :mod:`.recover`: :func:`recover` rebuilds a finished, indexed MCAP file from a possibly truncated one
  (:mod:`.scan` is the sequential scan the reader of a cut file and recovery share).

This package imports neither Zenoh nor anything from the controller: only :mod:`mcap`, :mod:`messages`,
:mod:`keys` and :mod:`errors`.
"""

from swarm_runtime.bag.recording.layout import (
    ATTACHMENT_MEDIA_TYPE,
    ATTACHMENT_NAME,
    MESSAGE_ENCODING,
    PROFILE,
    RECORDER_METADATA,
    SCENARIO_METADATA,
    SCHEMA_ENCODING,
)
from swarm_runtime.bag.recording.reader import ChannelInfo, RecordedMessage, Recording
from swarm_runtime.bag.recording.recover import RecoverReport, recover
from swarm_runtime.bag.recording.writer import QueuedWriter, RecordingWriter

__all__ = [
    "ATTACHMENT_MEDIA_TYPE",
    "ATTACHMENT_NAME",
    "MESSAGE_ENCODING",
    "PROFILE",
    "RECORDER_METADATA",
    "SCENARIO_METADATA",
    "SCHEMA_ENCODING",
    "ChannelInfo",
    "QueuedWriter",
    "RecordedMessage",
    "Recording",
    "RecordingWriter",
    "RecoverReport",
    "recover",
]
