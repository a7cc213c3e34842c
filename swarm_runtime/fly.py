"""``swarm fly`` and ``swarm stop`` / ``swarm estop``: a hardware flight run end to end, and the operator's
requests to it.

:func:`fly` starts what ``swarm run --mode realtime`` starts (the world, recording, and one agent per
drone, through the :class:`~swarm_runtime.orchestrator.Orchestrator`), the world in hardware mode
(``--hardware HW [--dry-run]``). It writes the operator's credentials (0600) beside the recording and says
how to stop the flight. Ctrl-C is forwarded to the world: the first lands everyone, the second stops the
motors; a third leaves the world to die (the vehicles' own failsafes take over). An agent that dies is no
reason to stop: the world's supervisor lands its drone and holds the others.

:func:`send_ctl` is ``swarm stop`` / ``swarm estop``: it puts ``{"cmd": ...}`` on ``swarm/<run>/world/ctl``
with the operator's credentials and waits for the world's supervisor to acknowledge it on
``world/events``.
"""

from __future__ import annotations

import json
import queue
import signal
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from swarm_runtime.errors import TransportError
from swarm_runtime.orchestrator import Orchestrator, RunError
from swarm_runtime.scenario import Scenario, with_overrides
from swarm_runtime.wire import credentials, keys, messages

__all__ = ["FlyOutcome", "fly", "operator_file", "send_ctl"]

#: How long ``swarm stop`` waits for the world to acknowledge a request, s.
ACK_TIMEOUT = 5.0


@dataclass
class FlyOutcome:
    """How a flight ended: ``ok`` when the world finished it itself (everyone down)."""

    ok: bool
    out: Path
    reason: str
    wall_time: float
    operator_file: Path | None = None
    failed_child: str | None = None
    failed_tail: str = ""
    world_done: dict = field(default_factory=dict)
    agents_lost: list[str] = field(default_factory=list)
    interrupts: int = 0


def operator_file(out: Path) -> Path:
    """Where :func:`fly` writes the operator's credentials: ``<recording>.operator.json``."""
    return Path(out).with_suffix(".operator.json")


def _write_operator(path: Path, run: str, creds: credentials.Credentials, endpoint: str) -> Path:
    data = {"run": run, "connect": endpoint, **creds.to_dict()}
    return credentials.write_private(path, json.dumps(data, indent=2) + "\n")


def fly(
    scenario: Scenario,
    hardware: str,
    out: Path,
    *,
    dry_run: bool = False,
    progress: Callable[[dict], None] | None = None,
    start_timeout: float = 60.0,
    say: Callable[[str], None] = lambda line: print(line, file=sys.stderr),
) -> FlyOutcome:
    """Fly ``scenario`` on the hardware file ``hardware``; always leaves every child stopped.

    Parameters
    ----------
    scenario : Scenario
        The resolved scenario; it is flown in realtime whatever its mode.
    hardware : str
        A hardware file or a built-in's name (``fake-mavlink``), checked by the caller.
    out : Path
        The recording.
    dry_run : bool
        Real poses in, the agents' commands recorded, nothing sent to any vehicle.
    progress : callable, optional
        Called with each world status event (``tick``, ``supervisor``, ``done``...).
    say : callable
        Where the lines for the operator go (stderr).
    """
    scenario = with_overrides(scenario, mode="realtime")
    hw_arg = str(Path(hardware).resolve()) if Path(hardware).is_file() else hardware
    world_args = ("--hardware", hw_arg, *(("--dry-run",) if dry_run else ()))
    orch = Orchestrator(scenario, Path(out), progress, start_timeout, world_args=world_args)
    t0 = time.monotonic()
    outcome = FlyOutcome(False, orch.out, "not started", 0.0)
    try:
        orch.start()
        assert orch.files.creds.operator is not None
        outcome.operator_file = _write_operator(
            operator_file(orch.out), orch.run, orch.files.creds.operator, orch.files.endpoint
        )
        say(f"swarm fly: run {orch.run}{' (DRY RUN: nothing is sent)' if dry_run else ''}")
        say(f"swarm fly: to land everyone: swarm stop --credentials {outcome.operator_file}")
        say(f"swarm fly: motors off now:   swarm estop --credentials {outcome.operator_file}")
        say("swarm fly: Ctrl-C lands everyone, a second Ctrl-C stops the motors")
        done = _follow(orch, outcome, say)
        outcome.ok, outcome.reason, outcome.world_done = True, str(done.get("reason", "flight over")), done
    except RunError as exc:
        child = exc.args[1] if len(exc.args) > 1 else None
        outcome.reason = str(exc.args[0])
        if child is not None:
            outcome.failed_child, outcome.failed_tail = child.name, child.tail()
        elif orch.children:
            outcome.failed_child, outcome.failed_tail = "world", orch.children.all[0].tail()
    except KeyboardInterrupt:
        outcome.reason = "interrupted"
    finally:
        orch.stop()
        orch.cleanup()
        outcome.wall_time = time.monotonic() - t0
    return outcome


