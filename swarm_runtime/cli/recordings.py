"""The verbs over recordings: ``swarm info``, ``replay``, ``verify``, ``plot``, ``export``, ``recover``."""

from __future__ import annotations

import argparse
from pathlib import Path

from swarm_runtime.errors import RecordingError, ScenarioError

from .common import EXIT_FAIL, EXIT_LOSSY, EXIT_OK, EXIT_USAGE, console, err, lazy, print_metrics

__all__ = ["add_parsers", "cmd_info", "cmd_recover"]


def _channel_kind(topic: str) -> str:
    """What a recording's channel holds: the message kind, or ``liveliness (<who>)`` for token channels."""
    from swarm_runtime.wire import keys

    try:
        _, kind, _ = keys.parse(topic)
    except ValueError:
        return "-"
    if kind.endswith("/alive"):
        return f"liveliness ({kind.split('/')[0]})"
    names = {
        "world/events": "supervisor events",
        "world/poses": "raw poses",
        "world/ctl": "operator requests",
    }
    return {"world/state": "world state", "cmd": "command", **names}.get(kind, kind)


def _channel_order(topic: str) -> tuple[int, int, str]:
    """Config, world, recorder, then each drone's channels by id."""
    from swarm_runtime.wire import keys

    try:
        _, kind, drone = keys.parse(topic)
    except ValueError:
        return (9, 0, topic)
    if drone is not None:
        return (3, drone, kind)
    world = dict.fromkeys(("world/state", "world/alive", "world/events", "world/poses", "world/ctl"), 1)
    return ({"config": 0, **world, "recorder/alive": 2}.get(kind, 9), 0, kind)


def cmd_info(args: argparse.Namespace) -> int:
    """``swarm info``: the file, its run, its channels and its metrics (text or one JSON object)."""
    import json

    from swarm_runtime.bag.metrics import compute
    from swarm_runtime.bag.recording import Recording

    try:
        rec = Recording.open(args.file)
        metrics = compute(rec)
    except (RecordingError, ValueError, ScenarioError) as exc:
        err(str(exc) if str(args.file) in str(exc) else f"{args.file}: {exc}")
        return EXIT_USAGE
    run = rec.run_id
    channels = [
        {
            "topic": c.topic,
            "kind": _channel_kind(c.topic),
            "encoding": c.message_encoding,
            "schema": c.schema_name,
            "messages": c.count,
        }
        for c in rec.channels
    ]
    start, end = rec.start_ns, rec.end_ns
    duration = (end - start) / 1e9 if start is not None and end is not None else None
    if args.json:
        out = {
            "file": str(args.file),
            "run": run,
            "duration": duration,
            "channels": channels,
            "metrics": metrics.to_dict(),
            "scenario": rec.scenario_toml,
            "truncated": rec.truncated,
        }
        print(json.dumps(out, sort_keys=True))
        return EXIT_OK
    from rich.table import Table

    from swarm_runtime.wire import keys

    con = console(stderr=False)
    con.print(
        f"[bold]file[/bold]      {args.file}"
        + ("  [red](truncated: run `swarm recover`)[/red]" if rec.truncated else "")
    )
    con.print(f"[bold]run[/bold]       {run or '-'}")
    con.print(
        f"[bold]duration[/bold]  {duration:.3f} s" if duration is not None else "[bold]duration[/bold]  -"
    )
    encodings = sorted({c["encoding"] for c in channels})
    if encodings == ["msgpack"]:
        con.print("[bold]format[/bold]    msgpack, not for Foxglove: swarm export FILE --foxglove OUT.mcap")
    else:
        con.print(f"[bold]format[/bold]    {', '.join(encodings) or '-'}")
    prefix = f"{keys.run_root(run)}/" if run else None
    head = f"topic (under {keys.PREFIX}/<run>/)" if prefix else "topic"
    table = Table(head, "kind", "schema", "messages", box=None)
    for c in sorted(channels, key=lambda c: _channel_order(c["topic"])):
        topic = c["topic"]
        if prefix and topic.startswith(prefix):
            topic = topic[len(prefix) :]
        schema = c["schema"] or "-"
        if c["encoding"] != "msgpack":
            schema = f"{schema} ({c['encoding']})"
        table.add_row(topic, c["kind"], schema, str(c["messages"]))
    con.print(table)
    print_metrics(metrics, False, skip=("run",))  # the run id is printed once, above
    return EXIT_OK


