"""What each child of a run is: its command line, its environment and its credentials.

Pure description (nothing is started here): :func:`prepare` writes the run's private files and picks the
port, then :func:`world`, :func:`recorder`, :func:`agents` and :func:`viewer` say how to start each part.
Agents run one per process (``drones_per_process=1``, as a swarm is deployed) or K drones a process
(each drone with its own session and credentials).
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass
from pathlib import Path

from swarm_runtime.scenario import Scenario
from swarm_runtime.wire import credentials, keys, transport

#: Agents get the handover runtime when there are more than this many agent processes per core.
HANDOVER_PER_CORE = 4
#: Who writes the recording: the world itself (default) or a separate ``swarm record`` process.
RECORDERS = ("world", "process")


def agent_groups(drone_ids: list[int] | tuple[int, ...], per_process: int) -> list[list[int]]:
    """The drone ids of each agent process: consecutive runs of ``per_process`` ids."""
    ids = list(drone_ids)
    return [ids[k : k + per_process] for k in range(0, len(ids), per_process)]


def run_id(scenario_name: str) -> str:
    """A fresh run id: the scenario's name (made key-safe), the time, 4 random hex digits."""
    stamp = time.strftime("%Y%m%d-%H%M%S")
    safe = "".join(ch if ch.isalnum() or ch in "-_" else "-" for ch in scenario_name)
    return keys.check_run_id(f"{safe}-{stamp}-{os.urandom(2).hex()}")


@dataclass(frozen=True)
class ChildSpec:
    """How to start one child: ``python argv...`` with ``env`` on top; ``status`` reads its stdout."""

    name: str
    argv: list[str]
    env: dict[str, str]
    status: bool = False


@dataclass(frozen=True)
class RunFiles:
    """One run's private files and address: credentials, the resolved scenario, the router's endpoint."""

    run: str
    tmp: Path
    creds: credentials.RunCredentials
    cred_file: Path
    scenario_file: Path
    endpoint: str
    #: The run's router uses Zenoh's low-latency transport: the clients started here offer it too.
    lowlatency: bool = False

    @property
    def client_env(self) -> dict[str, str]:
        """What every client started for this run gets in its environment (the low-latency offer)."""
        return {transport.LOWLATENCY_ENV: "1"} if self.lowlatency else {}


def prepare(scenario: Scenario, run: str, tmp: Path, *, hardware: bool = False) -> RunFiles:
    """Fresh per-run credentials and the scenario as TOML in ``tmp`` (0700), and a free loopback port.

    The world decides the same way from the same scenario whether its router asks for the low-latency
    transport (:func:`~swarm_runtime.wire.transport.lowlatency_fits`); the clients then offer it."""
    creds = credentials.RunCredentials.generate(run, scenario.drone_ids)
    cred_file = creds.to_file(tmp / "credentials.json")
    scenario_file = tmp / "scenario.toml"
    scenario_file.write_text(scenario.to_toml(), encoding="utf-8")
    lowlatency = transport.lowlatency_fits(len(scenario.drone_ids), hardware=hardware)
    return RunFiles(run, tmp, creds, cred_file, scenario_file, transport.free_tcp_endpoint(), lowlatency)


def world(files: RunFiles, out: Path, recorder: str, start_timeout: float) -> ChildSpec:
    """The world server: the router; it records ``out`` itself unless ``recorder == "process"``."""
    record = ["--record", str(out)] if recorder == "world" else ["--wait-recorder"]
    argv = ["-m", "world_server", str(files.scenario_file), "--listen", files.endpoint, "--run", files.run]
    argv += ["--credentials", str(files.cred_file), *record, "--start-timeout", str(start_timeout)]
    return ChildSpec("world", argv, {}, status=True)


def recorder(files: RunFiles, out: Path) -> ChildSpec:
    """A separate ``swarm record`` process writing ``out``."""
    argv = ["-m", "swarm_runtime.bag.recorder", "--connect", files.endpoint, "--run", files.run]
    # One Zenoh worker thread, as for agents (10-30 % less recorder CPU measured); never for the world.
    env = {**files.creds.recorder.to_env(), **transport.AGENT_RUNTIME_ENV, **files.client_env}
    return ChildSpec("recorder", [*argv, "--out", str(out)], env)


def agents(files: RunFiles, drone_ids: list[int] | tuple[int, ...], per_process: int) -> list[ChildSpec]:
    """One agent process per group of ``per_process`` drones."""
    groups = agent_groups(drone_ids, per_process)
    # Zenoh's single-worker handover runtime (fewer threads a process) pays where agent processes
    # outnumber the cores many times over (N=12 on 2 cores: x1.15 ticks/s, 8 % less agent CPU); with
    # few processes it gave callback agents a ~4 ms p90 tail (N=3: p90 4.0 vs 1.1 ms). Measured.
    runtime = transport.AGENT_RUNTIME_ENV if len(groups) > HANDOVER_PER_CORE * (os.cpu_count() or 1) else {}
    specs = []
    for group in groups:
        argv = ["-m", "drone_agent", "--connect", files.endpoint, "--run", files.run]
        if len(group) == 1:
            name, env = f"agent-{group[0]}", files.creds.drone(group[0]).to_env()
            argv += ["--id", str(group[0])]
        else:
            # Several drones' credentials: a private file of this group's only (never the command line).
            name, env = f"agents-{group[0]}-{group[-1]}", {}
            data = {"run": files.run, "drones": {str(i): files.creds.drone(i).to_dict() for i in group}}
            path = credentials.write_private(files.tmp / f"{name}.json", json.dumps(data) + "\n")
            argv += ["--ids", ",".join(map(str, group)), "--credentials", str(path)]
        specs.append(ChildSpec(name, argv, {**env, **runtime, **files.client_env}))
    return specs


def viewer(files: RunFiles, port: int) -> ChildSpec:
    """``swarm view`` on ``port``, with the viewer's read-only credentials."""
    viewer_creds = files.creds.viewer or files.creds.monitor
    assert viewer_creds is not None
    argv = ["-m", "swarm_runtime.bag.viewer", "--connect", files.endpoint, "--run", files.run]
    return ChildSpec(
        "viewer", [*argv, "--port", str(port)], {**viewer_creds.to_env(), **files.client_env}, status=True
    )
