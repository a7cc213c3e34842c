"""The stop order of a run: the world first (it finishes its recording before it announces the end;
agents and a separate recorder leave by themselves once its liveliness token goes), then whoever is
left, by PID: agents, then the recorder, then SIGKILL for anything that ignored SIGTERM."""

from __future__ import annotations

import signal

from swarm_runtime.orchestrator.children import Child, Children, wait_all


def stop_in_order(children: Children, grace: float = 10.0) -> None:
    """Stop every child of ``children``, waiting ``grace`` s at each step (3 s for the agents' SIGTERM)."""
    children.expect_exits()
    world = next((c for c in children if c.name == "world"), None)
    if world is not None and world.alive():
        world.signal(signal.SIGTERM)
    if world is not None:
        wait_all([world], grace)
    rest: list[Child] = [c for c in children if c.name != "world"]
    wait_all(rest, grace)
    agents = [c for c in rest if c.name != "recorder"]
    for c in agents:
        if c.alive():
            c.signal(signal.SIGTERM)
    wait_all(agents, 3.0)
    for c in rest:
        if c.alive():
            c.signal(signal.SIGTERM)
    wait_all(rest, grace)
    for c in children:
        if c.alive():
            c.signal(signal.SIGKILL)
            c.proc.wait(timeout=5.0)
