"""Shared utilities for tests that start real processes: spawn with bounded waits, stop by PID, read back.

Every process a test starts goes through a :class:`ProcessSet` (a context manager): its stdout and stderr
go to files (a pipe nobody reads can fill and block a child), every wait on it is bounded, and on exit
whatever is still running is stopped by PID (SIGTERM, then SIGKILL), together with the descendants it had
when the set was closed: never by name. Descendants are found in ``/proc`` (Linux), ``psutil`` is not needed.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

from swarm_runtime.bag.recording import Recording
from swarm_runtime.wire import keys
from swarm_runtime.wire.credentials import ENV_PASSWORD, ENV_USER
from swarm_runtime.wire.transport import free_tcp_endpoint

REPO = Path(__file__).resolve().parents[1]
PY = sys.executable
#: ``python -m swarm_runtime.cli``: the ``swarm`` command of the venv the tests run in.
CLI = (PY, "-m", "swarm_runtime.cli")
STATUS_PREFIX = "@swarm "

T = TypeVar("T")

__all__ = [
    "CLI",
    "PY",
    "REPO",
    "ProcInfo",
    "Proc",
    "ProcessSet",
    "assert_bad_field_exits_2",
    "children_of",
    "clean_env",
    "cmdline",
    "descendants_of",
    "free_endpoint",
    "is_running",
    "last_json_object",
    "layout",
    "per_tick_counts",
    "proc_info",
    "record_run",
    "wait_for",
]


# ------------------------------------------------------------------------------------------------ waiting


def wait_for(pred: Callable[[], T], timeout: float, what: str, interval: float = 0.05) -> T:
    """Poll ``pred`` until it returns something truthy (returned) or fail after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while True:
        value = pred()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout:.1f} s waiting for {what}")
        time.sleep(interval)


def free_endpoint() -> str:
    """A loopback TCP endpoint free right now (``tcp/127.0.0.1:<port>``)."""
    return free_tcp_endpoint("127.0.0.1")


def clean_env(extra: dict[str, str] | None = None) -> dict[str, str]:
    """This process's environment without inherited Zenoh credentials or runtime tuning, plus ``extra``."""
    env = {k: v for k, v in os.environ.items() if k not in (ENV_USER, ENV_PASSWORD, "ZENOH_RUNTIME")}
    env["PYTHONUNBUFFERED"] = "1"
    env.update(extra or {})
    return env


