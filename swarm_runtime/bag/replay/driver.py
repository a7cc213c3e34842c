"""The replay's run on Zenoh: serve the run's config and the world's token, wait for who must be there,
publish the passes (optionally in lockstep), wait for quiet, withdraw the token, report."""

from __future__ import annotations

import argparse
import contextlib
import threading
import time
from typing import Any

from swarm_runtime.bag.recording import RecordedMessage, Recording
from swarm_runtime.bag.replay.console import err, progress_bar, say
from swarm_runtime.bag.replay.lockstep import Lockstep
from swarm_runtime.bag.replay.pacing import ReplayStats, pace
from swarm_runtime.bag.replay.plan import ReplayPlan
from swarm_runtime.bag.replay.session import LastSample, Tokens, open_session, wait_matching, wait_tokens
from swarm_runtime.process import emit_status
from swarm_runtime.progress import ProgressBar
from swarm_runtime.wire import keys

__all__ = [
    "DEFAULT_SETTLE",
    "DEFAULT_START_DELAY",
    "DEFAULT_WAIT_TIMEOUT",
    "EXIT_FAIL",
    "EXIT_OK",
    "EXIT_USAGE",
    "replay",
]

#: Exit codes of ``swarm replay``.
EXIT_OK, EXIT_FAIL, EXIT_USAGE = 0, 1, 2

#: Defaults of the options ``swarm replay`` may not expose (read with getattr).
DEFAULT_START_DELAY = 1.0
DEFAULT_WAIT_TIMEOUT = 10.0
DEFAULT_SETTLE = 0.5
#: Bound on the end-of-replay wait for quiet traffic, beyond ``settle``, s.
SETTLE_MAX_EXTRA = 10.0
#: After withdrawing the world's token, keep the session (maybe the router) up this long, s.
TOKEN_GRACE = 0.3
#: Floor of the start delay: time for our own declarations to reach the clients, s.
MIN_START_DELAY = 0.05


