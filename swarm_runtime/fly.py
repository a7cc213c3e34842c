"""``swarm fly`` and ``swarm stop`` / ``swarm estop``: a hardware flight run end to end, and the operator's
requests to it.

:func:`fly` starts what ``swarm run --mode realtime`` starts (the world, recording, and one agent per
drone, through the :class:`~swarm_runtime.orchestrator.Orchestrator`), the world in hardware mode
(``--hardware HW [--dry-run]``). It writes the operator's credentials (0600) beside the recording and says
how to stop the flight. Ctrl-C is forwarded to the world: the first lands everyone, the second stops the
motors; a third leaves the world to die (the vehicles' own failsafes take over). An agent that dies is no
reason to stop: the world's supervisor lands its drone and holds the others.

:func:`send_ctl` is ``swarm stop`` / ``swarm estop``: it puts ``{"cmd": ...}`` on ``swarm/<run>/world/ctl``
with the operator's credentials and waits for the world's supervisor to take it (its ``request`` event on
``world/events``) and then for the vehicles' own answers: the supervisor's ``ack`` event names the drones
whose vehicle acknowledged the land / force-disarm (MAVLink ``COMMAND_ACK``), ``nack`` the others and why.
Success is only for the vehicles that answered: :func:`run_ctl` (what the command line runs) names the ones
that did not and returns 1 if any did not.

At the end of a flight :func:`fly` says what actually left for each vehicle: ``setpoints sent`` per drone,
failed sends, and the ``largest setpoint gap`` (the autopilot's offboard-loss timer, PX4's
``COM_OF_LOSS_T`` = 1 s, counts such a gap).
"""

from __future__ import annotations

import json
import queue
import signal
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from swarm_runtime.errors import TransportError
from swarm_runtime.orchestrator import Orchestrator, RunError
from swarm_runtime.scenario import Scenario, with_overrides
from swarm_runtime.wire import credentials, keys, messages

__all__ = ["CtlResult", "FlyOutcome", "fly", "operator_file", "request_ctl", "run_ctl", "send_ctl"]

#: How long ``swarm stop`` waits for the world to take a request, s.
ACK_TIMEOUT = 5.0
#: How long it then waits for the vehicles' answers, s (the supervisor settles a request within 3 s).
VEHICLE_ACK_TIMEOUT = 6.0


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
        for line in sends_summary(done.get("vehicles") or {}):
            say(f"swarm fly: {line}")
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


def sends_summary(vehicles: dict) -> list[str]:
    """The summary lines of what left for each vehicle (the world's ``done`` status ``vehicles`` field:
    drone -> ``{"sent", "failed", "max_gap", "failures"}``); [] when the sink counts nothing."""
    if not vehicles:
        return []
    rows = sorted(vehicles.items(), key=lambda kv: int(kv[0]))
    sent = ", ".join(f"drone {d} {v.get('sent', 0)}" for d, v in rows)
    worst_d, worst = max(rows, key=lambda kv: kv[1].get("max_gap", 0.0))
    lines = [
        f"setpoints sent: {sent}",
        f"largest setpoint gap: {worst.get('max_gap', 0.0):.3f} s (drone {worst_d})",
    ]
    failed = [(d, v) for d, v in rows if v.get("failed")]
    if failed:
        said = "; ".join(f"drone {d} {v['failed']} ({v.get('failures')})" for d, v in failed)
        lines.append(f"failed sends: {said}")
    return lines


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


@dataclass
class CtlResult:
    """What came of an operator request.

    Attributes
    ----------
    request : WorldEvent or None
        The supervisor's ``request`` event (None: the world never took it).
    acked : tuple of int
        The drones whose vehicle acknowledged it.
    not_acked : dict of int to str
        The drones whose vehicle did not, and why.
    settled : bool
        The supervisor reported the vehicles' answers (its ``ack`` event came).
    """

    request: messages.WorldEvent | None = None
    acked: tuple[int, ...] = ()
    not_acked: dict[int, str] = field(default_factory=dict)
    settled: bool = False

    @property
    def ok(self) -> bool:
        """Every vehicle acknowledged it."""
        return self.request is not None and self.settled and not self.not_acked


def _nack_reasons(ev: messages.WorldEvent) -> dict[int, str]:
    """Per drone, why (the ``nack`` reason: ``"<cmd>: not acknowledged: drone 2: ...; drone 1: ..."``)."""
    body = ev.reason.split(": not acknowledged: ", 1)[-1]
    why: dict[int, str] = {}
    for part in body.split("; "):
        head, _, text = part.partition(": ")
        if head.startswith("drone ") and head[6:].isdigit():
            why[int(head[6:])] = text
    return {i: why.get(i, "no answer") for i in ev.drones}