def _follow(orch: Orchestrator, outcome: FlyOutcome, say: Callable[[str], None]) -> dict:
    """The world's status events until ``done``; Ctrl-C forwarded to the world (land, then estop)."""
    assert orch.world_status is not None
    world = next(c for c in orch.children if c.name == "world")
    events = orch.world_status.events
    while True:
        try:
            try:
                event = events.get(timeout=0.1)
            except queue.Empty:
                _check(orch, outcome, say)
                continue
            done = orch.on_world_event(event)
            if done is not None:
                return done
            if event.get("event") == "eof":
                raise RunError("the world ended without reporting the flight's end", world)
        except KeyboardInterrupt:
            outcome.interrupts += 1
            if outcome.interrupts > 2 or not world.alive():
                raise
            world.signal(signal.SIGINT)
            say(
                "swarm fly: Ctrl-C: landing everyone (Ctrl-C again: motors off)"
                if outcome.interrupts == 1
                else "swarm fly: Ctrl-C again: EMERGENCY STOP, motors off"
            )


def _check(orch: Orchestrator, outcome: FlyOutcome, say: Callable[[str], None]) -> None:
    """A dead world ends the flight; a dead agent does not (the supervisor lands its drone)."""
    for child in orch.children:
        if child.expected_exit or child.alive():
            continue
        child.expected_exit = True
        if child.name == "world":
            raise RunError(f"world (pid {child.proc.pid}) exited with code {child.proc.poll()}", child)
        outcome.agents_lost.append(child.name)
        say(f"swarm fly: {child.name} exited (code {child.proc.poll()}): the supervisor lands its drone")


def send_ctl(
    cmd: str,
    *,
    connect: str | None = None,
    credentials_file: str | None = None,
    run: str | None = None,
    timeout: float = ACK_TIMEOUT,
) -> messages.WorldEvent | None:
    """Put ``{"cmd": cmd}`` on the run's ``world/ctl`` and wait for the supervisor's acknowledgement.

    Parameters
    ----------
    cmd : str
        ``"stop"`` (land everyone) or ``"estop"`` (motors off).
    connect : str, optional
        The world's endpoint; default: the one in the credentials file.
    credentials_file : str, optional
        The operator's file that ``swarm fly`` wrote (run, endpoint, user, password); without one the
        router must be open and the run is found by asking it.
    run : str, optional
        The run id (default: the file's, or the one run served at ``connect``).
    timeout : float
        Bound on connecting and on the wait for the acknowledgement, s.

    Returns
    -------
    WorldEvent or None
        The world's ``request`` event, or None if none came within ``timeout`` (the request may still
        have arrived: the world acknowledges only once it ticks).

    Raises
    ------
    TransportError
        No world at the endpoint, credentials refused, or nothing to connect to.
    ValueError
        An unknown ``cmd``.
    """
    import zenoh

    from swarm_runtime.wire import discovery

    payload = messages.encode_ctl(cmd)
    creds = None
    if credentials_file is not None:
        data = _read_operator(credentials_file)
        creds = credentials.Credentials.from_dict(data)
        connect = connect or data.get("connect")
        run = run or data.get("run")
    if not connect:
        raise TransportError("no endpoint: pass --connect (or the --credentials file `swarm fly` wrote)")
    session = discovery.connect(connect, creds, what=f"swarm {cmd}", timeout=timeout)
    try:
        if run is None:
            run = discovery.discover_run(session, timeout=timeout)
        acks: queue.Queue = queue.Queue()

        def on_event(sample: zenoh.Sample) -> None:
            try:
                ev = messages.decode_world_event(sample.payload.to_bytes())
            except Exception:  # noqa: BLE001 - a malformed sample is not our acknowledgement
                return
            if ev.kind == "request" and ev.reason.endswith(f": {cmd}"):
                acks.put(ev)

        ready = threading.Event()
        with session.declare_subscriber(keys.world_events(keys.check_run_id(run)), on_event):
            ready.set()
            time.sleep(0.2)  # let the router learn of the subscriber before the request goes out
            session.put(keys.world_ctl(run), payload)
            try:
                return acks.get(timeout=timeout)
            except queue.Empty:
                return None
    finally:
        session.close()


def _read_operator(path: str) -> dict:
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise TransportError(f"operator credentials {path}: {exc}") from None
    if not isinstance(data, dict):
        raise TransportError(f"operator credentials {path}: not a JSON object")
    return data
