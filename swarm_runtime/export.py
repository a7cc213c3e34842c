"""``swarm export FILE --foxglove OUT``: a recording rewritten as an MCAP file the Foxglove app can show.

Foxglove does not decode msgpack, so the export re-encodes what a swarm recording holds with the
``foxglove-sdk`` writer:

* ``/scene`` (``foxglove.SceneUpdate``, protobuf): one update per world/state tick with one entity per
  drone (id ``drone <id>``, frame ``world``): an arrow at its pose, its FOV wedge (a translucent
  triangle fan of angle beta and radius :data:`FOV_RADIUS`, with its outline) and its detection edges
  (lines to every neighbour it detects at that tick, from the world state), and its id as a text;
* ``/room`` (``foxglove.SceneUpdate``): the room outline, once, at the first tick;
* JSON channels with JSON schemas, for the Plot and Raw Messages panels, per drone ``<id>``:
  ``/drone/<id>/pose`` (x, y, theta), ``/drone/<id>/h`` (``neighbors[]`` with id, h1, h2, h3, and
  ``min_h1``, ``min_h2``, ``min_h3`` when there is one), ``/drone/<id>/u`` and ``/drone/<id>/u_des``
  (vx, vy, omega, body frame), ``/drone/<id>/qp`` (status, ``status_code`` = index in
  :data:`~swarm_runtime.messages.QP_STATUSES`, solve_us, used, n_used), ``/drone/<id>/detections``
  (``neighbors[]`` with id, x, y, body frame); and ``/world/metrics`` (minimum pair distance over all pairs
  and over the guarded ones, number of edges, initial edges kept). Plot paths such as
  ``/drone/0/h.min_h1`` or ``/drone/0/h.neighbors[:]{id==1}.h2`` work.

Times: every message's log time (and every entity's timestamp) is the SIM time of its tick, anchored at
the recording's first log time: ``start_ns + round(t * 1e9)``. The timeline then plays at the physical
speed of the run (lockstep runs go faster than real time on the wall clock, so recorded times would
not), and still shows the date of the run. The scenario is copied as metadata ``scenario`` (key
``toml``) and attachment ``scenario.toml``.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from . import frames
from .errors import RecordingError
from .messages import QP_STATUSES, Command, Detections, WorldState
from .plots import LONG_TICKS, PALETTE, Run, load_run, progress

__all__ = ["FOV_RADIUS", "SCENE_TOPIC", "ExportReport", "cmd_export", "export_foxglove", "json_schemas"]

#: Radius of the FOV wedge drawn in the scene, m.
FOV_RADIUS = 0.6
#: Topic of the per-tick scene.
SCENE_TOPIC = "/scene"
#: Topic of the room outline.
ROOM_TOPIC = "/room"
_WEDGE_SEGMENTS = 16
_Z = 0.0


def _fm() -> Any:
    """The SDK's message classes (``foxglove.messages`` since 0.30, ``foxglove.schemas`` before)."""
    try:
        from foxglove import messages as fm
    except ImportError:  # pragma: no cover - older foxglove-sdk
        from foxglove import schemas as fm
    return fm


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


def json_schemas() -> dict[str, dict[str, Any]]:
    """The JSON schema of each JSON channel kind (``pose``, ``h``, ``u``, ``qp``, ``detections``, ``metrics``)."""
    velocity = {"vx": _NUM, "vy": _NUM, "omega": _NUM}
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
                "neighbors": {
                    "type": "array",
                    "items": {
                        "type": "object",
                        "properties": {"id": _INT, "h1": _NUM, "h2": _NUM, "h3": _NUM},
                        "required": ["id", "h1", "h2", "h3"],
                    },
                },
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
            f"CBF QP diagnostics; status_code is the index of status in {list(QP_STATUSES)}.",
            {
                "status": {"enum": list(QP_STATUSES)},
                "status_code": _INT,
                "solve_us": _NUM,
                "used": {"type": "array", "items": _INT},
                "n_used": _INT,
            },
            ["status", "status_code", "solve_us", "used", "n_used"],
        ),
        "detections": _obj(
            "swarm.foxglove.Detections",
            "Neighbours the drone detects, in its body frame (x forward, y left), m.",
            {
                "neighbors": {
                    "type": "array",
                    "items": {
                        "type": "object",
                        "properties": {"id": _INT, "x": _NUM, "y": _NUM},
                        "required": ["id", "x", "y"],
                    },
                },
                "count": _INT,
            },
            ["neighbors", "count"],
        ),
        "metrics": _obj(
            "swarm.foxglove.WorldMetrics",
            "Per tick: minimum pair distance (all pairs; guarded = pairs with an initial edge), m; edge counts.",
            {
                "min_distance_all": _NUM,
                "min_distance_guarded": _NUM,
                "edges": _INT,
                "initial_edges_kept": _INT,
            },
            ["edges", "initial_edges_kept"],
        ),
    }


