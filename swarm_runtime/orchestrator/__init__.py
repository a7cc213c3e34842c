"""``swarm run``: one world (which records, by default), the agents, and optionally a separate recorder
and a viewer, as child processes; then the summary.

One module per concern:

- :mod:`.children`: a child process (fresh interpreter, own session, dies with us) and the set of them;
- :mod:`.launch`: what each child is (argv, environment, credentials) and the agents' grouping;
- :mod:`.readiness`: the children's status lines and the bounded waits on them;
- :mod:`.shutdown`: the stop order (world first, then whoever is left, by PID);
- :mod:`.summary`: how the run ended (:class:`RunOutcome`) and the viewer's closing line;
- :mod:`.supervisor`: :class:`Orchestrator`, which ties them together, and :func:`run_scenario`.
"""

from swarm_runtime.orchestrator.children import Child, die_with_parent
from swarm_runtime.orchestrator.launch import HANDOVER_PER_CORE, RECORDERS, agent_groups
from swarm_runtime.orchestrator.summary import RunError, RunOutcome
from swarm_runtime.orchestrator.supervisor import Orchestrator, run_scenario

#: The name the sweep's workers import (``sweep/runner.py``).
_die_with_parent = die_with_parent

__all__ = [
    "HANDOVER_PER_CORE",
    "RECORDERS",
    "Child",
    "Orchestrator",
    "RunError",
    "RunOutcome",
    "agent_groups",
    "die_with_parent",
    "run_scenario",
]
