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
"""

from __future__ import annotations

import argparse
import contextlib
import fnmatch
import json
import math
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from swarm_runtime.bag.recording import RecordedMessage, Recording
from swarm_runtime.errors import DecodeError, RecordingError, ScenarioError, SwarmError, TransportError
from swarm_runtime.process import emit_status
from swarm_runtime.wire import keys, messages

__all__ = [
    "ReplayPlan",
    "ReplayStats",
    "add_arguments",
    "build_parser",
    "cmd_replay",
    "main",
    "pace",
    "plan_replay",
]

EXIT_OK, EXIT_FAIL, EXIT_USAGE = 0, 1, 2

#: Defaults of the options ``swarm replay`` may not expose (cmd_replay reads them with getattr).
DEFAULT_START_DELAY = 1.0
DEFAULT_WAIT_TIMEOUT = 10.0
DEFAULT_SETTLE = 0.5
#: Bound on the end-of-replay wait for quiet traffic, beyond ``settle``, s.
SETTLE_MAX_EXTRA = 10.0
#: After withdrawing the world's token, keep the session (maybe the router) up this long, s.
TOKEN_GRACE = 0.3
#: Floor of the start delay: time for our own declarations to reach the clients, s.
MIN_START_DELAY = 0.05
#: Deadlines closer than this are not slept for (a sleep costs about as much), s.
MIN_SLEEP = 100e-6


def _say(msg: str) -> None:
    print(f"swarm replay: {msg}", file=sys.stderr, flush=True)


def _err(msg: str) -> None:
    print(f"swarm: {msg}", file=sys.stderr, flush=True)


# ------------------------------------------------------------------------------------------------- plan


def _is_token_key(topic: str) -> bool:
    try:
        _, kind, _ = keys.parse(topic)
    except ValueError:
        return False
    return kind.endswith("alive")


@dataclass(frozen=True)
class ReplayPlan:
    """What a replay of one recording publishes.

    Attributes
    ----------
    path : Path
        The recording.
    run : str
        Its run id (the keys are replayed as recorded, so the run keeps its id).
    topics : tuple of str
        The keys replayed (selected by the patterns, liveliness channels left out), sorted.
    skipped_tokens : tuple of str
        Liveliness channels of the recording (never replayed).
    count : int
        Messages per pass.
    config_payload : bytes
        What the config queryable answers.
    drones : tuple of int
        The recorded scenario's drone ids.
    """

    path: Path
    run: str
    topics: tuple[str, ...]
    skipped_tokens: tuple[str, ...]
    count: int
    config_payload: bytes
    drones: tuple[int, ...]

    def detection_drones(self) -> tuple[int, ...]:
        """Drones whose detections are replayed."""
        out = []
        for topic in self.topics:
            with contextlib.suppress(ValueError):
                _, kind, drone = keys.parse(topic)
                if kind == "detections" and drone is not None:
                    out.append(drone)
        return tuple(sorted(out))


def plan_replay(rec: Recording, patterns: Iterable[str] | None = None) -> ReplayPlan:
    """Choose what to replay from ``rec``.

    Parameters
    ----------
    rec : Recording
        An open recording.
    patterns : iterable of str, optional
        Glob patterns (:func:`fnmatch.fnmatchcase` on the full key, so ``*`` also matches ``/``); a key
        is replayed if it matches any. None: every key.

    Raises
    ------
    RecordingError
        If the recording has no swarm run, nothing matches, or it holds no usable config or scenario.
    """
    run = rec.run_id
    if run is None:
        raise RecordingError(f"{rec.path}: no swarm/<run>/... topic in this recording: nothing to replay")
    counts = rec.counts
    tokens = tuple(sorted(t for t in counts if _is_token_key(t)))
    data = sorted(t for t in counts if t not in tokens and counts[t] > 0)
    pats = list(patterns) if patterns is not None else None
    selected = data if pats is None else [t for t in data if any(fnmatch.fnmatchcase(t, p) for p in pats)]
    if not selected:
        shown = ", ".join(data[:8]) + (", ..." if len(data) > 8 else "")
        what = f"no key matches {' '.join(pats)}" if pats is not None else "no data message"
        raise RecordingError(f"{rec.path}: {what} (its keys: {shown or 'none'})")
    config_payload, drones = _config_of(rec, run)
    return ReplayPlan(
        path=rec.path,
        run=run,
        topics=tuple(selected),
        skipped_tokens=tokens,
        count=sum(counts[t] for t in selected),
        config_payload=config_payload,
        drones=drones,
    )


def _config_of(rec: Recording, run: str) -> tuple[bytes, tuple[int, ...]]:
    """The config payload to serve (the recorded message if it is a valid scenario, else the scenario)."""
    from swarm_runtime.scenario import (  # imports the solver stack: only when needed
        scenario_from_map,
        scenario_from_toml,
    )

    for msg in rec.messages(topics=[keys.config(run)]):
        try:
            scenario = scenario_from_map(messages.decode_config(msg.payload), source="<recorded config>")
        except (DecodeError, ScenarioError):
            break
        return bytes(msg.payload), scenario.drone_ids
    if rec.scenario_toml is None:
        raise RecordingError(
            f"{rec.path}: neither a config message nor a scenario: cannot serve the run's config"
        )
    try:
        scenario = scenario_from_toml(rec.scenario_toml, source="<recording>")
    except ScenarioError as exc:
        raise RecordingError(f"{rec.path}: the recorded scenario is invalid: {exc}") from exc
    return messages.encode_config(scenario.to_map()), scenario.drone_ids


# ------------------------------------------------------------------------------------------------ pacing


@dataclass
class ReplayStats:
    """What a replay did.

    Attributes
    ----------
    published : int
        Messages put, all passes.
    passes : int
        Complete passes over the file.
    span_ns : int
        Log-time span of one pass (first to last replayed message), ns.
    first_put, last_put : float or None
        ``time.monotonic()`` of the first and last put.
    behind_max_s : float
        Largest lateness of a put against its deadline, s (large at high rates: no time to sleep).
    """

    published: int = 0
    passes: int = 0
    span_ns: int = 0
    first_put: float | None = None
    last_put: float | None = None
    behind_max_s: float = 0.0
    per_key: dict[str, int] = field(default_factory=dict)

    @property
    def publish_s(self) -> float:
        """Wall time from the first put to the last, s."""
        if self.first_put is None or self.last_put is None:
            return 0.0
        return self.last_put - self.first_put

    def to_dict(self, rate: float) -> dict[str, Any]:
        span_s = self.span_ns / 1e9
        pub = self.publish_s
        return {
            "published": self.published,
            "passes": self.passes,
            "keys": len(self.per_key),
            "span_s": round(span_s, 6),
            "publish_s": round(pub, 6),
            "rate": rate,
            "speed": round(self.passes * span_s / pub, 3) if pub > 0 and self.passes else None,
            "behind_max_s": round(self.behind_max_s, 6),
        }


def pace(
    msgs: Iterable[RecordedMessage],
    rate: float,
    put: Callable[[RecordedMessage], None],
    stats: ReplayStats,
    *,
    stop: threading.Event | None = None,
    clock: Callable[[], float] = time.monotonic,
    sleep: Callable[[float], None] = time.sleep,
    on_put: Callable[[int], None] | None = None,
) -> bool:
    """One pass: call ``put`` for each message at its recorded offset divided by ``rate``.

    Deadlines are absolute (``pass start + offset / rate``): a late message is put at once and the ones
    after it are not shifted, so lateness never accumulates.

    Returns
    -------
    bool
        True if the pass completed, False if ``stop`` was set.
    """
    start = None
    base = 0
    last_log = 0
    for n, msg in enumerate(msgs, start=1):
        if stop is not None and stop.is_set():
            return False
        if start is None:
            start = clock()
            base = msg.log_time_ns
        deadline = start + (msg.log_time_ns - base) / 1e9 / rate
        ahead = deadline - clock()
        if ahead > MIN_SLEEP:
            sleep(ahead)
        now = clock()
        put(msg)
        if stats.first_put is None:
            stats.first_put = now
        stats.last_put = now
        stats.behind_max_s = max(stats.behind_max_s, now - deadline)
        stats.published += 1
        stats.per_key[msg.topic] = stats.per_key.get(msg.topic, 0) + 1
        last_log = msg.log_time_ns
        if on_put is not None:
            on_put(n)
    stats.span_ns = max(stats.span_ns, last_log - base)
    stats.passes += 1
    return True


# ------------------------------------------------------------------------------------------------ zenoh


class _Quiet:
    """Time of the last sample seen from elsewhere on the run (agents answering, ...)."""

    def __init__(self) -> None:
        self.last = time.monotonic()

    def on_sample(self, _sample: Any) -> None:
        self.last = time.monotonic()


class _Answers:
    """Lockstep re-driving: the newest tick each drone has answered (from its cmd messages)."""

    def __init__(self) -> None:
        self.answered: dict[int, int] = {}
        self.sent: dict[int, int] = {}
        self.cond = threading.Condition()

    def on_cmd(self, sample: Any) -> None:
        try:
            _, kind, drone = keys.parse(str(sample.key_expr))
            tick = messages.decode_cmd(sample.payload.to_bytes()).tick
        except (ValueError, DecodeError):
            return
        if kind != "cmd" or drone is None:
            return
        with self.cond:
            self.answered[drone] = max(tick, self.answered.get(drone, -1))
            self.cond.notify_all()

    def before_detections(self, drone: int, tick: int, timeout: float, stop: threading.Event) -> bool:
        """Wait (bounded) until ``drone`` answered the last detections sent to it; False on time-out."""
        deadline = time.monotonic() + timeout
        with self.cond:
            last = self.sent.get(drone)
            while last is not None and self.answered.get(drone, -1) < last and not stop.is_set():
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self.cond.wait(min(left, 0.1))
            self.sent[drone] = tick
        return True


class _Tokens:
    """Liveliness tokens present under a key expression (followed with history)."""

    def __init__(self) -> None:
        self.present: set[str] = set()
        self.cond = threading.Condition()

    def on_sample(self, sample: Any) -> None:
        import zenoh

        key = str(sample.key_expr)
        with self.cond:
            if sample.kind == zenoh.SampleKind.PUT:
                self.present.add(key)
            else:
                self.present.discard(key)
            self.cond.notify_all()


def _load_client_credentials(path: str | None):
    from swarm_runtime.wire import credentials, discovery

    if path:
        try:
            data = json.loads(Path(path).read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise TransportError(f"credentials file {path}: {exc}") from exc
        if isinstance(data, dict) and "world" in data and "user" not in data:
            # A run credentials file: the replay stands in for the world.
            try:
                return credentials.Credentials.from_dict(data["world"])
            except (ValueError, TypeError) as exc:
                raise TransportError(f"credentials file {path}: {exc}") from exc
    return discovery.load_credentials(path)


def _open_session(args: argparse.Namespace, run: str):
    """The replay's session: a client of ``--connect``, or the router at ``--listen``."""
    from swarm_runtime.wire import credentials, discovery, transport

    creds_path = getattr(args, "credentials", None)
    if args.listen:
        run_creds = None
        if creds_path:
            run_creds = credentials.RunCredentials.from_file(creds_path)
            if run_creds.run != run:
                raise TransportError(
                    f"credentials file {creds_path} is for run {run_creds.run!r}, the recording's run is {run!r}"
                )
        else:
            _say(f"warning: serving an OPEN router at {args.listen} (no --credentials): anyone may connect")
        return transport.open_session(transport.router_config(args.listen, run_creds), what="replay")
    creds = _load_client_credentials(creds_path)
    timeout = float(getattr(args, "wait_timeout", DEFAULT_WAIT_TIMEOUT))
    return discovery.connect(args.connect, creds, what="replay", timeout=max(timeout, 1.0))