def replay(args: argparse.Namespace, plan: ReplayPlan, rec: Recording, stop: threading.Event) -> int:
    """Serve the run's config and world token, wait for who must be there, publish every pass, settle,
    withdraw the token. 0 done, 1 a required process never came, 130 interrupted.

    ``args`` holds the options of :func:`~swarm_runtime.bag.replay.command.add_arguments`; those
    ``swarm replay`` may lack take their defaults here.
    """
    import zenoh

    from swarm_runtime.wire import transport

    rate = float(args.rate)
    start_delay = float(getattr(args, "start_delay", DEFAULT_START_DELAY))
    wait_timeout = float(getattr(args, "wait_timeout", DEFAULT_WAIT_TIMEOUT))
    settle = float(getattr(args, "settle", DEFAULT_SETTLE))
    run = plan.run
    stats = ReplayStats()
    interrupted = False
    session = open_session(
        run,
        connect=args.connect,
        listen=args.listen,
        credentials=getattr(args, "credentials", None),
        timeout=wait_timeout,
    )
    token = None
    undeclare: list[Any] = []
    bar: ProgressBar | None = None
    try:
        config_payload = plan.config_payload

        def on_query(query: zenoh.Query) -> None:
            query.reply(keys.config(run), config_payload)

        undeclare.append(session.declare_queryable(keys.config(run), on_query))
        pubs = {topic: transport.block_publisher(session, topic) for topic in plan.topics}
        undeclare.extend(pubs.values())
        tokens = Tokens()
        undeclare.append(
            session.liveliness().declare_subscriber(keys.run_all(run), tokens.on_sample, history=True)
        )
        token = session.liveliness().declare_token(keys.world_alive(run))
        where = f"listening on {args.listen}" if args.listen else f"connected to {args.connect}"
        emit_status(
            "listening", run=run, keys=len(pubs), messages=plan.count, endpoint=args.listen or args.connect
        )
        say(f"run {run}: {plan.count} messages on {len(pubs)} keys, rate {rate:g}, {where}")

        try:
            # Who must be there before the first message.
            wanted: set[str] = set()
            if getattr(args, "wait_agents", False):
                wanted |= {keys.drone_alive(run, i) for i in (plan.detection_drones() or plan.drones)}
            if getattr(args, "wait_recorder", False):
                wanted.add(keys.recorder_alive(run))
            t_wait = time.monotonic()
            if wanted:
                missing_tokens = wait_tokens(tokens, wanted, wait_timeout, stop)
                if missing_tokens and not stop.is_set():
                    err(
                        f"replay: gave up after {wait_timeout:g} s waiting for {', '.join(sorted(missing_tokens))}"
                    )
                    return EXIT_FAIL
            left = max(0.0, wait_timeout - (time.monotonic() - t_wait))
            missing = wait_matching(pubs, left, stop)
            if missing and not stop.is_set():
                shown = ", ".join(missing[:4]) + (", ..." if len(missing) > 4 else "")
                say(
                    f"warning: no subscriber for {len(missing)} key(s) after {wait_timeout:g} s ({shown}); replaying anyway"
                )

            # As the world does, subscribe to the agents' commands on keys.cmd_all: behind an access-
            # controlled router an agent's publisher learns only of such a subscriber, and sends only
            # then (see transport). With run/** (other traffic), these feed the end-of-replay quiet
            # wait. Declared only now: a local subscriber counts as a match for our own publishers.
            quiet = LastSample()
            for expr in (keys.cmd_all(run), keys.run_all(run)):
                undeclare.append(
                    session.declare_subscriber(expr, quiet.on_sample, allowed_origin=zenoh.Locality.REMOTE)
                )
            # Let late subscribers attach (and the declarations above reach the agents).
            if not stop.is_set():
                time.sleep(max(start_delay, MIN_START_DELAY))

            emit_status("started", run=run)
            bar = progress_bar(plan.count, f"replay x{rate:g}")

            lockstep = Lockstep(args.answer_timeout, stop) if getattr(args, "lockstep", False) else None
            if lockstep is not None:
                undeclare.append(session.declare_subscriber(keys.cmd_all(run), lockstep.on_cmd))

            def put(msg: RecordedMessage) -> None:
                if lockstep is not None:
                    lockstep.before_put(msg)
                pubs[msg.topic].put(msg.payload)

            def on_put(n: int) -> None:
                bar.update(n, extra=f"pass {stats.passes + 1}")

            while not stop.is_set():
                if not pace(rec.messages(topics=plan.topics), rate, put, stats, stop=stop, on_put=on_put):
                    break
                emit_status(
                    "pass", n=stats.passes, published=stats.published, publish_s=round(stats.publish_s, 6)
                )
                if not getattr(args, "loop", False):
                    break
            bar.update(plan.count, force=True, extra="")
            bar.close()
            if lockstep is not None and lockstep.late:
                say(
                    f"warning: {lockstep.late} detections went out before their drone answered the previous ones"
                )

            # Let answers and data in flight land: wait until the run has been quiet for `settle` s.
            if not stop.is_set() and settle > 0:
                limit = time.monotonic() + settle + SETTLE_MAX_EXTRA
                while not stop.is_set():
                    now = time.monotonic()
                    idle = now - max(quiet.last, stats.last_put or now)
                    if idle >= settle or now >= limit:
                        break
                    time.sleep(min(settle - idle, 0.05))
        except KeyboardInterrupt:
            interrupted = True
        return 130 if interrupted else EXIT_OK
    finally:
        if bar is not None:
            bar.close()
        # Withdraw the world's token first (recorders and agents attached finish), give it time to
        # reach them while we still route, then close.
        with contextlib.suppress(Exception):
            if token is not None:
                token.undeclare()
                time.sleep(TOKEN_GRACE)
        for item in reversed(undeclare):
            with contextlib.suppress(Exception):
                item.undeclare()
        with contextlib.suppress(Exception):
            session.close()
        summary = stats.to_dict(rate)
        emit_status("done", interrupted=interrupted or stop.is_set(), **summary)
        if stats.published:
            speed = f", {summary['speed']}x recorded speed" if summary["speed"] else ""
            say(
                f"published {stats.published} messages on {summary['keys']} keys in {summary['publish_s']:.3f} s "
                f"({stats.passes} pass(es) of {summary['span_s']:.3f} s recorded{speed})"
            )
