"""``swarm run``: one world (which records, by default), the agents, and optionally a separate recorder,
as child processes; then the summary.

Children are fresh interpreters (never forked from a Zenoh process), each in its own session so a
terminal's Ctrl-C reaches only us and we stop them in order: the world first (it finishes its recording
before announcing the end; agents and a separate recorder leave when its token goes), then anything still
up, by PID. Each child is also told to die with us (``PR_SET_PDEATHSIG``), so not even a SIGKILLed
orchestrator leaves orphans. Agents run one per process (``drones_per_process=1``, as a swarm is
deployed) or K drones a process (each drone with its own session and credentials).
"""

from __future__ import annotations

import contextlib
import ctypes
import json
import os
import queue
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

from swarm_runtime.errors import SwarmError
from swarm_runtime.process import parse_status
from swarm_runtime.scenario import Scenario
from swarm_runtime.wire import credentials, keys, transport

_PR_SET_PDEATHSIG = 1


def _die_with_parent() -> None:  # runs in the child between fork and exec: no Zenoh, no threads there
    with contextlib.suppress(Exception):
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)


@dataclass
class Child:
    """One child process and the tail of its stderr."""

    name: str
    proc: subprocess.Popen
    log_path: Path
    expected_exit: bool = False

    def tail(self, lines: int = 8) -> str:
        try:
            with open(self.log_path, encoding="utf-8", errors="replace") as fh:
                return "".join(deque(fh, maxlen=lines)).rstrip()
        except OSError:
            return ""


@dataclass
class RunOutcome:
    """How ``swarm run`` ended."""

    ok: bool
    out: Path
    reason: str
    wall_time: float
    failed_child: str | None = None
    failed_tail: str = ""
    world_done: dict = field(default_factory=dict)


class RunError(SwarmError):
    """A child failed to start or died (``args[1]``, when present, is the :class:`Child`)."""


#: Agents get the handover runtime when there are more than this many agent processes per core.
HANDOVER_PER_CORE = 4
#: Who writes the recording: the world itself (default) or a separate ``swarm record`` process.
RECORDERS = ("world", "process")


def agent_groups(drone_ids: list[int] | tuple[int, ...], per_process: int) -> list[list[int]]:
    """The drone ids of each agent process: consecutive runs of ``per_process`` ids."""
    ids = list(drone_ids)
    return [ids[k : k + per_process] for k in range(0, len(ids), per_process)]