def _wait_matching(pubs: dict[str, Any], timeout: float, stop: threading.Event) -> list[str]:
    """Wait until every publisher has a matching subscriber; return the keys still without one."""
    t0 = time.monotonic()
    told = False
    while True:
        missing = [k for k, p in pubs.items() if not p.matching_status.matching]
        if not missing or stop.is_set():
            return missing
        waited = time.monotonic() - t0
        if waited >= timeout:
            return missing
        if not told and waited > 0.5:
            told = True
            _say(f"waiting up to {timeout:g} s for subscribers on {len(missing)} key(s)")
        time.sleep(0.01)


def _wait_tokens(tokens: _Tokens, wanted: set[str], timeout: float, stop: threading.Event) -> set[str]:
    """Wait until every key of ``wanted`` holds a liveliness token; return those still missing."""
    deadline = time.monotonic() + timeout
    with tokens.cond:
        while True:
            missing = wanted - tokens.present
            left = deadline - time.monotonic()
            if not missing or left <= 0 or stop.is_set():
                return missing
            tokens.cond.wait(timeout=min(0.2, left))


class _Bar:
    """A rich progress bar on stderr, only when stderr is a terminal."""

    def __init__(self, total: int, label: str) -> None:
        self.progress = None
        self.task = None
        self.total = total
        self._next = 0.0
        if sys.stderr.isatty():
            from rich.console import Console
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

            self.progress = Progress(
                TextColumn("[bold]{task.description}"),
                BarColumn(),
                MofNCompleteColumn(),
                TextColumn("{task.fields[extra]}"),
                TimeElapsedColumn(),
                console=Console(stderr=True, highlight=False),
                transient=True,
            )
            self.task = self.progress.add_task(label, total=total, extra="")
            self.progress.start()

    def update(self, done: int, extra: str = "", force: bool = False) -> None:
        if self.progress is None:
            return
        now = time.monotonic()
        if force or now >= self._next:
            self._next = now + 0.1
            self.progress.update(self.task, completed=done, extra=extra)

    def close(self) -> None:
        if self.progress is not None:
            self.progress.stop()
            self.progress = None


