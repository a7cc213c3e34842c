"""The Foxglove view of a run: one scene builder for the offline export and the live viewer.

:class:`SceneBuilder` turns the run's messages (world states, detections, commands) into what Foxglove
shows, and knows nothing of where they come from or go to: ``swarm export --foxglove`` feeds it a
recording tick by tick, ``swarm view`` feeds it the newest samples off Zenoh.
:class:`~swarm_runtime.bag.scene_channels.FoxgloveChannels` logs what it builds to a ``foxglove.Context`` (an
MCAP file, a WebSocket server, or both).

Topics (stable: one layout serves every run):

* ``/scene`` (``foxglove.SceneUpdate``, protobuf): per world state, one entity per drone (id ``drone
  <id>``, frame ``world``; metadata ``tick`` and ``t``): an arrow at its pose (heading), its FOV wedge (a
  translucent triangle fan of angle beta and radius :data:`FOV_RADIUS`, with its outline), its detection
  edges (lines to every neighbour it detects), its id as a text; and an entity ``guarded pairs``: a line
  between the two drones of every guarded pair (an edge at tick 0, see below) labelled with their
  distance, red once below the safe distance;
* ``/room`` (``foxglove.SceneUpdate``): the room outline;
* JSON channels with JSON Schemas, per drone ``<id>``: ``/drone/<id>/pose``,
  ``/drone/<id>/h``, ``/drone/<id>/u``, ``/drone/<id>/u_des``, ``/drone/<id>/qp``,
  ``/drone/<id>/detections``; and ``/world/metrics`` (pair distances, edge counts) and ``/world/qp``
  (minima of h over every drone's last command, worst solve time, status counts), with the schemas of
  :func:`~swarm_runtime.bag.scene_channels.json_schemas`;
* the flight (hardware mode; empty in a simulation): ``/world/events`` (the supervisor's decisions,
  typed), ``/log`` (the same as ``foxglove.Log`` lines) and ``/drone/<id>/vehicle`` (what each vehicle
  reports: mode, armed, battery...), built by :mod:`swarm_runtime.bag.scene_flight`.

Their JSON Schemas, the sink that logs the items to a ``foxglove.Context`` and the Foxglove layout are in
:mod:`swarm_runtime.bag.scene_channels`.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

from swarm_runtime.bag import scene_flight
from swarm_runtime.bag.plots.style import PALETTE
from swarm_runtime.control import frames
from swarm_runtime.scenario import Scenario
from swarm_runtime.wire.messages import QP_STATUSES, Command, Detections, WorldEvent, WorldState
from swarm_runtime.wire.vehicle_messages import VehicleReport

__all__ = [
    "FOV_RADIUS",
    "METRICS_TOPIC",
    "QP_SUMMARY_TOPIC",
    "ROOM_TOPIC",
    "SCENE_TOPIC",
    "Item",
    "SceneBuilder",
]

#: Radius of the FOV wedge drawn in the scene, m.
FOV_RADIUS = 0.6
#: Topic of the per-tick scene.
SCENE_TOPIC = "/scene"
#: Topic of the room outline.
ROOM_TOPIC = "/room"
#: Per world state: pair distances and edge counts.
METRICS_TOPIC = "/world/metrics"
#: Per world state: the swarm's QP at a glance (minima over every drone's last command).
QP_SUMMARY_TOPIC = "/world/qp"
#: The per-drone JSON channels: name -> schema kind.
DRONE_CHANNELS = {
    "pose": "pose",
    "h": "h",
    "u": "u",
    "u_des": "u",
    "qp": "qp",
    "detections": "detections",
    "vehicle": "vehicle",
}
_WEDGE_SEGMENTS = 16
_Z = 0.0


def _fm() -> Any:
    """The SDK's message classes (``foxglove.messages`` since 0.30, ``foxglove.schemas`` before)."""
    try:
        from foxglove import messages as fm
    except ImportError:  # pragma: no cover - older foxglove-sdk
        from foxglove import schemas as fm
    return fm


# ------------------------------------------------------------------------------------------------ scene


def _rgba(hex_color: str, alpha: float) -> Any:
    h = hex_color.lstrip("#")
    r, g, b = (int(h[k : k + 2], 16) / 255.0 for k in (0, 2, 4))
    return _fm().Color(r=r, g=g, b=b, a=alpha)


def timestamp(ns: int) -> Any:
    """A ``foxglove.Timestamp`` of ``ns`` nanoseconds since the epoch."""
    return _fm().Timestamp(ns // 1_000_000_000, ns % 1_000_000_000)


def _identity() -> Any:
    fm = _fm()
    return fm.Pose(
        position=fm.Vector3(x=0.0, y=0.0, z=0.0), orientation=fm.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)
    )