# ------------------------------------------------------------------------------------------------ scene


def _rgba(hex_color: str, alpha: float) -> Any:
    fm = _fm()
    h = hex_color.lstrip("#")
    r, g, b = (int(h[k : k + 2], 16) / 255.0 for k in (0, 2, 4))
    return fm.Color(r=r, g=g, b=b, a=alpha)


def _timestamp(ns: int) -> Any:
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


def _drone_entity(
    drone: int,
    pose: tuple[float, float, float],
    targets: list[tuple[float, float]],
    color: str,
    beta: float,
    stamp: Any,
) -> Any:
    fm = _fm()
    x, y, th = pose
    arc = [
        frames.body_to_world(pose, (FOV_RADIUS * math.cos(a), FOV_RADIUS * math.sin(a)))
        for a in (-beta / 2.0 + beta * k / _WEDGE_SEGMENTS for k in range(_WEDGE_SEGMENTS + 1))
    ]
    fan = []
    for k in range(_WEDGE_SEGMENTS):
        fan += [(x, y), arc[k], arc[k + 1]]
    outline = [(x, y), *arc, (x, y)]
    lines = [
        fm.LinePrimitive(
            type=fm.LinePrimitiveLineType.LineStrip,
            pose=_identity(),
            thickness=0.015,
            points=[fm.Point3(x=px, y=py, z=_Z) for px, py in outline],
            color=_rgba(color, 0.8),
        )
    ]
    if targets:
        pts = []
        for tx, ty in targets:
            pts += [fm.Point3(x=x, y=y, z=_Z), fm.Point3(x=tx, y=ty, z=_Z)]
        lines.append(
            fm.LinePrimitive(
                type=fm.LinePrimitiveLineType.LineList,
                pose=_identity(),
                thickness=0.02,
                points=pts,
                color=_rgba(color, 0.9),
            )
        )
    return fm.SceneEntity(
        timestamp=stamp,
        frame_id="world",
        id=f"drone {drone}",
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
        texts=[
            fm.TextPrimitive(
                pose=_yaw_pose(x, y, 0.0, z=0.25),
                billboard=True,
                font_size=14.0,
                scale_invariant=True,
                color=_rgba(color, 1.0),
                text=str(drone),
            )
        ],
    )


def _scene(ws: WorldState, colors: dict[int, str], beta: float, stamp: Any) -> Any:
    fm = _fm()
    poses = {int(i): (x, y, th) for i, x, y, th in ws.poses}
    targets: dict[int, list[tuple[float, float]]] = {i: [] for i in poses}
    for i, j in ws.edges:
        if i in poses and j in poses:
            targets[i].append(poses[j][:2])
    return fm.SceneUpdate(
        entities=[
            _drone_entity(i, poses[i], targets[i], colors.get(i, "#555555"), beta, stamp)
            for i in sorted(poses)
        ]
    )


def _room(bounds: tuple[tuple[float, float], ...], stamp: Any) -> Any:
    fm = _fm()
    pts = [fm.Point3(x=float(x), y=float(y), z=_Z) for x, y in (*bounds, bounds[0])]
    return fm.SceneUpdate(
        entities=[
            fm.SceneEntity(
                timestamp=stamp,
                frame_id="world",
                id="room",
                lines=[
                    fm.LinePrimitive(
                        type=fm.LinePrimitiveLineType.LineStrip,
                        pose=_identity(),
                        thickness=0.03,
                        points=pts,
                        color=fm.Color(r=0.9, g=0.9, b=0.9, a=1.0),
                    )
                ],
            )
        ]
    )


# ------------------------------------------------------------------------------------------------ JSON


def _h_msg(cmd: Command) -> dict[str, Any]:
    out: dict[str, Any] = {
        "tick": cmd.tick,
        "t": cmd.t,
        "neighbors": [{"id": j, "h1": a, "h2": b, "h3": c} for j, a, b, c in cmd.qp.h],
    }
    if cmd.qp.h:
        for k in (1, 2, 3):
            out[f"min_h{k}"] = min(row[k] for row in cmd.qp.h)
    return out


def _u_msg(tick: int, t: float, u: tuple[float, float, float]) -> dict[str, Any]:
    return {"tick": tick, "t": t, "vx": u[0], "vy": u[1], "omega": u[2]}


