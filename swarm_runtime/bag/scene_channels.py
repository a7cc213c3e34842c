"""The Foxglove channels of the scene: their JSON Schemas, the sink that logs to a ``foxglove.Context``,
and the layout that shows them.

Every property of every schema declares a ``type`` that Foxglove's JSON Schema reader accepts. The reader
drops a whole topic over one property that has only an ``enum``. ``tests/foxglove_rules.py`` states its
rules, and ``tests/test_scene.py`` checks every channel of a real export against them.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from swarm_runtime.bag.scene_flight import LOG_TOPIC, event_schema, vehicle_schema
from swarm_runtime.wire.messages import QP_STATUSES

__all__ = ["FoxgloveChannels", "json_schemas", "layout_for", "layout_json", "write_layout"]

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
    ``metrics``, ``qp_summary``, ``event``, ``vehicle``."""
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
        "event": event_schema(),
        "vehicle": vehicle_schema(),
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
            from foxglove.channels import LogChannel, SceneUpdateChannel

            if kind == "scene":
                ch = SceneUpdateChannel(topic, context=self.context)
            elif kind == "log":
                ch = LogChannel(topic, context=self.context)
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


#: One colour per drone in the per-drone panels (matplotlib's tab10, the shipped layout's first three
#: first: drones 0-2 keep their colours); more drones cycle.
DRONE_COLORS = (
    "#1f77b4", "#d62728", "#e0a800", "#2ca02c", "#9467bd",
    "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf",
)  # fmt: skip


def _shipped_layout() -> str:
    from importlib.resources import files

    return files("swarm_runtime").joinpath("layouts/swarm.json").read_text(encoding="utf-8")


def _lighter(color: str) -> str:
    """``color`` halfway to white (the task's u_des beside the safe u)."""
    r, g, b = (int(color[k : k + 2], 16) for k in (1, 3, 5))
    return "#" + "".join(f"{(c + 255) // 2:02x}" for c in (r, g, b))


def _path(value: str, label: str, color: str | None = None) -> dict[str, Any]:
    path: dict[str, Any] = {"value": value, "enabled": True, "timestampMethod": "receiveTime", "label": label}
    if color is not None:
        path["color"] = color
    return path


def layout_for(drone_ids: Iterable[int]) -> dict[str, Any]:
    """The shipped layout with its per-drone panels over every drone of a run.

    ``Plot!u`` (u vs u_des) and ``Plot!solve`` (QP solve time) get one line per drone (and per component),
    ``StateTransitions!status`` one row per drone; so do the flight's panels: ``Plot!battery`` (V per
    cell), ``Plot!vehicle`` (armed as 0 / 1 and the mode's number), ``StateTransitions!mode`` (the
    mode by name); ``RosOut!log`` lists the supervisor's events (``/log``). The panels over the whole
    swarm are as shipped.

    Parameters
    ----------
    drone_ids : iterable of int
        The run's drones (``Scenario.drone_ids``).
    """
    layout = json.loads(_shipped_layout())
    panels = layout["configById"]
    ids = sorted(drone_ids)
    color = {i: DRONE_COLORS[k % len(DRONE_COLORS)] for k, i in enumerate(ids)}
    u_paths = []
    for i in ids:
        for comp in ("vx", "omega"):
            u_paths.append(_path(f"/drone/{i}/u.{comp}", f"{i} u {comp}", color[i]))
            u_paths.append(_path(f"/drone/{i}/u_des.{comp}", f"{i} u_des {comp}", _lighter(color[i])))
    panels["Plot!u"]["paths"] = u_paths
    panels["Plot!u"]["foxglovePanelTitle"] = "u (safe, dark) vs u_des (task, light) of every drone"
    solve = panels["Plot!solve"]["paths"][:1]  # the worst drone's, over the swarm
    solve += [_path(f"/drone/{i}/qp.solve_us", f"drone {i}", color[i]) for i in ids]
    panels["Plot!solve"]["paths"] = solve
    panels["StateTransitions!status"]["paths"] = [
        {"value": f"/drone/{i}/qp.status", "label": f"drone {i}", "timestampMethod": "receiveTime"}
        for i in ids
    ]
    # the flight (hardware mode): each vehicle's battery, armed state and mode
    panels["Plot!battery"]["paths"] = [
        _path(f"/drone/{i}/vehicle.battery_v_cell", f"drone {i}", color[i]) for i in ids
    ]
    vehicle = []
    for i in ids:
        vehicle.append(_path(f"/drone/{i}/vehicle.armed", f"{i} armed", color[i]))
        vehicle.append(_path(f"/drone/{i}/vehicle.mode_code", f"{i} mode", _lighter(color[i])))
    panels["Plot!vehicle"]["paths"] = vehicle
    panels["StateTransitions!mode"]["paths"] = [
        {"value": f"/drone/{i}/vehicle.mode", "label": f"drone {i}", "timestampMethod": "receiveTime"}
        for i in ids
    ]
    panels["RosOut!log"]["topicToRender"] = LOG_TOPIC
    return layout


def layout_json(drone_ids: Iterable[int] | None = None) -> str:
    """The Foxglove layout: a 3D panel on ``/scene`` and ``/room``, plots of min h, pair distances, u vs
    u_des, QP solve time and status counts, a state-transitions panel of each drone's QP status; and for
    a flight, the supervisor's events (a Log panel), each vehicle's battery, armed state and mode.

    With ``drone_ids``, the per-drone panels cover exactly those drones (:func:`layout_for`); without,
    the layout as shipped (``swarm_runtime/layouts/swarm.json``: drones 0-2). Foxglove's layout format:
    ``configById`` (panel id -> config), ``layout`` (the split tree of panel ids), ``globalVariables``,
    ``userNodes``, ``playbackConfig``."""
    if drone_ids is None:
        return _shipped_layout()
    return json.dumps(layout_for(drone_ids), indent=2) + "\n"


def write_layout(path: str | os.PathLike[str], drone_ids: Iterable[int] | None = None) -> Path:
    """Write :func:`layout_json` (over ``drone_ids``) to ``path`` (import it in Foxglove: Layouts,
    Import from file).

    Raises
    ------
    OSError
        If ``path`` cannot be written.
    """
    out = Path(path)
    out.write_text(layout_json(drone_ids), encoding="utf-8")
    return out
