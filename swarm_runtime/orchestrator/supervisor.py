""":class:`Orchestrator`: start the parts of one run in order, follow the world until it is done, stop
them in order; :func:`run_scenario`, the whole of ``swarm run`` but the summary table."""

from __future__ import annotations

import os
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from swarm_runtime.orchestrator import launch
from swarm_runtime.orchestrator.children import Child, Children
from swarm_runtime.orchestrator.launch import RECORDERS, ChildSpec
from swarm_runtime.orchestrator.readiness import ViewerStatus, WorldStatus
from swarm_runtime.orchestrator.shutdown import stop_in_order
from swarm_runtime.orchestrator.summary import RunError, RunOutcome, viewer_summary
from swarm_runtime.scenario import Scenario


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
    start_timeout : float
        How long the world waits for every agent (and the recorder), s.
    recorder : {"world", "process"}
        Who writes the recording.
    drones_per_process : int
        Drones' agents hosted by one agent process.
    view_port : int, optional
        ``swarm run --view``: serve the run live to Foxglove on this port.
    world_args : sequence of str
        More arguments for the world's command line (``swarm fly``: ``--hardware HW [--dry-run]``).
    """

    def __init__(
        self,
        scenario: Scenario,
        out: Path,
        progress: Callable[[dict], None] | None = None,
        start_timeout: float = 60.0,
        *,
        recorder: str = "world",
        drones_per_process: int = 1,
        view_port: int | None = None,
        world_args: tuple[str, ...] = (),
    ) -> None:
        if recorder not in RECORDERS:
            raise ValueError(f"recorder must be one of {RECORDERS}, got {recorder!r}")
        if drones_per_process < 1:
            raise ValueError(f"drones_per_process must be >= 1, got {drones_per_process}")
        self.recorder = recorder
        self.drones_per_process = drones_per_process
        self.scenario = scenario
        self.view_port = view_port
        self.world_args = tuple(world_args)
        self.viewer: ViewerStatus | None = None
        self.out = Path(out)
        self.progress = progress
        self.start_timeout = start_timeout
        self.run = launch.run_id(scenario.name)
        self._tmp = tempfile.TemporaryDirectory(prefix="swarm-run-")
        self.tmp = Path(self._tmp.name)
        os.chmod(self.tmp, 0o700)
        self.children = Children(self.tmp)
        self.world_status: WorldStatus | None = None

    @property
    def view_events(self) -> list[dict]:
        """The viewer's status events so far (none without ``view_port``)."""
        return self.viewer.events if self.viewer is not None else []

    def _spawn(self, spec: ChildSpec) -> Child:
        return self.children.spawn(spec.name, spec.argv, spec.env, capture_stdout=spec.status)

    def start(self) -> None:
        """Start the world, then the viewer and the recorder (if any) and the agents; return once all
        are spawned."""
        hardware = "--hardware" in self.world_args  # swarm fly: the default transport, as the world's
        self.files = launch.prepare(self.scenario, self.run, self.tmp, hardware=hardware)
        self.out.parent.mkdir(parents=True, exist_ok=True)
        spec = launch.world(self.files, self.out, self.recorder, self.start_timeout)
        spec.argv.extend(self.world_args)
        world = self._spawn(spec)
        self.world_status = WorldStatus(world)
        self.world_status.wait_for("listening", self.children, timeout=30.0)
        if self.view_port is not None:
            # Ready before any agent is spawned (so before tick 0: the world waits for every agent),
            # so it sees the whole run.
            self.viewer = ViewerStatus(self._spawn(launch.viewer(self.files, self.view_port)))
            ready = self.viewer.wait_ready(self.children)
            url = ready.get("url")
            print(f"swarm view: open {url} (ws://127.0.0.1:{ready.get('port')})", file=sys.stderr)
        if self.recorder == "process":
            self._spawn(launch.recorder(self.files, self.out))
        for spec in launch.agents(self.files, self.scenario.drone_ids, self.drones_per_process):
            self._spawn(spec)

    def supervise(self) -> dict:
        """Follow the world's progress until it reports ``done``; raise RunError if a child dies."""
        assert self.world_status is not None
        while True:
            event = self.world_status.next(self.children)
            if event is None:
                continue
            done = self.on_world_event(event)
            if done is not None:
                return done

    def on_world_event(self, event: dict) -> dict | None:
        """Show one of the world's status events (the progress bar); return it when it is ``done`` (the
        children are then expected to exit), raise RunError when the world failed to start the run."""
        kind = event.get("event")
        if self.progress is not None:
            self.progress(event)
        if kind == "done":
            self.children.expect_exits()
            return event
        if kind == "failed":
            raise RunError(f"world: {event.get('reason')}: missing agents {event.get('missing')}")
        return None

    def stop(self, grace: float = 10.0) -> None:
        """Stop everything in order (world, then whoever is left), waiting ``grace`` s at each step."""
        stop_in_order(self.children, grace)

    def cleanup(self) -> None:
        """Remove the private temp dir (credentials, logs)."""
        self.children.close_pipes()
        self._tmp.cleanup()


def run_scenario(
    scenario: Scenario,
    out: Path,
    progress: Callable[[dict], None] | None = None,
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
            failed_child, tail = "world", orch.children.all[0].tail()
        orch.stop()
        return RunOutcome(False, orch.out, str(exc.args[0]), time.monotonic() - t0, failed_child, tail)
    except KeyboardInterrupt:
        orch.stop()
        return RunOutcome(False, orch.out, "interrupted", time.monotonic() - t0)
    finally:
        orch.stop(grace=2.0)
        if orch.viewer is not None:
            orch.viewer.reader.join(timeout=2.0)  # the viewer's last status line (its counts)
        line = viewer_summary(orch.view_events)
        if line is not None:
            print(line, file=sys.stderr)
        orch.cleanup()