def cmd_recover(args: argparse.Namespace) -> int:
    """``swarm recover``: 0 nothing lost, 3 lossy, 2 not a recording, 1 not rebuildable."""
    from swarm_runtime.bag.recording import recover

    src = Path(args.file)
    dst = Path(args.out) if args.out else src.with_name(src.stem + "-recovered.mcap")
    try:
        report = recover(src, dst)
    except RecordingError as exc:
        err(str(exc) if str(src) in str(exc) else f"{src}: {exc}")
        return EXIT_USAGE
    except Exception as exc:  # a file we could not rebuild at all
        err(f"{src}: recovery failed: {exc}")
        return EXIT_FAIL
    state = "LOSSY: the tail after the last complete chunk is gone" if report.lossy else "nothing lost"
    print(
        f"{dst}: kept {report.messages_kept} messages in {report.chunks_kept} chunks, "
        f"{report.metadata_kept} metadata, {report.attachments_kept} attachments; "
        f"{'truncated source, ' if report.truncated else ''}{state}"
        + (f" ({report.lost_bytes} bytes dropped)" if report.lost_bytes else "")
    )
    return EXIT_LOSSY if report.lossy else EXIT_OK


def _cmd_plot(args: argparse.Namespace) -> int:
    # A sweep's output directory gets the sweep's figures; a recording, the run's.
    from swarm_runtime.sweep.plots import is_sweep_dir

    if args.files and is_sweep_dir(Path(args.files[0])):
        return lazy("sweep.plots", "cmd_plot_sweep", args)
    return lazy("bag.plots", "cmd_plot", args)


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Register ``info``, ``replay``, ``verify``, ``plot``, ``export`` and ``recover``."""
    i = sub.add_parser("info", help="what a recording holds, and its metrics")
    i.add_argument("file")
    i.add_argument("--json", action="store_true")
    i.set_defaults(func=cmd_info)

    rp = sub.add_parser("replay", help="publish a recording back onto Zenoh, timed as recorded")
    from swarm_runtime.bag.replay import add_arguments as add_replay_arguments

    add_replay_arguments(rp)
    rp.set_defaults(func=lambda a: lazy("bag.replay", "cmd_replay", a))

    v = sub.add_parser("verify", help="re-run the controllers on the recorded detections, compare")
    v.add_argument("file")
    v.add_argument("--tolerance", type=float, default=1e-6, help="max |du| allowed")
    v.add_argument("--json", action="store_true")
    v.set_defaults(func=lambda a: lazy("bag.verify", "cmd_verify", a))

    pl = sub.add_parser("plot", help="trajectories, h over time, distances, coverage cost, QP (PNG)")
    pl.add_argument(
        "files",
        nargs="+",
        metavar="FILE",
        help="one recording, two to compare side by side, or a sweep directory",
    )
    pl.add_argument(
        "-o", "--out-dir", default=None, help="output directory (default: next to the first file)"
    )
    pl.set_defaults(func=_cmd_plot)

    ex = sub.add_parser("export", help="export a recording for Foxglove")
    ex.add_argument("file")
    ex.add_argument("--foxglove", required=True, metavar="OUT", help="the Foxglove-viewable MCAP to write")
    ex.add_argument("--layout", metavar="FILE", help="also write the Foxglove layout (JSON) for it")
    ex.set_defaults(func=lambda a: lazy("bag.export", "cmd_export", a))

    rc = sub.add_parser("recover", help="rebuild an indexed, finished MCAP from a truncated one")
    rc.add_argument("file")
    rc.add_argument("-o", "--out", help="output file (default: <file>-recovered.mcap)")
    rc.set_defaults(func=cmd_recover)
