"""``swarm``: the command line. Thin: each verb parses, calls the library, prints, returns an exit code.

Exit codes: 0 success; 1 failure of the run or the check; 2 bad input (scenario, file, arguments);
3 lossy recovery (``swarm recover``).
"""

from __future__ import annotations

import argparse
import json
import logging
import signal
import sys
import time
from pathlib import Path
from typing import Any

from swarm_runtime.errors import RecordingError, ScenarioError, SwarmError
from swarm_runtime.scenario import with_overrides

EXIT_OK, EXIT_FAIL, EXIT_USAGE, EXIT_LOSSY = 0, 1, 2, 3


def _err(msg: str) -> None:
    print(f"swarm: {msg}", file=sys.stderr)


def _console(stderr: bool = True):
    from rich.console import Console

    return Console(stderr=stderr, highlight=False)


# ------------------------------------------------------------------------------------------------ run


def _load(args: argparse.Namespace):
    from swarm_runtime.scenario import load_scenario

    return with_overrides(
        load_scenario(args.scenario),
        duration=args.duration,
        mode=args.mode,
        cbf_enabled=False if getattr(args, "no_cbf", False) else None,
        seed=args.seed,
    )


def print_metrics(
    metrics, as_json: bool, extra: dict[str, Any] | None = None, skip: tuple[str, ...] = ()
) -> None:
    """The run summary: one JSON object, or a table (without the rows labelled in ``skip``)."""
    from swarm_runtime.bag.metrics import summary_rows

    if as_json:
        out = metrics.to_dict()
        out.update(extra or {})
        print(json.dumps(out, sort_keys=True))
        return
    from rich.table import Table

    table = Table(show_header=False, box=None, pad_edge=False)
    table.add_column(style="bold")
    table.add_column()
    for label, value in summary_rows(metrics):
        if label not in skip:
            table.add_row(label, value)
    for label, value in (extra or {}).items():
        table.add_row(label, str(value))
    _console(stderr=False).print(table)


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def _stopped_and_metrics(outcome: Any, out: Path, what_stopped: str) -> Any:
    """Say why a run or flight stopped (with the failed child's last stderr lines), then the recording's
    metrics; ``None`` (after saying why) if there is no recording or it cannot be read."""
    from swarm_runtime.bag.metrics import compute
    from swarm_runtime.bag.recording import Recording

    if not outcome.ok:
        what = f"{outcome.failed_child} failed: " if outcome.failed_child else ""
        _err(f"{what_stopped} stopped: {what}{outcome.reason}")
        if outcome.failed_tail:
            print(
                f"--- last lines of {outcome.failed_child}'s stderr ---\n{outcome.failed_tail}",
                file=sys.stderr,
            )
    if not out.exists():
        _err(f"no recording was written at {out}")
        return None
    try:
        return compute(Recording.open(out))
    except (SwarmError, ValueError) as exc:
        _err(f"cannot read the recording {out}: {exc}")
        return None


def cmd_run(args: argparse.Namespace) -> int:
    from swarm_runtime.orchestrator import run_scenario

    try:
        scenario = _load(args)
    except ScenarioError as exc:
        _err(f"bad scenario: {exc}")
        return EXIT_USAGE
    out = (
        Path(args.out)
        if args.out
        else Path("recordings") / f"{scenario.name}-{time.strftime('%Y%m%d-%H%M%S')}.mcap"
    )
    # SIGTERM behaves as Ctrl-C: stop the children in order and keep the recording.
    signal.signal(signal.SIGTERM, lambda *_: (_ for _ in ()).throw(KeyboardInterrupt()))

    progress = None
    bar = None
    if sys.stderr.isatty() and not args.json:
        from swarm_runtime.progress import ProgressBar

        bar = ProgressBar(scenario.name, scenario.ticks, fields=("sim", "rate"), console=_console())

        def progress(event: dict) -> None:
            if event.get("event") == "tick" and event.get("wall", 0) > 0:
                tick, t, wall = event["tick"] + 1, event["t"], event["wall"]
                bar.update(
                    tick,
                    sim=f"{t:6.1f}/{scenario.duration:.0f} s sim",
                    rate=f"{tick / wall:7.0f} ticks/s  {t / wall:5.1f}x real time",
                )
    else:
        print(
            f"swarm run: {scenario.name}, {len(scenario.drones)} drones, {scenario.mode}, "
            f"{scenario.ticks} ticks -> {out}",
            file=sys.stderr,
        )
    try:
        view = (args.view_port if args.view_port is not None else 8765) if args.view else None
        outcome = run_scenario(
            scenario,
            out,
            progress,
            recorder=args.recorder,
            drones_per_process=args.drones_per_process,
            view_port=view,
        )
    finally:
        if bar is not None:
            bar.close()
    metrics = _stopped_and_metrics(outcome, out, "run")
    if metrics is None:
        return EXIT_FAIL
    print_metrics(metrics, args.json, {"recording": str(out), "completed": outcome.ok})
    if outcome.reason == "interrupted":
        return 130
    return EXIT_OK if outcome.ok else EXIT_FAIL


