"""The JSON Schema of each message kind (an MCAP channel's schema; the reference's message tables)."""

from __future__ import annotations

from typing import Any

from swarm_runtime.wire.messages.codec import QP_STATUSES
from swarm_runtime.wire.messages.hardware import CTL_COMMANDS
from swarm_runtime.wire.vehicle_messages import SCHEMA as WORLD_VEHICLES_SCHEMA

_NUM = {"type": "number"}
_ID = {"type": "integer", "minimum": 0}
_STAMP = {"tick": {"type": "integer", "minimum": 0}, "t": {"type": "number", "minimum": 0}}


_NON_NEG = {"type": "number", "minimum": 0}


def _vec_schema(n: int, items: dict[str, Any] = _NUM) -> dict[str, Any]:
    return {"type": "array", "items": items, "minItems": n, "maxItems": n}


def _tuple_schema(*items: dict[str, Any]) -> dict[str, Any]:
    return {"type": "array", "prefixItems": list(items), "minItems": len(items), "maxItems": len(items)}


SCHEMAS: dict[str, dict[str, Any]] = {
    "detections": {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "swarm.Detections",
        "description": "What one drone senses at a tick: own world pose; the camera's neighbours and the "
        "proximity sensor's drones in its body frame.",
        "type": "object",
        "required": ["tick", "t", "pose", "neighbors"],
        "properties": {
            **_STAMP,
            "pose": _vec_schema(3),
            "neighbors": {"type": "array", "items": _tuple_schema(_ID, _NUM, _NUM)},
            "proximity": {"type": "array", "items": _tuple_schema(_ID, _NUM, _NUM)},
            "captured": {
                "type": "integer",
                "minimum": 0,
                "description": "tick the camera frame was taken (absent: this tick's); body-frame "
                "positions are relative to the drone's pose then",
            },
            "proximity_captured": {"type": "integer", "minimum": 0, "description": "the same, proximity"},
            "twist": {
                **_vec_schema(3),
                "description": "the drone's own measured velocity [vx, vy, omega], body frame (odometry); "
                "only with a plant other than kinematic",
            },
        },
    },
    "cmd": {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "swarm.Command",
        "description": "One drone's body-frame velocity command and its CBF QP diagnostics.",
        "type": "object",
        "required": ["tick", "t", "u", "u_des", "qp"],
        "properties": {
            **_STAMP,
            "u": _vec_schema(3),
            "u_des": _vec_schema(3),
            "qp": {
                "type": "object",
                "required": ["status", "solve_us", "used", "h"],
                "properties": {
                    "status": {"type": "string", "enum": list(QP_STATUSES)},
                    "solve_us": _NUM,
                    "used": {"type": "array", "items": _ID},
                    "h": {
                        "type": "array",
                        "items": {**_tuple_schema(_ID, _NUM, _NUM, _NUM, _NUM), "minItems": 4},
                    },
                    "proximity": {"type": "array", "items": _ID},
                    "inputs": {
                        "description": "with tracks: [id, x, y, r, vx, vy, e] per used neighbour, body frame",
                        "type": "array",
                        "items": _tuple_schema(_ID, _NUM, _NUM, _NON_NEG, _NUM, _NUM, _NON_NEG),
                    },
                    "twist": {
                        "description": "with cbf.dynamics = lag: the own [vx, vy, omega] the rows used, body frame",
                        **_vec_schema(3),
                    },
                    "slack": {
                        "type": "object",
                        "required": ["fov", "distance"],
                        "properties": {
                            "fov": {"type": "number", "minimum": 0},
                            "distance": {"type": "number", "minimum": 0},
                        },
                    },
                },
            },
        },
    },
    "world_state": {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "swarm.WorldState",
        "description": "Ground truth of a tick: poses [id, x, y, theta] and directed edges [i, j] (i detects j).",
        "type": "object",
        "required": ["tick", "t", "poses", "edges"],
        "properties": {
            **_STAMP,
            "poses": {"type": "array", "items": _tuple_schema(_ID, _NUM, _NUM, _NUM)},
            "edges": {"type": "array", "items": _tuple_schema(_ID, _ID)},
        },
    },
    "world_events": {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "swarm.WorldEvent",
        "description": "Hardware mode: one decision of the world's safety supervisor (a phase change, a drone "
        "landed or held and why, an estop, a refused command).",
        "type": "object",
        "required": ["tick", "t", "kind", "phase", "drones", "reason"],
        "properties": {
            **_STAMP,
            "kind": {"type": "string"},
            "phase": {"type": "string"},
            "drones": {"type": "array", "items": _ID},
            "reason": {"type": "string"},
        },
    },
    "world_poses": {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "swarm.PoseReport",
        "description": "Hardware mode: the raw poses received, [id, x, y, theta, age] in the room frame "
        "(age in s at the tick), and the measured heights [id, z].",
        "type": "object",
        "required": ["tick", "t", "source", "poses"],
        "properties": {
            **_STAMP,
            "source": {"type": "string"},
            "poses": {"type": "array", "items": _tuple_schema(_ID, _NUM, _NUM, _NUM, _NUM)},
            "z": {"type": "array", "items": _tuple_schema(_ID, _NUM)},
        },
    },
    "world_ctl": {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "swarm.WorldCtl",
        "description": "Hardware mode: an operator's request to the world: stop (everyone lands) or estop "
        "(motors off now).",
        "type": "object",
        "required": ["cmd"],
        "properties": {"cmd": {"type": "string", "enum": list(CTL_COMMANDS)}},
    },
    "config": {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "swarm.Config",
        "description": "The resolved scenario of the run, as a map (the TOML file's structure).",
        "type": "object",
        "required": ["name", "dt", "duration", "seed", "mode", "world", "cbf", "task", "drones"],
    },
    "world_vehicles": WORLD_VEHICLES_SCHEMA,
}