def request_ctl(
    cmd: str,
    *,
    connect: str | None = None,
    credentials_file: str | None = None,
    run: str | None = None,
    timeout: float = ACK_TIMEOUT,
    vehicle_timeout: float = VEHICLE_ACK_TIMEOUT,
) -> CtlResult:
    """Put ``{"cmd": cmd}`` on the run's ``world/ctl``; wait for the supervisor to take it, then for the
    vehicles' answers.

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
        Bound on connecting and on the wait for the supervisor to take the request, s.
    vehicle_timeout : float
        Bound on the wait for the vehicles' answers after that, s.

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
    result = CtlResult()
    try:
        if run is None:
            run = discovery.discover_run(session, timeout=timeout)
        events: queue.Queue = queue.Queue()

        def on_event(sample: zenoh.Sample) -> None:
            try:
                ev = messages.decode_world_event(sample.payload.to_bytes())
            except Exception:  # noqa: BLE001 - a malformed sample is not our acknowledgement
                return
            ours = ev.reason.endswith(f": {cmd}") if ev.kind == "request" else ev.reason.startswith(f"{cmd}:")
            if ev.kind in ("request", "ack", "nack") and ours:
                events.put(ev)

        with session.declare_subscriber(keys.world_events(keys.check_run_id(run)), on_event):
            time.sleep(0.2)  # let the router learn of the subscriber before the request goes out
            session.put(keys.world_ctl(run), payload)
            deadline = time.monotonic() + timeout
            while True:
                left = deadline - time.monotonic()
                if left <= 0:
                    return result
                try:
                    ev = events.get(timeout=left)
                except queue.Empty:
                    return result
                if ev.kind == "request" and result.request is None:
                    result.request = ev
                    deadline = time.monotonic() + vehicle_timeout
                elif ev.kind == "nack":
                    result.not_acked.update(_nack_reasons(ev))
                elif ev.kind == "ack" and result.request is not None:
                    result.acked, result.settled = tuple(ev.drones), True
                    return result
    finally:
        session.close()


def send_ctl(
    cmd: str,
    *,
    connect: str | None = None,
    credentials_file: str | None = None,
    run: str | None = None,
    timeout: float = ACK_TIMEOUT,
    say: Callable[[str], None] = lambda line: print(line, file=sys.stderr),
) -> messages.WorldEvent | None:
    """:func:`request_ctl`, answered as before: the supervisor's ``request`` event when every vehicle
    acknowledged, else None after saying (``say``) which drones did not and why."""
    result = request_ctl(cmd, connect=connect, credentials_file=credentials_file, run=run, timeout=timeout)
    for line in _ctl_lines(cmd, result, timeout)[1]:
        say(line)
    return result.request if result.ok else None


def _ctl_lines(cmd: str, result: CtlResult, timeout: float) -> tuple[list[str], list[str]]:
    """What to tell the operator: (lines for stdout, lines for stderr)."""
    if result.request is None:
        return [], [f"swarm {cmd}: sent, but the world did not take it within {timeout:g} s"]
    ack = result.request
    out = [f"swarm {cmd}: the world's supervisor took it at t = {ack.t:.2f} s (phase {ack.phase})"]
    err = []
    if result.acked:
        out.append(f"swarm {cmd}: acknowledged by the vehicles of drones {list(result.acked)}")
    for i, why in sorted(result.not_acked.items()):
        err.append(f"swarm {cmd}: drone {i} did NOT acknowledge: {why}")
    if not result.settled:
        err.append(f"swarm {cmd}: no word on the vehicles' answers within {VEHICLE_ACK_TIMEOUT:g} s")
    return out, err


def run_ctl(
    cmd: str,
    *,
    connect: str | None = None,
    credentials_file: str | None = None,
    run: str | None = None,
    timeout: float = ACK_TIMEOUT,
    out=None,
    err=None,
) -> int:
    """``swarm stop`` / ``swarm estop`` whole: send, wait, say; 0 only if every vehicle acknowledged,
    1 otherwise (naming the ones that did not). Transport errors propagate (the CLI says them)."""
    out = out or sys.stdout
    err = err or sys.stderr
    result = request_ctl(cmd, connect=connect, credentials_file=credentials_file, run=run, timeout=timeout)
    said_out, said_err = _ctl_lines(cmd, result, timeout)
    for line in said_out:
        print(line, file=out)
    for line in said_err:
        print(line, file=err)
    return 0 if result.ok else 1


def _read_operator(path: str) -> dict:
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise TransportError(f"operator credentials {path}: {exc}") from None
    if not isinstance(data, dict):
        raise TransportError(f"operator credentials {path}: not a JSON object")
    return data