# ------------------------------------------------------------------------------------------ hardware


def cmd_fly(args: argparse.Namespace) -> int:
    from swarm_runtime.fly import fly
    from swarm_runtime.hardware.config import load_hardware
    from swarm_runtime.scenario import load_scenario

    try:
        scenario = with_overrides(load_scenario(args.scenario), duration=args.duration, mode="realtime")
        load_hardware(args.hardware).check_against(scenario)
    except ScenarioError as exc:
        _err(f"bad scenario or hardware file: {exc}")
        return EXIT_USAGE
    out = (
        Path(args.out)
        if args.out
        else Path("recordings") / f"{scenario.name}-fly-{time.strftime('%Y%m%d-%H%M%S')}.mcap"
    )

    def progress(event: dict) -> None:
        if event.get("event") == "supervisor":
            who = f" drones {event.get('drones')}" if event.get("drones") else ""
            print(
                f"supervisor [{event.get('phase')}] {event.get('kind')}{who}: {event.get('reason')}",
                file=sys.stderr,
            )

    outcome = fly(scenario, args.hardware, out, dry_run=args.dry_run, progress=progress)
    metrics = _stopped_and_metrics(outcome, out, "flight")
    if metrics is None:
        return EXIT_FAIL
    extra = {"recording": str(out), "completed": outcome.ok, "dry_run": args.dry_run}
    extra.update(
        {"final_phase": outcome.world_done.get("phase"), "drone_states": outcome.world_done.get("states")}
    )
    if outcome.agents_lost:
        extra["agents_lost"] = outcome.agents_lost
    print_metrics(metrics, args.json, extra)
    if outcome.interrupts:
        return 130
    if outcome.ok and "run" not in (outcome.world_done.get("phases") or []):
        _err("the flight never started its run: see the supervisor's lines above")
        return EXIT_FAIL
    return EXIT_OK if outcome.ok else EXIT_FAIL


def cmd_hardware(args: argparse.Namespace) -> int:
    from swarm_runtime.hardware.commands import hardware_check, hardware_fake
    from swarm_runtime.scenario import load_scenario

    try:
        if args.hardware_verb == "check":
            scenario = load_scenario(args.scenario) if args.scenario else None
            return hardware_check(args.hw, scenario, timeout=args.timeout)
        return hardware_fake(load_scenario(args.scenario), args.hardware, args.only)
    except ScenarioError as exc:
        _err(f"bad scenario or hardware file: {exc}")
        return EXIT_USAGE


def cmd_ctl(args: argparse.Namespace) -> int:
    from swarm_runtime.fly import send_ctl

    cmd = args.verb
    try:
        ack = send_ctl(
            cmd, connect=args.connect, credentials_file=args.credentials, run=args.run, timeout=args.timeout
        )
    except (SwarmError, ValueError) as exc:
        _err(f"{cmd}: {exc}")
        return EXIT_FAIL
    if ack is None:
        _err(f"{cmd} sent, but the world did not acknowledge it within {args.timeout:g} s")
        return EXIT_FAIL
    print(f"swarm {cmd}: the world's supervisor acknowledged at t = {ack.t:.2f} s (phase {ack.phase})")
    return EXIT_OK