def _qp_msg(cmd: Command) -> dict[str, Any]:
    status = cmd.qp.status
    return {
        "tick": cmd.tick,
        "t": cmd.t,
        "status": status,
        "status_code": QP_STATUSES.index(status) if status in QP_STATUSES else -1,
        "solve_us": cmd.qp.solve_us,
        "used": list(cmd.qp.used),
        "n_used": len(cmd.qp.used),
    }


def _det_msg(det: Detections) -> dict[str, Any]:
    return {
        "tick": det.tick,
        "t": det.t,
        "neighbors": [{"id": j, "x": x, "y": y} for j, x, y in det.neighbors],
        "count": len(det.neighbors),
    }


def _metrics_msg(
    ws: WorldState, guarded: set[tuple[int, int]], initial: set[tuple[int, int]]
) -> dict[str, Any]:
    pos = [(int(i), x, y) for i, x, y, _ in ws.poses]
    best_all = math.inf
    best_guarded = math.inf
    for n, (i, xi, yi) in enumerate(pos):
        for j, xj, yj in pos[n + 1 :]:
            d = math.hypot(xi - xj, yi - yj)
            best_all = min(best_all, d)
            if (min(i, j), max(i, j)) in guarded:
                best_guarded = min(best_guarded, d)
    edges = {(int(i), int(j)) for i, j in ws.edges}
    out: dict[str, Any] = {
        "tick": ws.tick,
        "t": ws.t,
        "edges": len(edges),
        "initial_edges_kept": len(initial & edges),
    }
    if math.isfinite(best_all):
        out["min_distance_all"] = best_all
    if math.isfinite(best_guarded):
        out["min_distance_guarded"] = best_guarded
    return out


# ------------------------------------------------------------------------------------------------ export


@dataclass
class ExportReport:
    """What :func:`export_foxglove` wrote."""

    path: Path
    ticks: int
    counts: dict[str, int] = field(default_factory=dict)
    log_time_start_ns: int = 0

    @property
    def messages(self) -> int:
        return sum(self.counts.values())


