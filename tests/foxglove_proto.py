"""Decode Foxglove's protobuf messages with ``google.protobuf``, from the schema a channel advertises.

A channel's protobuf schema (in an MCAP file, or base64 in a WebSocket ``advertise``) is a serialized
``FileDescriptorSet``; the message class is built from it, so the test decodes with exactly what a
Foxglove client is given, not with a copy of the message definitions.
"""

from __future__ import annotations

from typing import Any

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory


def message_class(schema_name: str, file_descriptor_set: bytes) -> Any:
    """The protobuf message class ``schema_name`` (e.g. ``foxglove.SceneUpdate``) of a FileDescriptorSet."""
    fds = descriptor_pb2.FileDescriptorSet.FromString(file_descriptor_set)
    pool = descriptor_pool.DescriptorPool()
    pending = list(fds.file)
    while pending:  # add each file once its dependencies are in
        progress = False
        for f in list(pending):
            try:
                pool.Add(f)
            except TypeError:
                continue
            pending.remove(f)
            progress = True
        if not progress:
            raise ValueError(f"unresolvable dependencies in {[f.name for f in pending]}")
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema_name))


def drone_poses(update: Any) -> dict[int, tuple[int, float, float, float, float]]:
    """Drone id -> (tick, x, y, qz, qw) of every ``drone <id>`` entity of a decoded SceneUpdate."""
    out = {}
    for e in update.entities:
        if not e.id.startswith("drone "):
            continue
        meta = {kv.key: kv.value for kv in e.metadata}
        p = e.arrows[0].pose
        out[int(e.id.split()[1])] = (
            int(meta["tick"]),
            p.position.x,
            p.position.y,
            p.orientation.z,
            p.orientation.w,
        )
    return out