# ------------------------------------------------------------------------------------------- the parts


def cmd_world(args: argparse.Namespace, rest: list[str]) -> int:
    from world_server.main import main as world_main

    return world_main(rest)


def cmd_agent(args: argparse.Namespace, rest: list[str]) -> int:
    from drone_agent.agent import main as agent_main

    return agent_main(rest)


def cmd_record(args: argparse.Namespace, rest: list[str]) -> int:
    from swarm_runtime.bag.recorder import main as recorder_main

    return recorder_main(rest)


def cmd_view(args: argparse.Namespace, rest: list[str]) -> int:
    from swarm_runtime.bag.viewer import main as viewer_main

    return viewer_main(rest)


def cmd_list(args: argparse.Namespace) -> int:
    from rich.table import Table

    from swarm_runtime.scenario import builtin_summary

    rows = builtin_summary()
    if args.json:
        print(json.dumps([{"name": n, "drones": k, "task": t, "description": d} for n, k, t, d in rows]))
        return EXIT_OK
    table = Table("scenario", "drones", "task", "description", box=None)
    for name, n, task, desc in rows:
        table.add_row(name, str(n), task, desc)
    _console(stderr=False).print(table)
    return EXIT_OK


def cmd_credentials(args: argparse.Namespace) -> int:
    from swarm_runtime.scenario import load_scenario
    from swarm_runtime.wire import credentials, keys

    try:
        scenario = load_scenario(args.scenario)
        run = keys.check_run_id(args.run)
    except (ScenarioError, ValueError) as exc:
        _err(str(exc))
        return EXIT_USAGE
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    creds = credentials.RunCredentials.generate(run, scenario.drone_ids)
    creds.to_file(out / "run.json")
    for i in scenario.drone_ids:
        credentials.write_private(out / f"drone-{i}.json", json.dumps(creds.for_drone(i), indent=2) + "\n")
    credentials.write_private(
        out / "recorder.json", json.dumps({"run": run, **creds.recorder.to_dict()}, indent=2) + "\n"
    )
    if creds.viewer is not None:  # swarm view: read-only
        credentials.write_private(
            out / "viewer.json", json.dumps({"run": run, **creds.viewer.to_dict()}, indent=2) + "\n"
        )
    if creds.operator is not None:  # swarm stop / estop of a hardware flight: world/ctl only
        credentials.write_private(
            out / "operator.json", json.dumps({"run": run, **creds.operator.to_dict()}, indent=2) + "\n"
        )
    print(
        f"wrote {out}/run.json (world: --credentials), recorder.json, viewer.json, operator.json and drone-<id>.json for drones "
        f"{list(scenario.drone_ids)} (each host gets only its own file; all mode 0600)"
    )
    return EXIT_OK


# ------------------------------------------------------------------------------------------ recordings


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
    from swarm_runtime.bag.metrics import compute
    from swarm_runtime.bag.recording import Recording

    try:
        rec = Recording.open(args.file)
        metrics = compute(rec)
    except (RecordingError, ValueError, ScenarioError) as exc:
        _err(str(exc) if str(args.file) in str(exc) else f"{args.file}: {exc}")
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

    con = _console(stderr=False)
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
    from swarm_runtime.bag.recording import recover

    src = Path(args.file)
    dst = Path(args.out) if args.out else src.with_name(src.stem + "-recovered.mcap")
    try:
        report = recover(src, dst)
    except RecordingError as exc:
        _err(str(exc) if str(src) in str(exc) else f"{src}: {exc}")
        return EXIT_USAGE
    except Exception as exc:  # a file we could not rebuild at all
        _err(f"{src}: recovery failed: {exc}")
        return EXIT_FAIL
    state = "LOSSY: the tail after the last complete chunk is gone" if report.lossy else "nothing lost"
    print(
        f"{dst}: kept {report.messages_kept} messages in {report.chunks_kept} chunks, "
        f"{report.metadata_kept} metadata, {report.attachments_kept} attachments; "
        f"{'truncated source, ' if report.truncated else ''}{state}"
        + (f" ({report.lost_bytes} bytes dropped)" if report.lost_bytes else "")
    )
    return EXIT_LOSSY if report.lossy else EXIT_OK