class Orchestrator:
    """Start and supervise the processes of one run.

    Parameters
    ----------
    scenario : Scenario
        The resolved scenario (overrides applied).
    out : Path
        The recording to write.
    progress : callable, optional
        Called with each world status event (``tick``, ``done``...).
    """

    def __init__(
        self,
        scenario: Scenario,
        out: Path,
        progress=None,
        start_timeout: float = 60.0,
        *,
        recorder: str = "world",
        drones_per_process: int = 1,
        view_port: int | None = None,
    ) -> None:
        if recorder not in RECORDERS:
            raise ValueError(f"recorder must be one of {RECORDERS}, got {recorder!r}")
        if drones_per_process < 1:
            raise ValueError(f"drones_per_process must be >= 1, got {drones_per_process}")
        self.recorder = recorder
        self.drones_per_process = drones_per_process
        self.scenario = scenario
        self.view_port = view_port  # swarm run --view: serve the run live to Foxglove on this port
        self.view_events: list[dict] = []
        self.view_reader: threading.Thread | None = None
        self.out = Path(out)
        self.progress = progress
        self.start_timeout = start_timeout
        stamp = time.strftime("%Y%m%d-%H%M%S")
        safe = "".join(ch if ch.isalnum() or ch in "-_" else "-" for ch in scenario.name)
        self.run = keys.check_run_id(f"{safe}-{stamp}-{os.urandom(2).hex()}")
        self.children: list[Child] = []
        self._events: queue.Queue = queue.Queue()
        self._tmp = tempfile.TemporaryDirectory(prefix="swarm-run-")
        self.tmp = Path(self._tmp.name)
        os.chmod(self.tmp, 0o700)

    # ------------------------------------------------------------------------------------ spawning

    def _spawn(
        self, name: str, argv: list[str], env_extra: dict[str, str], capture_stdout: bool = False
    ) -> Child:
        log_path = self.tmp / f"{name}.log"
        env = {**os.environ, "PYTHONUNBUFFERED": "1", **env_extra}
        # Only our children's own credentials travel, and never on the command line.
        with open(log_path, "wb") as err:
            proc = subprocess.Popen(
                [sys.executable, *argv],
                stdin=subprocess.DEVNULL,
                stdout=subprocess.PIPE if capture_stdout else subprocess.DEVNULL,
                stderr=err,
                env=env,
                start_new_session=True,
                preexec_fn=_die_with_parent,
                close_fds=True,
            )
        child = Child(name, proc, log_path)
        self.children.append(child)
        return child

    def _read_status(self, child: Child) -> None:
        assert child.proc.stdout is not None
        for raw in child.proc.stdout:
            event = parse_status(raw.decode("utf-8", errors="replace"))
            if event is not None:
                self._events.put(event)
        self._events.put({"event": "eof", "child": child.name})

    def start(self) -> None:
        """Start the world, then the recorder (if separate) and the agents; return once all are spawned."""
        sc = self.scenario
        creds = credentials.RunCredentials.generate(self.run, sc.drone_ids)
        self.creds = creds
        self.cred_file = creds.to_file(self.tmp / "credentials.json")
        self.scenario_file = self.tmp / "scenario.toml"
        self.scenario_file.write_text(sc.to_toml(), encoding="utf-8")
        self.endpoint = transport.free_tcp_endpoint()
        self.out.parent.mkdir(parents=True, exist_ok=True)
        self._start_world()
        self._wait_event("listening", timeout=30.0)
        if self.view_port is not None:
            self._start_viewer(self.endpoint, self.creds)
        if self.recorder == "process":
            self._start_recorder()
        self._start_agents()

    def _start_world(self) -> None:
        record = ["--record", str(self.out)] if self.recorder == "world" else ["--wait-recorder"]
        argv = ["-m", "world_server", str(self.scenario_file), "--listen", self.endpoint, "--run", self.run]
        argv += ["--credentials", str(self.cred_file), *record, "--start-timeout", str(self.start_timeout)]
        self.world = self._spawn("world", argv, {}, capture_stdout=True)
        threading.Thread(target=self._read_status, args=(self.world,), daemon=True).start()

    def _start_recorder(self) -> None:
        argv = ["-m", "swarm_runtime.bag.recorder", "--connect", self.endpoint, "--run", self.run]
        # One Zenoh worker thread, as for agents (10-30 % less recorder CPU measured); never for the world.
        env = {**self.creds.recorder.to_env(), **transport.AGENT_RUNTIME_ENV}
        self._spawn("recorder", [*argv, "--out", str(self.out)], env)

    def _start_agents(self) -> None:
        groups = agent_groups(self.scenario.drone_ids, self.drones_per_process)
        # Zenoh's single-worker handover runtime (fewer threads a process) pays where agent processes
        # outnumber the cores many times over (N=12 on 2 cores: x1.15 ticks/s, 8 % less agent CPU); with
        # few processes it gave callback agents a ~4 ms p90 tail (N=3: p90 4.0 vs 1.1 ms). Measured.
        runtime = (
            transport.AGENT_RUNTIME_ENV if len(groups) > HANDOVER_PER_CORE * (os.cpu_count() or 1) else {}
        )
        for group in groups:
            argv = ["-m", "drone_agent", "--connect", self.endpoint, "--run", self.run]
            if len(group) == 1:
                name, env = f"agent-{group[0]}", self.creds.drone(group[0]).to_env()
                argv += ["--id", str(group[0])]
            else:
                # Several drones' credentials: a private file of this group's only (never the command line).
                name, env = f"agents-{group[0]}-{group[-1]}", {}
                data = {"run": self.run, "drones": {str(i): self.creds.drone(i).to_dict() for i in group}}
                path = credentials.write_private(self.tmp / f"{name}.json", json.dumps(data) + "\n")
                argv += ["--ids", ",".join(map(str, group)), "--credentials", str(path)]
            self._spawn(name, argv, {**env, **runtime})

    def _start_viewer(self, endpoint: str, creds: credentials.RunCredentials) -> None:
        """``swarm run --view``: the viewer, ready before any agent is spawned (so before tick 0: the
        world waits for every agent), so it sees the whole run."""
        viewer_creds = creds.viewer or creds.monitor
        assert viewer_creds is not None
        argv = ["-m", "swarm_runtime.bag.viewer", "--connect", endpoint, "--run", self.run]
        viewer = self._spawn("viewer", [*argv, "--port", str(self.view_port)], viewer_creds.to_env(), True)
        ready = threading.Event()

        def read() -> None:
            assert viewer.proc.stdout is not None
            for raw in viewer.proc.stdout:
                event = parse_status(raw.decode("utf-8", errors="replace"))
                if event is not None:
                    self.view_events.append(event)
                    ready.set()

        self.view_reader = threading.Thread(target=read, daemon=True)
        self.view_reader.start()
        deadline = time.monotonic() + 30.0
        while not ready.wait(0.1):
            self._check_children()
            if time.monotonic() > deadline:
                raise RunError("the viewer did not report ready within 30 s", viewer)
        url = self.view_events[0].get("url")
        print(f"swarm view: open {url} (ws://127.0.0.1:{self.view_events[0].get('port')})", file=sys.stderr)

    def _wait_event(self, name: str, timeout: float) -> dict:
        deadline = time.monotonic() + timeout
        while True:
            self._check_children()
            try:
                event = self._events.get(timeout=0.1)
            except queue.Empty:
                if time.monotonic() > deadline:
                    raise RunError(f"the world did not report '{name}' within {timeout:.0f} s") from None
                continue
            if event.get("event") == name:
                return event
            if event.get("event") == "failed":
                raise RunError(f"world: {event.get('reason')} (missing agents {event.get('missing')})")

    def _check_children(self) -> None:
        for child in self.children:
            code = child.proc.poll()
            if code is not None and not child.expected_exit:
                child.expected_exit = True
                raise RunError(f"{child.name} (pid {child.proc.pid}) exited with code {code}", child)

    # ------------------------------------------------------------------------------------ running

    def supervise(self) -> dict:
        """Follow the world's progress until it reports ``done``; raise RunError if a child dies."""
        while True:
            self._check_children()
            try:
                event = self._events.get(timeout=0.1)
            except queue.Empty:
                continue
            kind = event.get("event")
            if self.progress is not None:
                self.progress(event)
            if kind == "done":
                for child in self.children:
                    child.expected_exit = True
                return event
            if kind == "failed":
                raise RunError(f"world: {event.get('reason')}: missing agents {event.get('missing')}")

    def stop(self, grace: float = 10.0) -> None:
        """Stop everything in order (world, then whoever is left), waiting ``grace`` s at each step."""
        for child in self.children:
            child.expected_exit = True
        world = next((c for c in self.children if c.name == "world"), None)
        if world is not None and world.proc.poll() is None:
            self._signal(world, signal.SIGTERM)
        if world is not None:
            self._wait([world], grace)
        rest = [c for c in self.children if c.name != "world"]
        # Agents and the recorder leave by themselves once the world's token is gone.
        self._wait(rest, grace)
        agents = [c for c in rest if c.name != "recorder"]
        for c in agents:
            if c.proc.poll() is None:
                self._signal(c, signal.SIGTERM)
        self._wait(agents, 3.0)
        for c in rest:
            if c.proc.poll() is None:
                self._signal(c, signal.SIGTERM)
        self._wait(rest, grace)
        for c in self.children:
            if c.proc.poll() is None:
                self._signal(c, signal.SIGKILL)
                c.proc.wait(timeout=5.0)

    @staticmethod
    def _signal(child: Child, sig: int) -> None:
        with contextlib.suppress(ProcessLookupError):
            child.proc.send_signal(sig)

    @staticmethod
    def _wait(children: list[Child], timeout: float) -> None:
        deadline = time.monotonic() + timeout
        for c in children:
            with contextlib.suppress(subprocess.TimeoutExpired):
                c.proc.wait(timeout=max(0.0, deadline - time.monotonic()))

    def cleanup(self) -> None:
        """Remove the private temp dir (credentials, logs)."""
        for c in self.children:
            if c.proc.stdout is not None:
                with contextlib.suppress(Exception):
                    c.proc.stdout.close()
        self._tmp.cleanup()


