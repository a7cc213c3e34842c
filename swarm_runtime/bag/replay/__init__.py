"""``swarm replay``: publish a recording back onto Zenoh, timed as recorded.

Every recorded message is put again on its original key (one BLOCK publisher per key), in log-time
order, message ``i`` at ``start + (log_time_i - log_time_0) / rate`` on the monotonic clock: sleeps to
absolute deadlines, no busy wait, no drift. When the replay falls behind (a large ``--rate``, e.g. 1000)
it publishes as fast as BLOCK congestion control lets it. Liveliness channels (``.../alive``) are
skipped: they record tokens, not data.

The replay stands in for the recorded run's world, so a ``swarm record`` or ``swarm agent`` can attach
to it exactly as to a live world: it answers the run's config queryable (``swarm/<run>/config``, with
the recorded config message, else the recorded scenario) and holds the world's liveliness token
(``swarm/<run>/world/alive``) while it replays; it withdraws the token at the end, which ends the
recorders and agents attached to it.

Start-up, before the first message: wait (bounded by ``--wait-timeout``) until every replayed key has a
matching subscriber (publisher matching status), optionally also for the agents' and the recorder's
liveliness tokens (``--wait-agents``, ``--wait-recorder``: hard requirements), then ``--start-delay``
more seconds for late subscribers. End: wait until the run's traffic has been quiet for ``--settle``
seconds (so agents re-driven by replayed detections have answered, and data in flight has landed),
then withdraw the token, give it a moment to propagate, and close.

Session: ``--connect E`` is a client of the router at ``E``; ``--listen E`` makes the replay itself the
run's router at ``E`` (open, or with ``--credentials`` a run credentials file, as ``swarm world``).

Status lines (``@swarm {...}`` on stdout, as every swarm process): ``listening``, ``started``, ``pass``
(one per pass over the file), ``done`` with ``published``, ``passes``, ``span_s`` (recorded log-time span
of one pass), ``publish_s`` (first put to last put, all passes), ``rate`` and ``speed`` (recorded seconds
per wall second).

Modules: :mod:`.plan` (what is replayed, the config served), :mod:`.pacing` (the timed pass),
:mod:`.session` (Zenoh session and waits), :mod:`.lockstep` (the re-drive gate), :mod:`.driver` (the
run), :mod:`.command` (options, checks, exit codes), :mod:`.console` (stderr).
"""

from swarm_runtime.bag.replay.command import (
    EXIT_FAIL,
    EXIT_OK,
    EXIT_USAGE,
    add_arguments,
    build_parser,
    cmd_replay,
    main,
)
from swarm_runtime.bag.replay.pacing import ReplayStats, pace
from swarm_runtime.bag.replay.plan import ReplayPlan, is_token_key, plan_replay

__all__ = [
    "EXIT_FAIL",
    "EXIT_OK",
    "EXIT_USAGE",
    "ReplayPlan",
    "ReplayStats",
    "add_arguments",
    "build_parser",
    "cmd_replay",
    "is_token_key",
    "main",
    "pace",
    "plan_replay",
]