def _yaw_pose(x: float, y: float, theta: float, z: float = _Z) -> Any:
    fm = _fm()
    return fm.Pose(
        position=fm.Vector3(x=x, y=y, z=z),
        orientation=fm.Quaternion(x=0.0, y=0.0, z=math.sin(theta / 2.0), w=math.cos(theta / 2.0)),
    )


def _line(kind: str, pts: Iterable[tuple[float, float]], thickness: float, color: Any) -> Any:
    fm = _fm()
    return fm.LinePrimitive(
        type=getattr(fm.LinePrimitiveLineType, kind),
        pose=_identity(),
        thickness=thickness,
        points=[fm.Point3(x=px, y=py, z=_Z) for px, py in pts],
        color=color,
    )


def _text(x: float, y: float, text: str, color: Any, size: float = 14.0, z: float = 0.25) -> Any:
    return _fm().TextPrimitive(
        pose=_yaw_pose(x, y, 0.0, z=z),
        billboard=True,
        font_size=size,
        scale_invariant=True,
        color=color,
        text=text,
    )


@dataclass(frozen=True)
class Item:
    """One message to log: ``topic``, its ``kind`` (``scene`` or a :func:`json_schemas` key), ``msg``."""

    topic: str
    kind: str
    msg: Any


class SceneBuilder:
    """Builds the Foxglove messages of one run from its messages, in the order they happen.

    Parameters
    ----------
    scenario : Scenario
        The run's scenario (room, beta, safe distance, drone ids).
    drone_ids : iterable of int, optional
        The drones to draw; default the scenario's.

    Notes
    -----
    Guarded pairs are the pairs with an edge at tick 0: those of :meth:`set_initial` (the viewer that
    joins mid-run asks the world for tick 0's state), else of the first world state given (tick 0 when
    the builder sees the run from its start, as the export and ``swarm run --view`` do).
    """

    def __init__(self, scenario: Scenario, drone_ids: Iterable[int] | None = None) -> None:
        self.scenario = scenario
        self.ids = sorted(set(scenario.drone_ids) | set(drone_ids or ()))
        self.colors = {i: PALETTE[k % len(PALETTE)] for k, i in enumerate(self.ids)}
        self.beta = math.radians(scenario.cbf.beta_deg)
        self.safe_distance = scenario.cbf.safe_distance
        self.initial: set[tuple[int, int]] | None = None
        self.guarded: set[tuple[int, int]] = set()
        self.last_cmd: dict[int, Command] = {}

    def set_initial(self, edges: Iterable[tuple[int, int]]) -> None:
        """The run's initial edges (tick 0's), and so its guarded pairs, whatever tick comes first."""
        initial = {(int(i), int(j)) for i, j in edges}
        self.guarded = {(min(i, j), max(i, j)) for i, j in initial}
        self.initial = initial

    def topics(self) -> list[tuple[str, str]]:
        """Every channel as ``(topic, kind)``: declared up front, so each exists even if it stays empty."""
        out = [(SCENE_TOPIC, "scene"), (ROOM_TOPIC, "scene")]
        for i in self.ids:
            out += [(f"/drone/{i}/{name}", kind) for name, kind in DRONE_CHANNELS.items()]
        return [
            *out,
            (METRICS_TOPIC, "metrics"),
            (QP_SUMMARY_TOPIC, "qp_summary"),
            (scene_flight.EVENTS_TOPIC, "event"),
            (scene_flight.LOG_TOPIC, "log"),
        ]

    def color(self, drone: int) -> str:
        return self.colors.get(drone, "#555555")

    # -------------------------------------------------------------------------------------- scene

    def room(self, stamp_ns: int) -> Item:
        """The room outline (log it once, or on every new client)."""
        fm = _fm()
        bounds = self.scenario.world.bounds
        entity = fm.SceneEntity(
            timestamp=timestamp(stamp_ns),
            frame_id="world",
            id="room",
            lines=[_line("LineStrip", (*bounds, bounds[0]), 0.03, fm.Color(r=0.9, g=0.9, b=0.9, a=1.0))],
        )
        return Item(ROOM_TOPIC, "scene", fm.SceneUpdate(entities=[entity]))

    def _drone_entity(
        self, ws: WorldState, drone: int, pose: tuple[float, float, float], targets: list[Any], stamp: Any
    ) -> Any:
        fm = _fm()
        color = self.color(drone)
        x, y, th = pose
        beta = self.beta
        arc = [
            frames.body_to_world(pose, (FOV_RADIUS * math.cos(a), FOV_RADIUS * math.sin(a)))
            for a in (-beta / 2.0 + beta * k / _WEDGE_SEGMENTS for k in range(_WEDGE_SEGMENTS + 1))
        ]
        fan: list[tuple[float, float]] = []
        for k in range(_WEDGE_SEGMENTS):
            fan += [(x, y), arc[k], arc[k + 1]]
        lines = [_line("LineStrip", [(x, y), *arc, (x, y)], 0.015, _rgba(color, 0.8))]
        if targets:
            pts = [p for tx, ty in targets for p in ((x, y), (tx, ty))]
            lines.append(_line("LineList", pts, 0.02, _rgba(color, 0.9)))
        return fm.SceneEntity(
            timestamp=stamp,
            frame_id="world",
            id=f"drone {drone}",
            metadata=[
                fm.KeyValuePair(key="tick", value=str(ws.tick)),
                fm.KeyValuePair(key="t", value=repr(ws.t)),
            ],
            arrows=[
                fm.ArrowPrimitive(
                    pose=_yaw_pose(x, y, th),
                    shaft_length=0.25,
                    shaft_diameter=0.05,
                    head_length=0.12,
                    head_diameter=0.12,
                    color=_rgba(color, 1.0),
                )
            ],
            triangles=[
                fm.TriangleListPrimitive(
                    pose=_identity(),
                    points=[fm.Point3(x=px, y=py, z=_Z) for px, py in fan],
                    color=_rgba(color, 0.25),
                )
            ],
            lines=lines,
            texts=[_text(x, y, str(drone), _rgba(color, 1.0))],
        )

    def _pairs_entity(self, poses: dict[int, tuple[float, float, float]], stamp: Any) -> Any:
        fm = _fm()
        near, far, texts = [], [], []
        for i, j in sorted(self.guarded):
            if i not in poses or j not in poses:
                continue
            (xi, yi, _), (xj, yj, _) = poses[i], poses[j]
            d = math.hypot(xi - xj, yi - yj)
            (near if d < self.safe_distance else far).extend(((xi, yi), (xj, yj)))
            red = d < self.safe_distance
            color = fm.Color(r=1.0, g=0.2, b=0.2, a=1.0) if red else fm.Color(r=0.6, g=0.6, b=0.6, a=0.9)
            texts.append(_text((xi + xj) / 2, (yi + yj) / 2, f"{d:.2f} m", color, size=11.0, z=0.1))
        lines = []
        if far:
            lines.append(_line("LineList", far, 0.008, fm.Color(r=0.6, g=0.6, b=0.6, a=0.5)))
        if near:
            lines.append(_line("LineList", near, 0.03, fm.Color(r=1.0, g=0.2, b=0.2, a=1.0)))
        return fm.SceneEntity(timestamp=stamp, frame_id="world", id="guarded pairs", lines=lines, texts=texts)

    def world_state(self, ws: WorldState, stamp_ns: int) -> list[Item]:
        """The scene, the metrics, the swarm's QP summary and each drone's pose at world state ``ws``."""
        fm = _fm()
        if self.initial is None:
            self.set_initial(ws.edges)
        stamp = timestamp(stamp_ns)
        poses = {int(i): (x, y, th) for i, x, y, th in ws.poses}
        targets: dict[int, list[tuple[float, float]]] = {i: [] for i in poses}
        for i, j in ws.edges:
            if i in poses and j in poses:
                targets[i].append(poses[j][:2])
        entities = [self._drone_entity(ws, i, poses[i], targets[i], stamp) for i in sorted(poses)]
        entities.append(self._pairs_entity(poses, stamp))
        out = [
            Item(SCENE_TOPIC, "scene", fm.SceneUpdate(entities=entities)),
            Item(METRICS_TOPIC, "metrics", self._metrics(ws, poses)),
            Item(QP_SUMMARY_TOPIC, "qp_summary", self._qp_summary(ws)),
        ]
        for i in sorted(poses):
            x, y, th = poses[i]
            out.append(
                Item(f"/drone/{i}/pose", "pose", {"tick": ws.tick, "t": ws.t, "x": x, "y": y, "theta": th})
            )
        return out

    def _metrics(self, ws: WorldState, poses: dict[int, tuple[float, float, float]]) -> dict[str, Any]:
        ids = sorted(poses)
        pairs = []
        best_all = best_guarded = math.inf
        for n, i in enumerate(ids):
            for j in ids[n + 1 :]:
                d = math.hypot(poses[i][0] - poses[j][0], poses[i][1] - poses[j][1])
                guarded = (i, j) in self.guarded
                pairs.append({"i": i, "j": j, "distance": d, "guarded": guarded})
                best_all = min(best_all, d)
                if guarded:
                    best_guarded = min(best_guarded, d)
        edges = {(int(i), int(j)) for i, j in ws.edges}
        out: dict[str, Any] = {
            "tick": ws.tick,
            "t": ws.t,
            "pairs": pairs,
            "edges": len(edges),
            "initial_edges_kept": len((self.initial or set()) & edges),
        }
        if math.isfinite(best_all):
            out["min_distance_all"] = best_all
        if math.isfinite(best_guarded):
            out["min_distance_guarded"] = best_guarded
        return out

    def _qp_summary(self, ws: WorldState) -> dict[str, Any]:
        cmds = list(self.last_cmd.values())
        out: dict[str, Any] = {"tick": ws.tick, "t": ws.t, "drones": len(cmds)}
        for s in QP_STATUSES:
            out[f"n_{s}"] = sum(1 for c in cmds if c.qp.status == s)
        rows = [row for c in cmds for row in c.qp.h]
        if rows:
            for k in (1, 2, 3):
                out[f"min_h{k}"] = min(row[k] for row in rows)
        if cmds:
            out["max_solve_us"] = max(c.qp.solve_us for c in cmds)
        return out

    # -------------------------------------------------------------------------------------- drones

    def detections(self, drone: int, det: Detections) -> list[Item]:
        """Drone ``drone``'s detections as a JSON message."""
        msg = {
            "tick": det.tick,
            "t": det.t,
            "neighbors": [{"id": j, "x": x, "y": y} for j, x, y in det.neighbors],
            "count": len(det.neighbors),
        }
        return [Item(f"/drone/{drone}/detections", "detections", msg)]

    def command(self, drone: int, cmd: Command) -> list[Item]:
        """Drone ``drone``'s command: its h, u, u_des and qp messages."""
        self.last_cmd[drone] = cmd
        h: dict[str, Any] = {
            "tick": cmd.tick,
            "t": cmd.t,
            "neighbors": [{"id": j, "h1": a, "h2": b, "h3": c} for j, a, b, c, *_ in cmd.qp.h],
        }
        if cmd.qp.h:
            for k in (1, 2, 3):
                h[f"min_h{k}"] = min(row[k] for row in cmd.qp.h)
        root = f"/drone/{drone}"
        return [
            Item(f"{root}/h", "h", h),
            Item(f"{root}/u", "u", _velocity(cmd.tick, cmd.t, cmd.u)),
            Item(f"{root}/u_des", "u", _velocity(cmd.tick, cmd.t, cmd.u_des)),
            Item(f"{root}/qp", "qp", qp_message(cmd)),
        ]

    # -------------------------------------------------------------------------------------- the flight

    def event(self, ev: WorldEvent, stamp_ns: int) -> list[Item]:
        """A supervisor event: typed on ``/world/events`` and as a ``foxglove.Log`` line on ``/log``."""
        fm = _fm()
        level = getattr(fm.LogLevel, scene_flight.event_level(ev.kind, ev.phase).capitalize())
        line = fm.Log(
            timestamp=timestamp(stamp_ns), level=level, message=scene_flight.log_text(ev), name="supervisor"
        )
        return [
            Item(scene_flight.EVENTS_TOPIC, "event", scene_flight.event_message(ev)),
            Item(scene_flight.LOG_TOPIC, "log", line),
        ]

    def vehicles(self, report: VehicleReport) -> list[Item]:
        """A ``world/vehicles`` report: one ``/drone/<id>/vehicle`` message per row."""
        return [
            Item(scene_flight.vehicle_topic(row.id), "vehicle", scene_flight.vehicle_message(report, row))
            for row in report.vehicles
        ]


def _velocity(tick: int, t: float, u: tuple[float, float, float]) -> dict[str, Any]:
    return {"tick": tick, "t": t, "vx": u[0], "vy": u[1], "omega": u[2]}


def qp_message(cmd: Command) -> dict[str, Any]:
    """The ``/drone/<id>/qp`` message of ``cmd``: status, solve time, which drones entered the QP with
    which rows, and the relaxation's slacks (commands recorded before proximity sensing decode with no
    proximity rows and zero slacks)."""
    qp = cmd.qp
    return {
        "tick": cmd.tick,
        "t": cmd.t,
        "status": qp.status,
        "status_code": QP_STATUSES.index(qp.status) if qp.status in QP_STATUSES else -1,
        "solve_us": qp.solve_us,
        "used": list(qp.used),
        "n_used": len(qp.used),
        "proximity": [int(j) for j in qp.proximity],
        "slack_fov": float(qp.slack_fov),
        "slack_distance": float(qp.slack_distance),
    }