def run_scenario(
    scenario: Scenario,
    out: Path,
    progress=None,
    start_timeout: float = 60.0,
    *,
    recorder: str = "world",
    drones_per_process: int = 1,
    view_port: int | None = None,
) -> RunOutcome:
    """Run a scenario end to end; always leaves every child stopped and the recording finished.

    ``recorder`` is ``"world"`` (the world writes the file) or ``"process"`` (a separate ``swarm
    record``); ``drones_per_process`` hosts that many drones' agents per process. With ``view_port``, a
    viewer (``swarm view``) serves the run live to Foxglove on that port."""
    orch = Orchestrator(
        scenario,
        out,
        progress,
        start_timeout,
        recorder=recorder,
        drones_per_process=drones_per_process,
        view_port=view_port,
    )
    t0 = time.monotonic()
    failed_child = None
    tail = ""
    try:
        orch.start()
        done = orch.supervise()
        orch.stop()
        return RunOutcome(
            True, orch.out, done.get("reason", "duration"), time.monotonic() - t0, world_done=done
        )
    except RunError as exc:
        child = exc.args[1] if len(exc.args) > 1 else None
        if child is not None:
            failed_child, tail = child.name, child.tail()
        elif orch.children:
            failed_child, tail = "world", orch.children[0].tail()
        orch.stop()
        return RunOutcome(False, orch.out, str(exc.args[0]), time.monotonic() - t0, failed_child, tail)
    except KeyboardInterrupt:
        orch.stop()
        return RunOutcome(False, orch.out, "interrupted", time.monotonic() - t0)
    finally:
        orch.stop(grace=2.0)
        if orch.view_reader is not None:
            orch.view_reader.join(timeout=2.0)  # the viewer's last status line (its counts)
        closed = [e for e in orch.view_events if e.get("event") == "closed"]
        if closed:
            c = closed[-1]
            print(
                f"swarm view: received {c.get('received')} samples, published {c.get('published')} "
                f"({c.get('scenes')} scenes), superseded {c.get('superseded')}, dropped {c.get('dropped_queue')}; "
                f"{c.get('cpu_s')} s of CPU",
                file=sys.stderr,
            )
        orch.cleanup()