def export_foxglove(run: Run, out: str | os.PathLike[str], *, show_progress: bool = True) -> ExportReport:
    """Write ``run`` as a Foxglove-viewable MCAP file at ``out`` (replaced if it exists).

    The file is written to a temporary name next to ``out`` and renamed into place when complete.

    Raises
    ------
    OSError
        If ``out`` cannot be written.
    """
    import foxglove
    from foxglove.channels import SceneUpdateChannel

    out_path = Path(out)
    rec, scenario = run.rec, run.scenario
    states = rec.world_states()
    commands = rec.commands()
    detections = rec.detections()
    ids = sorted(set(scenario.drone_ids) | {int(p[0]) for ws in states for p in ws.poses} | set(commands))
    colors = {i: PALETTE[k % len(PALETTE)] for k, i in enumerate(ids)}
    beta = math.radians(scenario.cbf.beta_deg)
    base_ns = rec.start_ns or 0

    def stamp_ns(t: float) -> int:
        return base_ns + round(t * 1e9)

    # tick -> what happened at it
    cmd_at: dict[int, dict[int, Command]] = {}
    for drone, rows in commands.items():
        for tick, cmd in rows:
            cmd_at.setdefault(tick, {})[drone] = cmd
    det_at: dict[int, dict[int, Detections]] = {}
    for drone, rows in detections.items():
        for tick, det in rows:
            det_at.setdefault(tick, {})[drone] = det
    ws_at = {ws.tick: ws for ws in states}
    ticks = sorted(set(ws_at) | set(cmd_at) | set(det_at))
    initial = {(int(i), int(j)) for i, j in states[0].edges} if states else set()
    guarded = {(min(i, j), max(i, j)) for i, j in initial}

    out_path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{out_path.name}.", suffix=".tmp", dir=out_path.parent)
    os.close(fd)
    counts: dict[str, int] = {}
    try:
        ctx = foxglove.Context()
        writer = foxglove.open_mcap(tmp_name, allow_overwrite=True, context=ctx)
        try:
            scene = SceneUpdateChannel(SCENE_TOPIC, context=ctx)
            room = SceneUpdateChannel(ROOM_TOPIC, context=ctx)
            schemas = json_schemas()
            json_channels: dict[str, Any] = {}

            def channel(topic: str, kind: str) -> Any:
                ch = json_channels.get(topic)
                if ch is None:
                    ch = json_channels[topic] = foxglove.Channel(topic, schema=schemas[kind], context=ctx)
                return ch

            def log_json(topic: str, kind: str, msg: dict[str, Any], t: float) -> None:
                channel(topic, kind).log(msg, log_time=stamp_ns(t))
                counts[topic] = counts.get(topic, 0) + 1

            # Channels of every drone up front, so each topic exists even if it never gets a message.
            for i in ids:
                for name, kind in (("pose", "pose"), ("h", "h"), ("u", "u"), ("u_des", "u"), ("qp", "qp")):
                    channel(f"/drone/{i}/{name}", kind)
                channel(f"/drone/{i}/detections", "detections")
            channel("/world/metrics", "metrics")
            if states:
                t0 = stamp_ns(states[0].t)
                room.log(_room(scenario.world.bounds, _timestamp(t0)), log_time=t0)
                counts[ROOM_TOPIC] = 1
            long = len(ticks) >= LONG_TICKS
            with progress(len(ticks), f"exporting {run.path.name}", enabled=show_progress and long) as bar:
                for tick in ticks:
                    ws = ws_at.get(tick)
                    if ws is not None:
                        ns = stamp_ns(ws.t)
                        scene.log(_scene(ws, colors, beta, _timestamp(ns)), log_time=ns)
                        counts[SCENE_TOPIC] = counts.get(SCENE_TOPIC, 0) + 1
                        log_json("/world/metrics", "metrics", _metrics_msg(ws, guarded, initial), ws.t)
                        for i, x, y, th in ws.poses:
                            msg = {"tick": ws.tick, "t": ws.t, "x": x, "y": y, "theta": th}
                            log_json(f"/drone/{int(i)}/pose", "pose", msg, ws.t)
                    for drone, det in sorted(det_at.get(tick, {}).items()):
                        log_json(f"/drone/{drone}/detections", "detections", _det_msg(det), det.t)
                    for drone, cmd in sorted(cmd_at.get(tick, {}).items()):
                        log_json(f"/drone/{drone}/h", "h", _h_msg(cmd), cmd.t)
                        log_json(f"/drone/{drone}/u", "u", _u_msg(cmd.tick, cmd.t, cmd.u), cmd.t)
                        log_json(f"/drone/{drone}/u_des", "u", _u_msg(cmd.tick, cmd.t, cmd.u_des), cmd.t)
                        log_json(f"/drone/{drone}/qp", "qp", _qp_msg(cmd), cmd.t)
                    bar.advance()
            if rec.scenario_toml is not None:
                writer.write_metadata("scenario", {"toml": rec.scenario_toml})
                writer.attach(
                    log_time=base_ns,
                    create_time=base_ns,
                    name="scenario.toml",
                    media_type="application/toml",
                    data=rec.scenario_toml.encode("utf-8"),
                )
            writer.write_metadata(
                "export",
                {
                    "source": str(run.path),
                    "log_time": "sim time of each tick, anchored at the source's first log time (ns)",
                    "anchor_ns": str(base_ns),
                    "cbf_enabled": str(scenario.cbf_enabled).lower(),
                },
            )
        finally:
            writer.close()
        os.chmod(tmp_name, 0o644)
        os.replace(tmp_name, out_path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp_name)
        raise
    return ExportReport(out_path, len(states), dict(sorted(counts.items())), base_ns)


def _err(msg: str) -> None:
    print(f"swarm: {msg}", file=sys.stderr)


def cmd_export(args: argparse.Namespace) -> int:
    """``swarm export FILE --foxglove OUT``: 0 ok, 2 bad input (one line on stderr), 1 write failure."""
    src = Path(args.file)
    out = Path(args.foxglove)
    try:
        run = load_run(src)
    except RecordingError as exc:
        _err(str(exc) if str(src) in str(exc) else f"{src}: {exc}")
        return 2
    with contextlib.suppress(OSError):
        if out.exists() and out.resolve() == src.resolve():
            _err(f"{out}: the output would overwrite the input recording")
            return 2
    if out.is_dir():
        _err(f"{out}: is a directory (give the file to write)")
        return 2
    if run.rec.truncated:
        _err(f"warning: {src} is truncated (its writer was killed): exporting its complete chunks")
    try:
        report = export_foxglove(run, out)
    except OSError as exc:
        _err(f"{out}: cannot write ({exc.strerror or exc})")
        return 2
    except Exception as exc:  # the sdk's own errors (e.g. a failed MCAP write)
        _err(f"{out}: export failed ({type(exc).__name__}: {exc})")
        return 1
    topics = len(report.counts)
    print(
        f"{report.path}: {report.ticks} scenes on {SCENE_TOPIC}, {report.messages} messages on {topics} topics"
    )
    return 0