@contextlib.contextmanager
def _interrupts(stop: threading.Event) -> Iterator[None]:
    """SIGINT/SIGTERM set ``stop`` and raise KeyboardInterrupt once (later ones only set ``stop``)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    fired = {"n": 0}

    def handler(signum: int, _frame: Any) -> None:
        fired["n"] += 1
        stop.set()
        if fired["n"] == 1:
            raise KeyboardInterrupt

    old = {sig: signal.signal(sig, handler) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for sig, h in old.items():
            signal.signal(sig, h)


def _replay(args: argparse.Namespace, plan: ReplayPlan, rec: Recording, stop: threading.Event) -> int:
    import zenoh

    from swarm_runtime.wire import transport

    rate = float(args.rate)
    start_delay = float(getattr(args, "start_delay", DEFAULT_START_DELAY))
    wait_timeout = float(getattr(args, "wait_timeout", DEFAULT_WAIT_TIMEOUT))
    settle = float(getattr(args, "settle", DEFAULT_SETTLE))
    run = plan.run
    stats = ReplayStats()
    interrupted = False
    session = _open_session(args, run)
    token = None
    undeclare: list[Any] = []
    bar: _Bar | None = None
    try:
        config_payload = plan.config_payload

        def on_query(query: zenoh.Query) -> None:
            query.reply(keys.config(run), config_payload)

        undeclare.append(session.declare_queryable(keys.config(run), on_query))
        pubs = {topic: transport.block_publisher(session, topic) for topic in plan.topics}
        undeclare.extend(pubs.values())
        tokens = _Tokens()
        undeclare.append(
            session.liveliness().declare_subscriber(keys.run_all(run), tokens.on_sample, history=True)
        )
        token = session.liveliness().declare_token(keys.world_alive(run))
        where = f"listening on {args.listen}" if args.listen else f"connected to {args.connect}"
        emit_status(
            "listening", run=run, keys=len(pubs), messages=plan.count, endpoint=args.listen or args.connect
        )
        _say(f"run {run}: {plan.count} messages on {len(pubs)} keys, rate {rate:g}, {where}")

        try:
            # Who must be there before the first message.
            wanted: set[str] = set()
            if getattr(args, "wait_agents", False):
                wanted |= {keys.drone_alive(run, i) for i in (plan.detection_drones() or plan.drones)}
            if getattr(args, "wait_recorder", False):
                wanted.add(keys.recorder_alive(run))
            t_wait = time.monotonic()
            if wanted:
                missing_tokens = _wait_tokens(tokens, wanted, wait_timeout, stop)
                if missing_tokens and not stop.is_set():
                    _err(
                        f"replay: gave up after {wait_timeout:g} s waiting for {', '.join(sorted(missing_tokens))}"
                    )
                    return EXIT_FAIL
            left = max(0.0, wait_timeout - (time.monotonic() - t_wait))
            missing = _wait_matching(pubs, left, stop)
            if missing and not stop.is_set():
                shown = ", ".join(missing[:4]) + (", ..." if len(missing) > 4 else "")
                _say(
                    f"warning: no subscriber for {len(missing)} key(s) after {wait_timeout:g} s ({shown}); replaying anyway"
                )

            # As the world does, subscribe to the agents' commands on keys.cmd_all: behind an access-
            # controlled router an agent's publisher learns only of such a subscriber, and sends only
            # then (see transport). With run/** (other traffic), these feed the end-of-replay quiet
            # wait. Declared only now: a local subscriber counts as a match for our own publishers.
            quiet = _Quiet()
            for expr in (keys.cmd_all(run), keys.run_all(run)):
                undeclare.append(
                    session.declare_subscriber(expr, quiet.on_sample, allowed_origin=zenoh.Locality.REMOTE)
                )
            # Let late subscribers attach (and the declarations above reach the agents).
            if not stop.is_set():
                time.sleep(max(start_delay, MIN_START_DELAY))

            emit_status("started", run=run)
            bar = _Bar(plan.count, f"replay x{rate:g}")

            answers = _Answers() if getattr(args, "lockstep", False) else None
            if answers is not None:
                undeclare.append(session.declare_subscriber(keys.cmd_all(run), answers.on_cmd))
            late_answers = [0]

            def put(msg: RecordedMessage) -> None:
                if answers is not None and msg.kind == "detections":
                    # Lockstep: a drone gets tick k's detections once it has answered tick k-1's, as
                    # under a lockstep world (agents answer the newest detections they hold).
                    try:
                        drone = keys.parse(msg.topic)[2]
                        tick = messages.decode_detections(msg.payload).tick
                    except (ValueError, DecodeError):
                        drone = None  # a recorded payload that never decoded: replayed as it was
                    if drone is not None and not answers.before_detections(
                        drone, tick, args.answer_timeout, stop
                    ):
                        late_answers[0] += 1
                pubs[msg.topic].put(msg.payload)

            def on_put(n: int) -> None:
                bar.update(n, f"pass {stats.passes + 1}")

            while not stop.is_set():
                if not pace(rec.messages(topics=plan.topics), rate, put, stats, stop=stop, on_put=on_put):
                    break
                emit_status(
                    "pass", n=stats.passes, published=stats.published, publish_s=round(stats.publish_s, 6)
                )
                if not getattr(args, "loop", False):
                    break
            bar.update(plan.count, force=True)
            bar.close()
            if late_answers[0]:
                _say(
                    f"warning: {late_answers[0]} detections went out before their drone answered the previous ones"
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
            _say(
                f"published {stats.published} messages on {summary['keys']} keys in {summary['publish_s']:.3f} s "
                f"({stats.passes} pass(es) of {summary['span_s']:.3f} s recorded{speed})"
            )


# ---------------------------------------------------------------------------------------------- the verb


def cmd_replay(args: argparse.Namespace) -> int:
    """``swarm replay FILE``: 0 done, 1 a runtime failure, 2 bad input, 130 interrupted."""
    path = str(args.file)
    rate = float(args.rate)
    if not (rate > 0 and math.isfinite(rate)):
        _err(f"--rate must be a finite number > 0, got {args.rate!r}")
        return EXIT_USAGE
    for name in ("start_delay", "wait_timeout", "settle"):
        value = getattr(args, name, None)
        if value is not None and not (float(value) >= 0 and math.isfinite(float(value))):
            _err(f"--{name.replace('_', '-')} must be a finite number >= 0, got {value!r}")
            return EXIT_USAGE
    if bool(args.connect) == bool(args.listen):
        _err(
            "replay: give exactly one of --connect ENDPOINT (a router to publish to) or --listen ENDPOINT (serve one)"
        )
        return EXIT_USAGE
    try:
        rec = Recording.open(path)
        plan = plan_replay(rec, args.topics)
    except RecordingError as exc:
        _err(str(exc) if path in str(exc) else f"{path}: {exc}")
        return EXIT_USAGE
    if rec.truncated:
        _say(f"warning: {path} is truncated: replaying its readable part")
    stop = threading.Event()
    try:
        with _interrupts(stop):
            return _replay(args, plan, rec, stop)
    except KeyboardInterrupt:
        return 130
    except TransportError as exc:
        _err(str(exc))
        return EXIT_FAIL
    except SwarmError as exc:
        _err(f"replay failed: {exc}")
        return EXIT_FAIL


def add_arguments(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Add every ``swarm replay`` option to ``p`` (for ``cli.py`` to adopt the full set)."""
    p.add_argument("file", help="the recording (MCAP)")
    p.add_argument(
        "--rate",
        type=float,
        default=1.0,
        help="speed factor (10 = ten times faster; 1000: as fast as possible)",
    )
    p.add_argument("--connect", help="router endpoint to publish to")
    p.add_argument("--listen", help="serve as the run's router at this endpoint instead")
    p.add_argument("--topics", nargs="+", metavar="PATTERN", help="only keys matching these glob patterns")
    p.add_argument("--loop", action="store_true", help="start over at the end, until Ctrl-C")
    p.add_argument("--credentials", help="credentials file (default: $SWARM_ZENOH_USER/PASSWORD)")
    p.add_argument(
        "--start-delay",
        type=float,
        default=DEFAULT_START_DELAY,
        help=f"seconds to wait after subscribers matched, before the first message (default {DEFAULT_START_DELAY:g})",
    )
    p.add_argument(
        "--wait-timeout",
        type=float,
        default=DEFAULT_WAIT_TIMEOUT,
        help=f"bound on the wait for subscribers / tokens, s (default {DEFAULT_WAIT_TIMEOUT:g})",
    )
    p.add_argument(
        "--wait-agents",
        action="store_true",
        help="first wait for the agents (liveliness) of every drone whose detections are replayed",
    )
    p.add_argument("--wait-recorder", action="store_true", help="first wait for a recorder (liveliness)")
    p.add_argument(
        "--lockstep",
        action="store_true",
        help="re-driving agents: send a drone its next detections only once it answered the last ones",
    )
    p.add_argument(
        "--answer-timeout",
        type=float,
        default=2.0,
        help="with --lockstep: how long to wait for a drone's answer before going on, s (default 2)",
    )
    p.add_argument(
        "--settle",
        type=float,
        default=DEFAULT_SETTLE,
        help=f"at the end, wait until the run is quiet this long before withdrawing the world (default {DEFAULT_SETTLE:g})",
    )
    return p


def build_parser() -> argparse.ArgumentParser:
    return add_arguments(
        argparse.ArgumentParser(prog="swarm replay", description="Publish a recording back onto Zenoh.")
    )


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``python -m swarm_runtime.bag.replay`` (every option, including those ``swarm replay`` may lack)."""
    return cmd_replay(build_parser().parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(main())