def record_run(tmp: Path, scenario: str, duration: float, *extra: str, timeout: float = 120.0) -> Path:
    """``swarm run SCENARIO --duration D [extra] --out tmp/<scenario>.mcap`` in a fresh process; the file."""
    out = tmp / f"{scenario}.mcap"
    proc = subprocess.run(
        [*CLI, "run", scenario, "--duration", str(duration), *extra, "--out", str(out)],
        cwd=tmp,
        env=clean_env(),
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert out.stat().st_size > 0
    return out


def assert_bad_field_exits_2(tmp: Path, text: str, field: str) -> None:
    """``swarm run`` on ``text`` plus one drone (``tmp/bad.toml``), through the real command line: exit code
    2, ``field`` named on stderr, no traceback."""
    path = tmp / "bad.toml"
    path.write_text(text + "[[drones]]\nid = 0\npose = [1, 1, 0]\n")
    proc = subprocess.run(
        [sys.executable, "-m", "swarm_runtime.cli", "run", str(path)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2, proc.stderr
    assert field in proc.stderr and "Traceback" not in proc.stderr


# --------------------------------------------------------------------------------------------- /proc


@dataclass(frozen=True)
class ProcInfo:
    """One line of ``/proc/<pid>/stat``: enough to tell a process from a later one with the same PID."""

    pid: int
    ppid: int
    state: str
    starttime: int
    comm: str


def proc_info(pid: int) -> ProcInfo | None:
    """The process ``pid`` as ``/proc`` shows it now, or None if there is none."""
    try:
        with open(f"/proc/{pid}/stat", encoding="utf-8", errors="replace") as fh:
            text = fh.read()
    except OSError:
        return None
    # comm is in parentheses and may itself hold spaces or parentheses: split after the last ')'.
    close = text.rfind(")")
    comm = text[text.find("(") + 1 : close]
    fields = text[close + 2 :].split()
    try:
        return ProcInfo(pid, int(fields[1]), fields[0], int(fields[19]), comm)
    except (IndexError, ValueError):
        return None


def _all_procs() -> list[ProcInfo]:
    out = []
    for name in os.listdir("/proc"):
        if name.isdigit():
            info = proc_info(int(name))
            if info is not None:
                out.append(info)
    return out


def children_of(pid: int) -> list[ProcInfo]:
    """Processes whose parent is ``pid`` right now (zombies excluded)."""
    return [p for p in _all_procs() if p.ppid == pid and p.state not in ("Z", "X")]


def descendants_of(pid: int) -> list[ProcInfo]:
    """Children, grandchildren... of ``pid`` right now (zombies excluded)."""
    procs = [p for p in _all_procs() if p.state not in ("Z", "X")]
    by_parent: dict[int, list[ProcInfo]] = {}
    for p in procs:
        by_parent.setdefault(p.ppid, []).append(p)
    out: list[ProcInfo] = []
    todo = [pid]
    while todo:
        for child in by_parent.get(todo.pop(), []):
            out.append(child)
            todo.append(child.pid)
    return out


def cmdline(pid: int) -> str:
    """``/proc/<pid>/cmdline`` as one string ("" if the process is gone)."""
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as fh:
            return fh.read().replace(b"\0", b" ").decode("utf-8", errors="replace").strip()
    except OSError:
        return ""


def is_running(info: ProcInfo) -> bool:
    """True if the very process ``info`` describes (same PID and start time) exists and is not a zombie."""
    now = proc_info(info.pid)
    return now is not None and now.starttime == info.starttime and now.state not in ("Z", "X")


def _signal_info(info: ProcInfo, sig: int) -> None:
    if is_running(info):
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.kill(info.pid, sig)


# ------------------------------------------------------------------------------------------- processes


@contextlib.contextmanager
def _sigint_not_ignored() -> Iterator[None]:
    """A child inherits an *ignored* SIGINT across exec (a shell's background job has one): then a Python
    child never turns SIGINT into KeyboardInterrupt. Make sure we do not pass that on."""
    restore = None
    if (
        threading.current_thread() is threading.main_thread()
        and signal.getsignal(signal.SIGINT) == signal.SIG_IGN
    ):
        restore = signal.SIG_IGN
        signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        yield
    finally:
        if restore is not None:
            signal.signal(signal.SIGINT, restore)


@dataclass
class Proc:
    """A started child: its Popen, where its output goes, and bounded waits on it."""

    name: str
    argv: tuple[str, ...]
    popen: subprocess.Popen
    stdout_path: Path
    stderr_path: Path
    started: float

    @property
    def pid(self) -> int:
        return self.popen.pid

    @property
    def returncode(self) -> int | None:
        return self.popen.poll()

    def poll(self) -> int | None:
        return self.popen.poll()

    def stdout(self) -> str:
        return _read(self.stdout_path)

    def stderr(self) -> str:
        return _read(self.stderr_path)

    def status_events(self) -> list[dict[str, Any]]:
        """The ``@swarm {...}`` status lines the process wrote on stdout, parsed."""
        out = []
        for line in self.stdout().splitlines():
            if line.startswith(STATUS_PREFIX):
                with contextlib.suppress(ValueError):
                    out.append(json.loads(line[len(STATUS_PREFIX) :]))
        return out

    def describe(self, lines: int = 25) -> str:
        """Name, PID, exit code and the tail of stderr: for assertion messages."""
        tail = "\n".join(self.stderr().splitlines()[-lines:])
        return f"{self.name} (pid {self.pid}, rc {self.poll()}): {' '.join(self.argv)}\n--- stderr tail ---\n{tail}"

    def wait(self, timeout: float) -> int:
        """Wait at most ``timeout`` s for the process to exit; return its exit code or fail the test."""
        try:
            return self.popen.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            raise AssertionError(
                f"{self.name} did not exit within {timeout:.0f} s\n{self.describe()}"
            ) from None

    def wait_event(self, event: str, timeout: float) -> dict[str, Any]:
        """Wait (bounded) for a status line ``{"event": event, ...}``; fail if the process exits first."""

        def find() -> dict[str, Any] | None:
            for ev in self.status_events():
                if ev.get("event") == event:
                    return ev
            if self.poll() is not None:
                raise AssertionError(f"{self.name} exited before reporting {event!r}\n{self.describe()}")
            return None

        return wait_for(find, timeout, f"{self.name} to report {event!r}")


def _read(path: Path) -> str:
    try:
        return path.read_text(encoding="utf-8", errors="replace")
    except OSError:
        return ""


class ProcessSet:
    """The processes of one test; on close, everything still running is stopped by PID.

    Parameters
    ----------
    log_dir : Path
        Where each process's ``<name>.out`` / ``<name>.err`` go.
    """

    def __init__(self, log_dir: Path) -> None:
        self.log_dir = Path(log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.procs: list[Proc] = []
        self.adopted: dict[int, ProcInfo] = {}

    def adopt(self, infos: Iterable[ProcInfo]) -> None:
        """Also stop these processes (by PID and start time) on close, e.g. a child's children."""
        self.adopted.update((i.pid, i) for i in infos)

    def spawn(
        self,
        name: str,
        argv: Sequence[str],
        env: dict[str, str] | None = None,
        cwd: Path | None = None,
    ) -> Proc:
        """Start ``argv`` (stdin closed, output to files); ``env`` defaults to :func:`clean_env`."""
        out, err = self.log_dir / f"{name}.out", self.log_dir / f"{name}.err"
        with open(out, "wb") as fo, open(err, "wb") as fe, _sigint_not_ignored():
            popen = subprocess.Popen(
                list(argv),
                stdin=subprocess.DEVNULL,
                stdout=fo,
                stderr=fe,
                env=env if env is not None else clean_env(),
                cwd=str(cwd or REPO),
                close_fds=True,
            )
        proc = Proc(name, tuple(argv), popen, out, err, time.monotonic())
        self.procs.append(proc)
        return proc

    def run(self, name: str, argv: Sequence[str], timeout: float, env: dict[str, str] | None = None) -> Proc:
        """Start ``argv`` and wait (bounded) for it to exit."""
        proc = self.spawn(name, argv, env)
        proc.wait(timeout)
        return proc

    def wait_all(self, procs: Iterable[Proc], timeout: float) -> dict[str, int]:
        """Wait until every one of ``procs`` has exited, at most ``timeout`` s in all; name -> exit code."""
        deadline = time.monotonic() + timeout
        return {p.name: p.wait(max(0.1, deadline - time.monotonic())) for p in procs}

    def close(self, grace: float = 5.0) -> None:
        """Stop whatever is still running, by PID: SIGTERM, ``grace`` s, SIGKILL; descendants too."""
        running = [p for p in self.procs if p.poll() is None]
        # Descendants first noted while their parents are alive (an orchestrator's children are in
        # their own sessions: a signal to the parent's process group would not reach them).
        family = {d.pid: d for p in running for d in descendants_of(p.pid)}
        family.update((pid, i) for pid, i in self.adopted.items() if is_running(i))
        for p in running:
            with contextlib.suppress(ProcessLookupError):
                p.popen.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + grace
        for p in running:
            with contextlib.suppress(subprocess.TimeoutExpired):
                p.popen.wait(timeout=max(0.0, deadline - time.monotonic()))
        for p in running:
            if p.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    p.popen.kill()
                with contextlib.suppress(subprocess.TimeoutExpired):
                    p.popen.wait(timeout=5.0)
        for info in family.values():
            _signal_info(info, signal.SIGTERM)
        end = time.monotonic() + grace
        while any(is_running(i) for i in family.values()) and time.monotonic() < end:
            time.sleep(0.05)
        for info in family.values():
            _signal_info(info, signal.SIGKILL)

    def __enter__(self) -> ProcessSet:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def last_json_object(text: str) -> dict[str, Any]:
    """The last line of ``text`` that is a JSON object (a ``--json`` summary on stdout)."""
    for line in reversed(text.splitlines()):
        line = line.strip()
        if line.startswith("{"):
            with contextlib.suppress(ValueError):
                obj = json.loads(line)
                if isinstance(obj, dict):
                    return obj
    raise AssertionError(f"no JSON object on stdout:\n{text[-2000:]}")


# ------------------------------------------------------------------------------------------- recordings


def per_tick_counts(rec: Recording, kind: str) -> dict[int, Counter[int]]:
    """Drone id -> Counter of ticks, over every decodable ``kind`` message (``detections`` or ``cmd``)."""
    rows = rec.detections() if kind == "detections" else rec.commands()
    return {drone: Counter(tick for tick, _ in msgs) for drone, msgs in rows.items()}


def layout(rec: Recording) -> dict[str, Any]:
    """The shape of a recording, independent of its run id and length: channels (topic with the run id
    replaced by ``<run>``, message encoding, schema name and encoding), metadata names and the keys
    of each, attachment names, header profile."""
    run = rec.run_id
    prefix = f"{keys.PREFIX}/{run}/" if run else None

    def generic(topic: str) -> str:
        return f"{keys.PREFIX}/<run>/{topic[len(prefix) :]}" if prefix and topic.startswith(prefix) else topic

    return {
        "channels": sorted(
            (generic(c.topic), c.message_encoding, c.schema_name, c.schema_encoding) for c in rec.channels
        ),
        "metadata": {name: sorted(values) for name, values in rec.metadata.items()},
        "attachments": sorted(rec.attachments),
        "profile": rec.profile,
    }


def scattered_world_model(n: int, rng, spread: float, proximity: float = 1.5):
    """ring-12's world model with ``n`` drones of shuffled ids (not in order: rows must still come out
    sorted) at uniform positions in a ``spread`` x ``spread`` square and uniform headings."""
    import math

    from swarm_runtime.scenario import load_scenario
    from world_server.model import WorldModel

    model = WorldModel(load_scenario("ring-12"))
    ids = [int(j) for j in rng.permutation(3 * n)[:n]]
    model.ids = tuple(ids)
    model.proximity_range = proximity
    model.poses = {
        j: (
            float(rng.uniform(0, spread)),
            float(rng.uniform(0, spread)),
            float(rng.uniform(-math.pi, math.pi)),
        )
        for j in ids
    }
    return model
