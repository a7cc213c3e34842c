"""``swarm verify``: re-run every drone's controller offline on its recorded detections and compare.

Each drone gets a fresh :class:`~swarm_runtime.control.controller.DroneController` built from the scenario stored
in the recording (the same object the agent ran, so the QP warm starts evolve identically). Its
detections are fed in the order the agent received them (the recorder's log-time order, which is tick
order for a normal run), and every command it returns is compared with the command recorded for the
same tick: ``|du| = max_k |u_k - u_rec_k|``, likewise for ``u_des``. A tick *differs* when either exceeds
the tolerance.

Recorded detections without a recorded command (an agent that died, a recording cut short) and recorded
commands without detections are reported but are not differences: nothing can be compared for them.

:func:`verify_recording` is the pure function (no printing); :func:`cmd_verify` is the CLI verb.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections import deque
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

from swarm_runtime.bag.recording import Recording
from swarm_runtime.errors import DecodeError, RecordingError, ScenarioError
from swarm_runtime.progress import ProgressBar
from swarm_runtime.scenario import Scenario, scenario_as_recorded
from swarm_runtime.wire import keys, messages

__all__ = ["DroneReport", "Mismatch", "VerifyReport", "cmd_verify", "scenario_of", "verify_recording"]

EXIT_OK, EXIT_FAIL, EXIT_USAGE = 0, 1, 2

#: Keep at most this many differing ticks per drone in a report (the count is always exact).
MAX_MISMATCHES_KEPT = 20


@dataclass(frozen=True)
class Mismatch:
    """One tick where the re-run command differs from the recorded one."""

    tick: int
    drone: int
    du: float
    du_des: float
    u_recorded: tuple[float, float, float]
    u_rerun: tuple[float, float, float]


@dataclass
class DroneReport:
    """Verification of one drone.

    Attributes
    ----------
    drone : int
        Drone id.
    detections : int
        Recorded detections messages (decodable ones) fed to the controller.
    compared : int
        Ticks for which a recorded command existed and was compared.
    max_du, max_du_des : float
        Largest ``max_k |u_k - u_rec_k|`` (resp. ``u_des``) over the compared ticks (0 if none).
    first_bad_tick : int or None
        First tick whose difference exceeds the tolerance.
    mismatches : int
        Ticks exceeding the tolerance.
    status_mismatches : int
        Compared ticks whose QP status differs (informational).
    missing_cmds : list of int
        Ticks with recorded detections but no recorded command.
    extra_cmds : list of int
        Ticks with a recorded command but no recorded detections.
    examples : list of Mismatch
        The first few differing ticks.
    """

    drone: int
    detections: int = 0
    compared: int = 0
    max_du: float = 0.0
    max_du_des: float = 0.0
    first_bad_tick: int | None = None
    mismatches: int = 0
    status_mismatches: int = 0
    missing_cmds: list[int] = field(default_factory=list)
    extra_cmds: list[int] = field(default_factory=list)
    examples: list[Mismatch] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        """No compared tick exceeds the tolerance."""
        return self.mismatches == 0


@dataclass
class VerifyReport:
    """What :func:`verify_recording` found.

    Attributes
    ----------
    tolerance : float
        The tolerance on ``|du|`` and ``|du_des|``.
    drones : dict[int, DroneReport]
        Per drone id, sorted.
    unknown_drones : list of int
        Drones with recorded detections that the scenario does not have (not verifiable: a failure).
    decode_errors : int
        Detections or cmd payloads that did not decode (skipped).
    truncated : bool
        The recording was cut (its readable part was verified).
    """

    tolerance: float
    drones: dict[int, DroneReport] = field(default_factory=dict)
    unknown_drones: list[int] = field(default_factory=list)
    decode_errors: int = 0
    truncated: bool = False

    @property
    def compared(self) -> int:
        """Ticks compared, all drones."""
        return sum(d.compared for d in self.drones.values())

    @property
    def missing_cmds(self) -> int:
        """Detections without a recorded command, all drones."""
        return sum(len(d.missing_cmds) for d in self.drones.values())

    @property
    def first_mismatch(self) -> Mismatch | None:
        """The earliest differing (tick, drone): lowest tick, then lowest drone id."""
        firsts = [d.examples[0] for d in self.drones.values() if d.examples]
        return min(firsts, key=lambda m: (m.tick, m.drone)) if firsts else None

    @property
    def ok(self) -> bool:
        """Every compared tick within tolerance, at least one compared, no unknown drone."""
        return self.compared > 0 and not self.unknown_drones and all(d.ok for d in self.drones.values())

    def failure_reason(self) -> str | None:
        """One line saying why :attr:`ok` is False (None when it is True)."""
        first = self.first_mismatch
        if first is not None:
            n = sum(d.mismatches for d in self.drones.values())
            return (
                f"drone {first.drone} differs first at tick {first.tick}: |du| = {first.du:.3g}, "
                f"|du_des| = {first.du_des:.3g} > tolerance {self.tolerance:g} "
                f"({n} differing tick(s) in all)"
            )
        if self.unknown_drones:
            return f"detections of drones {self.unknown_drones} that the recorded scenario does not have"
        if self.compared == 0:
            return "nothing to compare: no recorded detections with a recorded command"
        return None

    def to_dict(self) -> dict[str, Any]:
        """A JSON-able map."""
        first = self.first_mismatch
        return {
            "ok": self.ok,
            "tolerance": self.tolerance,
            "compared": self.compared,
            "missing_cmds": self.missing_cmds,
            "decode_errors": self.decode_errors,
            "truncated": self.truncated,
            "unknown_drones": list(self.unknown_drones),
            "first_mismatch": asdict(first) if first is not None else None,
            "reason": self.failure_reason(),
            "drones": [
                {
                    "drone": d.drone,
                    "detections": d.detections,
                    "compared": d.compared,
                    "max_du": d.max_du,
                    "max_du_des": d.max_du_des,
                    "first_bad_tick": d.first_bad_tick,
                    "mismatches": d.mismatches,
                    "status_mismatches": d.status_mismatches,
                    "missing_cmds": list(d.missing_cmds),
                    "extra_cmds": list(d.extra_cmds),
                    "ok": d.ok,
                }
                for d in self.drones.values()
            ],
        }


# ------------------------------------------------------------------------------------------------ library


def scenario_of(rec: Recording) -> Scenario:
    """The scenario a recording was made with: its ``scenario`` TOML, else its first config message.

    Raises
    ------
    RecordingError
        If the recording holds neither.
    ScenarioError
        If what it holds is not a valid scenario.
    """
    if rec.scenario_toml is not None:
        return scenario_as_recorded(rec.scenario_toml, source="<recording>")
    config = rec.config()
    if config is not None:
        return scenario_as_recorded(config, source="<recorded config>")
    raise RecordingError(
        f"{rec.path}: the recording holds no scenario (no 'scenario' metadata, no config message)"
    )


def _max_abs_diff(a: tuple[float, ...], b: tuple[float, ...]) -> float:
    out = 0.0
    for x, y in zip(a, b, strict=True):
        d = abs(float(x) - float(y))
        if math.isnan(d):
            return math.inf
        out = max(out, d)
    return out


def verify_recording(
    rec: Recording,
    tolerance: float = 1e-6,
    *,
    progress: Callable[[int, int], None] | None = None,
) -> VerifyReport:
    """Re-run each drone's controller on its recorded detections and compare with the recorded commands.

    Parameters
    ----------
    rec : Recording
        An open recording.
    tolerance : float
        Largest allowed ``max_k |u_k - u_rec_k|`` (and the same for ``u_des``).
    progress : callable, optional
        Called as ``progress(done, total)`` with detections processed so far (for a progress bar).

    Returns
    -------
    VerifyReport

    Raises
    ------
    RecordingError
        If the recording holds no scenario or cannot be read.
    ScenarioError
        If the recorded scenario is invalid.
    """
    if not (tolerance >= 0 and math.isfinite(tolerance)):
        raise ValueError(f"tolerance must be a finite number >= 0, got {tolerance!r}")
    scenario = scenario_of(rec)
    report = VerifyReport(tolerance=float(tolerance), truncated=rec.truncated)

    # Per drone: detections in arrival (log-time) order, commands queued per tick (a tick may repeat,
    # e.g. in a recording of a looped replay: the n-th detections of a tick pairs with its n-th cmd).
    dets: dict[int, list[messages.Detections]] = {}
    cmds: dict[int, dict[int, deque[messages.Command]]] = {}
    for msg in rec.messages(kinds=["detections", "cmd"]):
        drone = keys.drone_of(msg.topic)
        if drone is None:
            continue
        try:
            if msg.kind == "detections":
                dets.setdefault(drone, []).append(messages.decode_detections(msg.payload))
            else:
                cmd = messages.decode_cmd(msg.payload)
                cmds.setdefault(drone, {}).setdefault(cmd.tick, deque()).append(cmd)
        except DecodeError:
            report.decode_errors += 1

    known = set(scenario.drone_ids)
    report.unknown_drones = sorted(set(dets) - known)
    total = sum(len(v) for i, v in dets.items() if i in known)
    done = 0
    for drone in sorted(known):
        dr = DroneReport(drone=drone)
        report.drones[drone] = dr
        controller = scenario.drone_controller(drone)
        queued = cmds.get(drone, {})
        for det in dets.get(drone, []):
            new = controller.step(det)
            dr.detections += 1
            done += 1
            if progress is not None and done % 50 == 0:
                progress(done, total)
            q = queued.get(det.tick)
            if not q:
                dr.missing_cmds.append(det.tick)
                continue
            old = q.popleft()
            dr.compared += 1
            du = _max_abs_diff(new.u, old.u)
            du_des = _max_abs_diff(new.u_des, old.u_des)
            dr.max_du = max(dr.max_du, du)
            dr.max_du_des = max(dr.max_du_des, du_des)
            if new.qp.status != old.qp.status:
                dr.status_mismatches += 1
            if du > tolerance or du_des > tolerance:
                dr.mismatches += 1
                if dr.first_bad_tick is None or det.tick < dr.first_bad_tick:
                    dr.first_bad_tick = det.tick
                if len(dr.examples) < MAX_MISMATCHES_KEPT:
                    dr.examples.append(Mismatch(det.tick, drone, du, du_des, old.u, new.u))
        dr.examples.sort(key=lambda m: m.tick)
        dr.extra_cmds = sorted(tick for tick, q in queued.items() for _ in q)
    if progress is not None:
        progress(done, total)
    return report


# ---------------------------------------------------------------------------------------------------- CLI


def _err(msg: str) -> None:
    print(f"swarm: {msg}", file=sys.stderr)


def _ticks(ticks: list[int], limit: int = 6) -> str:
    if not ticks:
        return "0"
    shown = ", ".join(map(str, ticks[:limit])) + (", ..." if len(ticks) > limit else "")
    return f"{len(ticks)} (ticks {shown})"


def _print_table(path: str, report: VerifyReport) -> None:
    from rich.console import Console
    from rich.table import Table

    con = Console(highlight=False)
    table = Table(
        "drone", "ticks compared", "max |du|", "max |du_des|", "first tick > tol", "missing cmds", box=None
    )
    for d in report.drones.values():
        first = "-" if d.first_bad_tick is None else f"[red]{d.first_bad_tick}[/red] ({d.mismatches} ticks)"
        table.add_row(
            str(d.drone),
            f"{d.compared}/{d.detections}",
            f"{d.max_du:.3g}",
            f"{d.max_du_des:.3g}",
            first,
            _ticks(d.missing_cmds),
        )
    con.print(f"[bold]verify[/bold] {path}  (tolerance {report.tolerance:g})")
    con.print(table)
    notes = []
    extra = {d.drone: d.extra_cmds for d in report.drones.values() if d.extra_cmds}
    if extra:
        notes.append(
            "commands without detections: " + "; ".join(f"drone {i}: {_ticks(t)}" for i, t in extra.items())
        )
    status = {d.drone: d.status_mismatches for d in report.drones.values() if d.status_mismatches}
    if status:
        notes.append(
            "QP status differs (u within tolerance or not): "
            + ", ".join(f"drone {i}: {n}" for i, n in status.items())
        )
    if report.decode_errors:
        notes.append(f"{report.decode_errors} payload(s) did not decode and were skipped")
    if report.truncated:
        notes.append("the recording is truncated: its readable part was verified")
    for note in notes:
        con.print(f"note: {note}")
    if report.ok:
        con.print(f"[green]OK[/green]: {report.compared} ticks match the recorded commands")
    else:
        con.print(f"[red]FAILED[/red]: {report.failure_reason()}")


def cmd_verify(args: argparse.Namespace) -> int:
    """``swarm verify FILE [--tolerance T] [--json]``: 0 all within tolerance, 1 a difference, 2 bad input."""
    path = str(args.file)
    tolerance = float(getattr(args, "tolerance", 1e-6))
    if not (tolerance >= 0 and math.isfinite(tolerance)):
        _err(f"--tolerance must be a finite number >= 0, got {tolerance!r}")
        return EXIT_USAGE
    try:
        rec = Recording.open(path)
    except RecordingError as exc:
        _err(str(exc) if path in str(exc) else f"{path}: {exc}")
        return EXIT_USAGE

    bar = None
    progress = None
    if sys.stderr.isatty() and not getattr(args, "json", False) and rec.total > 2_000:
        bar = ProgressBar("verify", None, count="of")

        def progress(done: int, total: int) -> None:
            bar.update(done, total=total)

    try:
        report = verify_recording(rec, tolerance, progress=progress)
    except ScenarioError as exc:
        _err(f"{path}: the recorded scenario is invalid: {exc}")
        return EXIT_USAGE
    except RecordingError as exc:
        _err(str(exc) if path in str(exc) else f"{path}: {exc}")
        return EXIT_USAGE
    finally:
        if bar is not None:
            bar.close()

    if getattr(args, "json", False):
        out = {"file": path, **report.to_dict()}
        print(json.dumps(out, sort_keys=True))
    else:
        _print_table(path, report)
    if report.ok:
        return EXIT_OK
    _err(f"verify failed: {report.failure_reason()}")
    return EXIT_FAIL
