"""The MCAP layout of a swarm recording (DESIGN.md, "MCAP layout"): names and encodings shared by the
writer, the reader and recovery.

A recording holds one channel per Zenoh key (topic = the full key, ``message_encoding = "msgpack"``), one
``jsonschema`` schema per message kind (keys that carry no message kind, such as liveliness tokens, get
``schema_id = 0``), the resolved scenario as a metadata record ``scenario`` (key ``toml``) and as an
attachment ``scenario.toml``. ``log_time`` is the recorder's wall clock at receipt (ns) and
``publish_time`` the sender's time when the sample carries one, else ``log_time``.
"""

from __future__ import annotations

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

MAGIC = bytes((137, 77, 67, 65, 80, 48, 13, 10))


def default_library() -> str:
    # Imported lazily: the package __init__ may one day import this module.
    from swarm_runtime import __version__

    return f"swarm_runtime {__version__}"
