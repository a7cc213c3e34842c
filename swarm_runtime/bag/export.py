"""``swarm export FILE --foxglove OUT``: a recording rewritten as an MCAP file the Foxglove app can show.

Foxglove does not decode msgpack, so the export feeds the recording tick by tick (and a flight's
supervisor events and vehicle reports, ``world/events`` and ``world/vehicles``) to the scene builder that
the live viewer uses too (:mod:`swarm_runtime.bag.scene`: the topics, the scene and the JSON Schemas are
described there) and writes what it builds with the ``foxglove-sdk`` MCAP writer. ``--layout FILE`` also
writes the Foxglove layout that goes with it (:func:`swarm_runtime.bag.scene_channels.write_layout`).

Times: every message's log time (and every entity's timestamp) is the SIM time of its tick, anchored at
the recording's first log time: ``start_ns + round(t * 1e9)``. The timeline then plays at the physical
speed of the run (lockstep runs go faster than real time on the wall clock, so recorded times would
not), and still shows the date of the run. The scenario is copied as metadata ``scenario`` (key
``toml``) and attachment ``scenario.toml``.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

from swarm_runtime.bag.plots.run import Run, load_run
from swarm_runtime.bag.recording import Recording
from swarm_runtime.bag.scene import FOV_RADIUS, SCENE_TOPIC, SceneBuilder
from swarm_runtime.bag.scene_channels import FoxgloveChannels, json_schemas, write_layout
from swarm_runtime.errors import DecodeError, RecordingError
from swarm_runtime.progress import LONG_TICKS, recording_bar
from swarm_runtime.wire.messages import Command, Detections, WorldEvent, decode_world_event
from swarm_runtime.wire.vehicle_messages import KIND as VEHICLES_KIND
from swarm_runtime.wire.vehicle_messages import VehicleReport, decode_vehicle_report

__all__ = ["FOV_RADIUS", "SCENE_TOPIC", "ExportReport", "cmd_export", "export_foxglove", "json_schemas"]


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


def _flight(rec: Recording) -> tuple[dict[int, list[WorldEvent]], dict[int, list[VehicleReport]]]:
    """A flight's supervisor events and vehicle reports by tick (none in a simulation); a payload that
    does not decode is skipped, as the recording's other kinds are."""
    events: dict[int, list[WorldEvent]] = {}
    vehicles: dict[int, list[VehicleReport]] = {}
    for msg in rec.messages(kinds=["world_events", VEHICLES_KIND]):
        try:
            if msg.kind == "world_events":
                ev = decode_world_event(msg.payload)
                events.setdefault(ev.tick, []).append(ev)
            else:
                report = decode_vehicle_report(msg.payload)
                vehicles.setdefault(report.tick, []).append(report)
        except DecodeError:
            continue
    return events, vehicles


def export_foxglove(run: Run, out: str | os.PathLike[str], *, show_progress: bool = True) -> ExportReport:
    """Write ``run`` as a Foxglove-viewable MCAP file at ``out`` (replaced if it exists).

    The file is written to a temporary name next to ``out`` and renamed into place when complete.

    Raises
    ------
    OSError
        If ``out`` cannot be written.
    """
    import foxglove

    out_path = Path(out)
    rec, scenario = run.rec, run.scenario
    states = rec.world_states()
    commands = rec.commands()
    detections = rec.detections()
    ids = {int(p[0]) for ws in states for p in ws.poses} | set(commands)
    builder = SceneBuilder(scenario, ids)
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
    ev_at, veh_at = _flight(rec)
    ticks = sorted(set(ws_at) | set(cmd_at) | set(det_at) | set(ev_at) | set(veh_at))

    out_path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{out_path.name}.", suffix=".tmp", dir=out_path.parent)
    os.close(fd)
    try:
        ctx = foxglove.Context()
        writer = foxglove.open_mcap(tmp_name, allow_overwrite=True, context=ctx)
        try:
            sink = FoxgloveChannels(ctx, builder.topics())
            if states:
                t0 = stamp_ns(states[0].t)
                sink.log([builder.room(t0)], t0)
            long = len(ticks) >= LONG_TICKS
            with recording_bar(
                len(ticks), f"exporting {run.path.name}", enabled=show_progress and long
            ) as bar:
                # A tick's order on the wire: detections, the commands answering them, then the state.
                for tick in ticks:
                    for drone, det in sorted(det_at.get(tick, {}).items()):
                        sink.log(builder.detections(drone, det), stamp_ns(det.t))
                    for drone, cmd in sorted(cmd_at.get(tick, {}).items()):
                        sink.log(builder.command(drone, cmd), stamp_ns(cmd.t))
                    ws = ws_at.get(tick)
                    if ws is not None:
                        sink.log(builder.world_state(ws, stamp_ns(ws.t)), stamp_ns(ws.t))
                    # a flight's: what the vehicles reported at the tick, what the supervisor decided
                    for report in veh_at.get(tick, ()):
                        sink.log(builder.vehicles(report), stamp_ns(report.t))
                    for ev in ev_at.get(tick, ()):
                        sink.log(builder.event(ev, stamp_ns(ev.t)), stamp_ns(ev.t))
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
    counts = {t: n for t, n in sink.counts.items() if n}
    return ExportReport(out_path, len(states), dict(sorted(counts.items())), base_ns)


def _err(msg: str) -> None:
    print(f"swarm: {msg}", file=sys.stderr)


def cmd_export(args: argparse.Namespace) -> int:
    """``swarm export FILE --foxglove OUT [--layout FILE]``: 0 ok, 2 bad input (one line on stderr), 1 write failure."""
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
        if getattr(args, "layout", None):
            write_layout(args.layout, run.scenario.drone_ids)
            print(f"{args.layout}: Foxglove layout (Layouts > Import from file)")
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