# ------------------------------------------------------------------------------------------------ main


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="swarm", description="FOV-CBF drone swarm runtime over Zenoh, recorded to MCAP."
    )
    p.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = p.add_subparsers(dest="verb", required=True, metavar="VERB")

    r = sub.add_parser("run", help="run a scenario: world, recorder and one agent per drone")
    r.add_argument("scenario", help="built-in scenario name (see `swarm list`) or TOML file")
    r.add_argument("--out", help="recording file (default recordings/<name>-<time>.mcap)")
    r.add_argument("--duration", type=float, help="override the duration, s")
    r.add_argument("--mode", choices=("lockstep", "realtime"), help="override the clock mode")
    r.add_argument("--no-cbf", action="store_true", help="run without the CBF (the paper's Fig. 9)")
    r.add_argument("--seed", type=int, help="override the seed")
    r.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    r.add_argument("--view", action="store_true", help="also serve the run live to Foxglove (swarm view)")
    r.add_argument(
        "--view-port", type=int, default=None, metavar="P", help="the viewer's WebSocket port (default 8765)"
    )
    r.add_argument(
        "--recorder",
        choices=("world", "process"),
        default="world",
        help="who writes the recording: the world itself (default) or a separate `swarm record` process",
    )
    r.add_argument(
        "--drones-per-process",
        type=_positive_int,
        default=1,
        metavar="K",
        help="host K drones' agents per process, each with its own session (default 1)",
    )
    r.set_defaults(func=cmd_run)

    for name, helptext, func in (
        ("world", "run the world server (router) by hand; see `swarm world -h`", cmd_world),
        ("agent", "run one drone agent by hand; see `swarm agent -h`", cmd_agent),
        ("record", "record a run to MCAP by hand; see `swarm record -h`", cmd_record),
        ("view", "serve a run live to Foxglove (WebSocket, read-only); see `swarm view -h`", cmd_view),
    ):
        q = sub.add_parser(name, help=helptext, add_help=False)
        q.set_defaults(func=func, passthrough=True)

    fl = sub.add_parser("fly", help="fly real drones (realtime): world in hardware mode, recording, agents")
    fl.add_argument("scenario", help="built-in scenario name or TOML file")
    fl.add_argument(
        "--hardware", required=True, metavar="HW", help="hardware file, or a built-in (fake-mavlink)"
    )
    fl.add_argument(
        "--dry-run", action="store_true", help="real poses in, the agents' commands recorded, nothing sent"
    )
    fl.add_argument(
        "--duration", type=float, help="how long the run phase lasts, s (takeoff and landing on top)"
    )
    fl.add_argument("--out", help="recording file (default recordings/<name>-fly-<time>.mcap)")
    fl.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    fl.set_defaults(func=cmd_fly)

    hwp = sub.add_parser("hardware", help="check a hardware file's vehicles, or run fake ones")
    hw_sub = hwp.add_subparsers(dest="hardware_verb", required=True, metavar="VERB")
    chk = hw_sub.add_parser(
        "check", help="connect, list the bodies / vehicles seen, each drone's pose and age"
    )
    chk.add_argument("hw", metavar="HW", help="hardware file, or a built-in")
    chk.add_argument("--scenario", help="also check the poses against this scenario's room and drones")
    chk.add_argument("--timeout", type=float, default=5.0, help="how long to listen, s")
    chk.set_defaults(func=cmd_hardware)
    fk = hw_sub.add_parser("fake", help="one fake MAVLink vehicle per drone on loopback, until Ctrl-C")
    fk.add_argument("scenario", help="built-in scenario name or TOML file")
    fk.add_argument(
        "--hardware", required=True, metavar="HW", help="hardware file, or a built-in (fake-mavlink)"
    )
    fk.add_argument("--only", type=int, nargs="+", metavar="ID", help="only these drones' vehicles")
    fk.set_defaults(func=cmd_hardware)

    for verb, helptext in (
        ("stop", "land every drone of a flight"),
        ("estop", "stop every motor of a flight now"),
    ):
        ctl = sub.add_parser(verb, help=helptext)
        ctl.add_argument("--credentials", metavar="FILE", help="the operator file `swarm fly` wrote")
        ctl.add_argument("--connect", metavar="E", help="the world's endpoint (default: the file's)")
        ctl.add_argument("--run", help="the run id (default: the file's, or the one run served)")
        ctl.add_argument("--timeout", type=float, default=5.0, help="bound on the acknowledgement wait, s")
        ctl.set_defaults(func=cmd_ctl)

    c = sub.add_parser("credentials", help="write per-run credentials for a run spread over hosts")
    c.add_argument("scenario")
    c.add_argument("--run", required=True, help="the run id the world will serve")
    c.add_argument(
        "--out", required=True, help="directory for run.json, recorder.json, viewer.json, drone-<id>.json"
    )
    c.set_defaults(func=cmd_credentials)

    ls = sub.add_parser("list", help="list the built-in scenarios")
    ls.add_argument("--json", action="store_true")
    ls.set_defaults(func=cmd_list)

    i = sub.add_parser("info", help="what a recording holds, and its metrics")
    i.add_argument("file")
    i.add_argument("--json", action="store_true")
    i.set_defaults(func=cmd_info)

    rp = sub.add_parser("replay", help="publish a recording back onto Zenoh, timed as recorded")
    from swarm_runtime.bag.replay import add_arguments as add_replay_arguments

    add_replay_arguments(rp)
    rp.set_defaults(func=lambda a: _lazy("bag.replay", "cmd_replay", a))

    v = sub.add_parser("verify", help="re-run the controllers on the recorded detections, compare")
    v.add_argument("file")
    v.add_argument("--tolerance", type=float, default=1e-6, help="max |du| allowed")
    v.add_argument("--json", action="store_true")
    v.set_defaults(func=lambda a: _lazy("bag.verify", "cmd_verify", a))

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

    sw = sub.add_parser("sweep", help="many randomized lockstep runs, one table (results.csv) and plots")
    from swarm_runtime.sweep.cli import add_arguments as add_sweep_arguments

    add_sweep_arguments(sw)
    sw.set_defaults(func=lambda a: _lazy("sweep.cli", "cmd_sweep", a))

    ex = sub.add_parser("export", help="export a recording for Foxglove")
    ex.add_argument("file")
    ex.add_argument("--foxglove", required=True, metavar="OUT", help="the Foxglove-viewable MCAP to write")
    ex.add_argument("--layout", metavar="FILE", help="also write the Foxglove layout (JSON) for it")
    ex.set_defaults(func=lambda a: _lazy("bag.export", "cmd_export", a))

    rc = sub.add_parser("recover", help="rebuild an indexed, finished MCAP from a truncated one")
    rc.add_argument("file")
    rc.add_argument("-o", "--out", help="output file (default: <file>-recovered.mcap)")
    rc.set_defaults(func=cmd_recover)
    return p


def _cmd_plot(args: argparse.Namespace) -> int:
    # A sweep's output directory gets the sweep's figures; a recording, the run's.
    from swarm_runtime.sweep.plots import is_sweep_dir

    if args.files and is_sweep_dir(Path(args.files[0])):
        return _lazy("sweep.plots", "cmd_plot_sweep", args)
    return _lazy("bag.plots", "cmd_plot", args)


def _lazy(module: str, func: str, args: argparse.Namespace) -> int:
    import importlib

    return getattr(importlib.import_module(f"swarm_runtime.{module}"), func)(args)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    # world/agent/record/view forward their arguments to the process's own parser.
    if argv and argv[0] in ("world", "agent", "record", "view"):
        args = argparse.Namespace(verb=argv[0])
        verbs = {"world": cmd_world, "agent": cmd_agent, "record": cmd_record, "view": cmd_view}
        return verbs[argv[0]](args, argv[1:])
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.WARNING, stream=sys.stderr)
    try:
        return args.func(args)
    except KeyboardInterrupt:
        return 130
    except SwarmError as exc:
        _err(str(exc))
        return EXIT_FAIL


if __name__ == "__main__":
    sys.exit(main())
