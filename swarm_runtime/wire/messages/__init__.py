"""The wire format of DESIGN.md: msgpack maps, validated on decode; the only package that knows msgpack.

Every message is a map with ``tick`` (int) and ``t`` (sim time, s). Floats are float64. Decoding never
lets a non-finite number, a wrong type or a missing field through: it raises :class:`DecodeError`
naming the field, and the caller logs and drops the sample.

One module per concept: :mod:`.codec` (msgpack, the limits, the checked field readers), one module per
message kind (:mod:`.detections`, :mod:`.cmd`, :mod:`.world_state`, :mod:`.config`, :mod:`.hardware` for
world/events, world/poses and world/ctl), :mod:`.fast` (the fast decoder of the per-tick messages),
:mod:`.lossless` (the round trip without bytes) and :mod:`.schemas` (each kind's JSON Schema). Every name
is re-exported here: ``from swarm_runtime.wire.messages import X`` is the way in.
"""

from __future__ import annotations

from typing import Any

from swarm_runtime.control.types import Command, Detections, QpReport
from swarm_runtime.errors import DecodeError
from swarm_runtime.wire.messages.cmd import (
    _checked_cmd_from_map,
    _qp_inputs,
    cmd_from_map,
    cmd_to_map,
    decode_cmd,
    encode_cmd,
)
from swarm_runtime.wire.messages.codec import (
    _INT_LIMIT,
    MAX_ITEMS,
    MAX_PAYLOAD,
    QP_STATUSES,
    _check_finite,
    _f,
    _float,
    _get,
    _int,
    _list,
    _pack,
    _stamp,
    _str,
    _vec,
    unpack,
)
from swarm_runtime.wire.messages.config import decode_config, encode_config
from swarm_runtime.wire.messages.detections import (
    _body_points,
    _checked_detections_from_map,
    decode_detections,
    detections_from_map,
    encode_detections,
)
from swarm_runtime.wire.messages.fast import (
    _NO_SLACK,
    _fast_cmd,
    _fast_detections,
    _fast_float,
    _fast_id,
    _fast_points,
    _fast_vec3,
)
from swarm_runtime.wire.messages.hardware import (
    CTL_COMMANDS,
    PoseReport,
    WorldEvent,
    ctl_from_map,
    decode_ctl,
    decode_pose_report,
    decode_world_event,
    encode_ctl,
    encode_pose_report,
    encode_world_event,
    pose_report_from_map,
    world_event_from_map,
)
from swarm_runtime.wire.messages.lossless import lossless_cmd, lossless_detections, lossless_world_state
from swarm_runtime.wire.messages.schemas import SCHEMAS
from swarm_runtime.wire.messages.world_state import (
    WorldState,
    decode_world_state,
    encode_world_state,
    world_state_from_map,
)

DECODERS = {
    "detections": decode_detections,
    "cmd": decode_cmd,
    "world_state": decode_world_state,
    "config": decode_config,
    "world_events": decode_world_event,
    "world_poses": decode_pose_report,
    "world_ctl": decode_ctl,
}


def decode(kind: str, payload: bytes | bytearray | memoryview) -> Any:
    """Decode a payload of message kind ``kind`` (``detections``, ``cmd``, ``world_state``, ``config``,
    ``world_events``, ``world_poses``, ``world_ctl``)."""
    try:
        decoder = DECODERS[kind]
    except KeyError:
        raise DecodeError(kind, "unknown message kind") from None
    return decoder(payload)


__all__ = [
    "CTL_COMMANDS",
    "DECODERS",
    "MAX_ITEMS",
    "MAX_PAYLOAD",
    "QP_STATUSES",
    "SCHEMAS",
    "Command",
    "DecodeError",
    "Detections",
    "PoseReport",
    "QpReport",
    "WorldEvent",
    "WorldState",
    "_INT_LIMIT",
    "_NO_SLACK",
    "_body_points",
    "_check_finite",
    "_checked_cmd_from_map",
    "_checked_detections_from_map",
    "_f",
    "_fast_cmd",
    "_fast_detections",
    "_fast_float",
    "_fast_id",
    "_fast_points",
    "_fast_vec3",
    "_float",
    "_get",
    "_int",
    "_list",
    "_pack",
    "_qp_inputs",
    "_stamp",
    "_str",
    "_vec",
    "cmd_from_map",
    "cmd_to_map",
    "ctl_from_map",
    "decode",
    "decode_cmd",
    "decode_config",
    "decode_ctl",
    "decode_detections",
    "decode_pose_report",
    "decode_world_event",
    "decode_world_state",
    "detections_from_map",
    "encode_cmd",
    "encode_config",
    "encode_ctl",
    "encode_detections",
    "encode_pose_report",
    "encode_world_event",
    "encode_world_state",
    "lossless_cmd",
    "lossless_detections",
    "lossless_world_state",
    "pose_report_from_map",
    "unpack",
    "world_event_from_map",
    "world_state_from_map",
]
