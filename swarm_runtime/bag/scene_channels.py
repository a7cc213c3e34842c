"""The Foxglove channels of the scene: their JSON Schemas, the sink that logs to a ``foxglove.Context``,
and the layout that shows them.

Every property of every schema declares a ``type`` that Foxglove's JSON Schema reader accepts. The reader
drops a whole topic over one property that has only an ``enum``. ``tests/foxglove_rules.py`` states its
rules, and ``tests/test_scene.py`` checks every channel of a real export against them.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from swarm_runtime.wire.messages import QP_STATUSES

__all__ = ["FoxgloveChannels", "json_schemas", "layout_json", "write_layout"]

# ------------------------------------------------------------------------------------------------ schemas

_NUM = {"type": "number"}
_INT = {"type": "integer"}
_STAMP = {"tick": _INT, "t": {"type": "number", "description": "sim time, s"}}


def _obj(title: str, description: str, props: dict[str, Any], required: list[str]) -> dict[str, Any]:
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": title,
        "description": description,
        "type": "object",
        "properties": {**_STAMP, **props},
        "required": ["tick", "t", *required],
    }


def _array_of(props: dict[str, Any]) -> dict[str, Any]:
    return {"type": "array", "items": {"type": "object", "properties": props, "required": list(props)}}


def json_schemas() -> dict[str, dict[str, Any]]:
    """The JSON Schema of each JSON channel kind: ``pose``, ``h``, ``u``, ``qp``, ``detections``,
    ``metrics``, ``qp_summary``."""
    velocity = {"vx": _NUM, "vy": _NUM, "omega": _NUM}
    statuses = f"one of {list(QP_STATUSES)}"
    return {
        "pose": _obj(
            "swarm.foxglove.Pose",
            "Ground-truth pose of the drone (world frame): x, y (m), theta (rad).",
            {"x": _NUM, "y": _NUM, "theta": _NUM},
            ["x", "y", "theta"],
        ),
        "h": _obj(
            "swarm.foxglove.Barrier",
            "Eq. (3) values the drone's QP saw per neighbour (qp.h of the cmd message), and their minima.",
            {
                "neighbors": _array_of({"id": _INT, "h1": _NUM, "h2": _NUM, "h3": _NUM}),
                "min_h1": _NUM,
                "min_h2": _NUM,
                "min_h3": _NUM,
            },
            ["neighbors"],
        ),
        "u": _obj(
            "swarm.foxglove.Velocity",
            "Body-frame velocity command: vx, vy (m/s), omega (rad/s).",
            velocity,
            ["vx", "vy", "omega"],
        ),
        "qp": _obj(
            "swarm.foxglove.Qp",
            f"CBF QP diagnostics; status is {statuses}, status_code its index; proximity: the sensed "
            "drones that entered with the distance row only; slack_fov / slack_distance: the relaxation's loosenings.",
            {
                "status": {"type": "string", "description": statuses},
                "status_code": _INT,
                "solve_us": _NUM,
                "used": {"type": "array", "items": _INT},
                "n_used": _INT,
                "proximity": {"type": "array", "items": _INT},
                "slack_fov": _NUM,
                "slack_distance": _NUM,
            },
            [
                "status",
                "status_code",
                "solve_us",
                "used",
                "n_used",
                "proximity",
                "slack_fov",
                "slack_distance",
            ],
        ),
        "detections": _obj(
            "swarm.foxglove.Detections",
            "Neighbours the drone detects, in its body frame (x forward, y left), m.",
            {"neighbors": _array_of({"id": _INT, "x": _NUM, "y": _NUM}), "count": _INT},
            ["neighbors", "count"],
        ),
        "metrics": _obj(
            "swarm.foxglove.WorldMetrics",
            "Per tick: minimum pair distance (all pairs; guarded = pairs with an edge at the first tick), "
            "m; every pair's distance; edge counts.",
            {
                "min_distance_all": _NUM,
                "min_distance_guarded": _NUM,
                "pairs": _array_of({"i": _INT, "j": _INT, "distance": _NUM, "guarded": {"type": "boolean"}}),
                "edges": _INT,
                "initial_edges_kept": _INT,
            },
            ["pairs", "edges", "initial_edges_kept"],
        ),
        "qp_summary": _obj(
            "swarm.foxglove.SwarmQp",
            "Per tick, over every drone's last command: minima of h1, h2, h3, the worst solve time (us) "
            f"and how many drones are in each status ({statuses}).",
            {
                "min_h1": _NUM,
                "min_h2": _NUM,
                "min_h3": _NUM,
                "max_solve_us": _NUM,
                "drones": _INT,
                **{f"n_{s}": _INT for s in QP_STATUSES},
            },
            ["drones", *(f"n_{s}" for s in QP_STATUSES)],
        ),
    }


# ------------------------------------------------------------------------------------------------ sink


class FoxgloveChannels:
    """The channels of a :class:`SceneBuilder` in one ``foxglove.Context``; logs its items.

    Parameters
    ----------
    context : foxglove.Context
        Where the channels live: every sink of the context (an MCAP writer, a WebSocket server) gets
        every message.
    topics : list of (str, str)
        ``(topic, kind)`` to declare now (:meth:`~swarm_runtime.bag.scene.SceneBuilder.topics`); others are declared when first
        logged.
    """

    def __init__(self, context: Any, topics: Iterable[tuple[str, str]] = ()) -> None:
        self.context = context
        self.schemas = json_schemas()
        self.channels: dict[str, Any] = {}
        self.counts: dict[str, int] = {}
        for topic, kind in topics:
            self.channel(topic, kind)

    def channel(self, topic: str, kind: str) -> Any:
        ch = self.channels.get(topic)
        if ch is None:
            import foxglove
            from foxglove.channels import SceneUpdateChannel

            if kind == "scene":
                ch = SceneUpdateChannel(topic, context=self.context)
            else:
                ch = foxglove.Channel(topic, schema=self.schemas[kind], context=self.context)
            self.channels[topic] = ch
        return ch

    def log(self, items: Iterable[Any], log_time_ns: int | None = None) -> None:
        """Log ``items`` at ``log_time_ns`` (ns since the epoch; None: now)."""
        for item in items:
            self.channel(item.topic, item.kind).log(item.msg, log_time=log_time_ns)
            self.counts[item.topic] = self.counts.get(item.topic, 0) + 1

    def close(self) -> None:
        """Close every channel (clients see them unadvertised)."""
        for ch in self.channels.values():
            ch.close()
        self.channels.clear()


# ------------------------------------------------------------------------------------------------ layout


def layout_json() -> str:
    """The Foxglove layout shipped with the package (``swarm_runtime/layouts/swarm.json``): a 3D panel on
    ``/scene`` and ``/room``, plots of min h, pair distances, drone 0's u vs u_des, QP solve time and status
    counts, and a state-transitions panel of each drone's QP status. Foxglove's layout format:
    ``configById`` (panel id -> config), ``layout`` (the split tree of panel ids), ``globalVariables``,
    ``userNodes``, ``playbackConfig``."""
    from importlib.resources import files

    return files("swarm_runtime").joinpath("layouts/swarm.json").read_text(encoding="utf-8")


def write_layout(path: str | os.PathLike[str]) -> Path:
    """Write :func:`layout_json` to ``path`` (import it in Foxglove: Layouts, Import from file).

    Raises
    ------
    OSError
        If ``path`` cannot be written.
    """
    out = Path(path)
    out.write_text(layout_json(), encoding="utf-8")
    return out
