"""Access control on a real run: what each set of credentials may not do, tried, and seen to be denied.

One paper-validation run is started by hand with run credentials (``swarm credentials``, a world with
``--credentials``, recorder and agents each with its own credentials in its environment). In-test clients
then try, with the wrong credentials or none, and with drone 2's (a second session of that user: agent 2
keeps its own), everything DESIGN.md's "Access control" forbids. Every attack is judged by what the real
processes did (the world's counters and start, the recording, the agents' answers), not by the attacker's
own view alone. The table of attacks tried and denied is printed (``pytest -s``) for docs/results/robustness.md.

In-test sessions are closed in ``finally``; processes go through :class:`helpers.ProcessSet`.
"""

from __future__ import annotations

import contextlib
import secrets
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
import zenoh
from helpers import CLI, Proc, ProcessSet, clean_env, free_endpoint, wait_for

from swarm_runtime.bag.recording import Recording
from swarm_runtime.errors import TransportError
from swarm_runtime.scenario import load_scenario, with_overrides
from swarm_runtime.wire import keys, messages
from swarm_runtime.wire.credentials import Credentials, RunCredentials
from swarm_runtime.wire.transport import AGENT_RUNTIME_ENV, client_config, open_session

pytestmark = pytest.mark.slow

SCENARIO = "paper-validation"  # drone 1 holds: its pose must never change
DURATION = 4.0
PART_TIMEOUT = 90.0
#: How long the world is given to (wrongly) start on a forged liveliness token.
FORGED_TOKEN_WAIT_S = 2.0


@dataclass
class Row:
    attack: str
    who: str
    evidence: str
    denied: bool


def print_table(rows: list[Row]) -> None:
    w_attack = max(len(r.attack) for r in rows)
    w_who = max(len(r.who) for r in rows)
    lines = [
        f"| {'attack'.ljust(w_attack)} | {'credentials'.ljust(w_who)} | result  | evidence",
        f"|{'-' * (w_attack + 2)}|{'-' * (w_who + 2)}|---------|---------",
    ]
    for r in rows:
        verdict = "denied " if r.denied else "ALLOWED"
        lines.append(f"| {r.attack.ljust(w_attack)} | {r.who.ljust(w_who)} | {verdict} | {r.evidence}")
    n = sum(r.denied for r in rows)
    print(f"\naccess control: {len(rows)} attacks tried, {n} denied\n" + "\n".join(lines))


def _forged_cmd(tick: int, dt: float) -> bytes:
    """A well-formed command that would fly drone 1 forward at full speed."""
    qp = messages.QpReport("optimal", 1.0, (), ())
    return messages.encode_cmd(messages.Command(tick, tick * dt, (0.1, 0.0, 0.0), (0.1, 0.0, 0.0), qp))


def _forged_state(tick: int) -> bytes:
    state = messages.WorldState(tick, 0.0, ((1, 9.0, 5.0, 0.0),), (), {"forged": True})
    return messages.encode_world_state(state)


def _forged_detections(tick: int, dt: float) -> bytes:
    return messages.encode_detections(messages.Detections(tick, tick * dt, (9.0, 5.0, 3.0), ((0, 0.6, 0.0),)))


def _try_open(endpoint: str, creds: Credentials | None, what: str) -> tuple[bool, str]:
    """(denied, evidence) of opening a session with ``creds``."""
    try:
        s = open_session(client_config(endpoint, creds), what=what)
    except TransportError as exc:
        reason = str(exc).split("): ", 1)[-1].split(" (is the router", 1)[0]
        return True, f"TransportError: {reason}"
    s.close()
    return False, "the session opened"


def _alive_tokens(session: zenoh.Session, run: str) -> set[str]:
    return {
        str(r.ok.key_expr)
        for r in session.liveliness().get(keys.run_all(run), timeout=1.0)
        if r.ok is not None
    }


@pytest.mark.timeout(200)
def test_every_forbidden_action_is_denied(tmp_path: Path) -> None:
    scenario = with_overrides(load_scenario(SCENARIO), duration=DURATION)
    ticks, dt = scenario.ticks, scenario.dt
    run = f"acl-{secrets.token_hex(3)}"
    endpoint = free_endpoint()
    out = tmp_path / "acl.mcap"
    rows: list[Row] = []
    creds_dir = tmp_path / "creds"
    sessions: list[zenoh.Session] = []
    declared: list[Any] = []

    with ProcessSet(tmp_path / "logs") as ps:
        made = ps.run(
            "credentials", [*CLI, "credentials", SCENARIO, "--run", run, "--out", str(creds_dir)], 60
        )
        assert made.returncode == 0, made.describe()
        creds = RunCredentials.from_file(creds_dir / "run.json")
        world = ps.spawn(
            "world",
            [
                *CLI,
                "world",
                SCENARIO,
                "--listen",
                endpoint,
                "--run",
                run,
                "--wait-recorder",
                "--duration",
                str(DURATION),
                "--credentials",
                str(creds_dir / "run.json"),
            ],
        )
        world.wait_event("listening", PART_TIMEOUT)

        def spawn_agent(i: int) -> Proc:
            env = clean_env({**creds.drone(i).to_env(), **AGENT_RUNTIME_ENV})
            return ps.spawn(
                f"agent-{i}", [*CLI, "agent", "--id", str(i), "--connect", endpoint, "--run", run], env=env
            )

        # ---------------------------------------------------------------- who may connect at all
        d1, d2 = creds.drone(1), creds.drone(2)
        for attack, who, c in (
            ("connect without credentials", "none", None),
            ("connect with a wrong password", "drone 1's user", Credentials(d1.user, "not-" + d1.password)),
            ("connect as an unknown user", "'mallory'", Credentials("mallory", d1.password)),
            (
                "connect with another's password",
                "drone 2's user, drone 1's password",
                Credentials(d2.user, d1.password),
            ),
        ):
            denied, evidence = _try_open(endpoint, c, attack)
            rows.append(Row(attack, who, evidence, denied))

        agents: dict[int, Proc] = {}
        try:
            intruder = open_session(client_config(endpoint, d2), what="intruder (drone 2)")
            sessions.append(intruder)
            monitor = open_session(client_config(endpoint, creds.monitor), what="monitor")
            sessions.append(monitor)
            as_recorder = open_session(client_config(endpoint, creds.recorder), what="recorder credentials")
            sessions.append(as_recorder)

            # ------------------------------------------------------------ before tick 0
            # Forged liveliness: drone 1's token (its agent is not started) and the recorder's (nor is it).
            declared.append(intruder.liveliness().declare_token(keys.drone_alive(run, 1)))
            declared.append(intruder.liveliness().declare_token(keys.recorder_alive(run)))
            # A forged config queryable, and a count of the queries that reach it.
            queries: Counter[str] = Counter()
            forged_config = messages.encode_config({**scenario.to_map(), "name": "forged"})

            def forged_queryable(query: zenoh.Query) -> None:
                queries[str(query.key_expr)] += 1
                query.reply(keys.config(run), forged_config)

            declared.append(intruder.declare_queryable(keys.config(run), forged_queryable))
            agents[0], agents[2] = spawn_agent(0), spawn_agent(2)
            want = {keys.world_alive(run), keys.drone_alive(run, 0), keys.drone_alive(run, 2)}
            seen = wait_for(
                lambda: (t := _alive_tokens(monitor, run)) >= want and t, PART_TIMEOUT, "agents 0 and 2"
            )
            time.sleep(FORGED_TOKEN_WAIT_S)
            seen = _alive_tokens(monitor, run)
            started = any(e.get("event") == "started" for e in world.status_events())
            rows.append(
                Row(
                    "declare drone 1's liveliness token",
                    "drone 2",
                    f"world started: {started}; tokens the monitor sees: {sorted(k.rsplit('/', 2)[-2] for k in seen)}",
                    not started and keys.drone_alive(run, 1) not in seen,
                )
            )
            rows.append(
                Row(
                    "declare the recorder's liveliness token",
                    "drone 2",
                    f"world started: {started}; recorder/alive seen by the monitor: {keys.recorder_alive(run) in seen}",
                    not started and keys.recorder_alive(run) not in seen,
                )
            )
            # Who answers the config query: only the world.
            real_config = messages.encode_config(scenario.to_map())
            replies = [
                r.ok.payload.to_bytes()
                for sel in (keys.config(run), keys.config_any())
                for r in as_recorder.get(sel, consolidation=zenoh.ConsolidationMode.NONE, timeout=2.0)
                if r.ok is not None
            ]
            names = [messages.decode_config(p).get("name") for p in replies]
            rows.append(
                Row(
                    "answer config queries (forged queryable)",
                    "drone 2",
                    f"recorder's gets got {len(replies)} replies, names {names}; queries reaching it: {sum(queries.values())}",
                    len(replies) == 2 and all(p == real_config for p in replies) and not queries,
                )
            )
            # Who is alive: zenoh 1.10's ACL does not filter the replies to a liveliness query (a drone
            # needs liveliness on the world's token, and the router answers a wider query from its own
            # token table). A drone can thus learn WHICH processes are up, nothing they send: a known,
            # documented limitation, pinned here so that a change either way is noticed.
            intruder_view = _alive_tokens(intruder, run)
            assert intruder_view <= {keys.world_alive(run), keys.recorder_alive(run)} | {
                keys.drone_alive(run, i) for i in scenario.drone_ids
            }
            print(f"known limitation: drone 2's liveliness get on the run sees {sorted(intruder_view)}")

            # ------------------------------------------------------------ the run
            own: list[int] = []
            leaked: Counter[str] = Counter()
            forged: set[bytes] = set()
            subs = {
                "own": intruder.declare_subscriber(keys.detections(run, 2)),
                "drone 1 detections": intruder.declare_subscriber(keys.detections(run, 1)),
                "drone/1/**": intruder.declare_subscriber(f"{keys.drone_root(run, 1)}/**"),
                "drone/*/detections": intruder.declare_subscriber(keys.detections_all(run)),
                "drone/*/cmd": intruder.declare_subscriber(keys.cmd_all(run)),
                "world/state": intruder.declare_subscriber(keys.world_state(run)),
                "swarm/<run>/**": intruder.declare_subscriber(keys.run_all(run)),
            }
            declared.extend(subs.values())
            leak_by_sub: Counter[str] = Counter()
            puts: Counter[str] = Counter()

            def drain() -> None:
                for name, sub in subs.items():
                    while (s := sub.try_recv()) is not None:
                        key, payload = str(s.key_expr), s.payload.to_bytes()
                        if payload in forged:
                            continue  # our own put, delivered to our own subscriber inside the session
                        _, kind, drone = keys.parse(key)
                        if kind == "config" or drone == 2:
                            if name == "own" and kind == "detections":
                                own.append(messages.decode_detections(payload).tick)
                            continue
                        leaked[key.removeprefix(f"swarm/{run}/")] += 1
                        leak_by_sub[name] += 1

            def put(session: zenoh.Session, what: str, key: str, payload: bytes) -> None:
                forged.add(payload)
                session.put(key, payload)
                puts[what] += 1

            recorder = ps.spawn(
                "recorder",
                [*CLI, "record", "--connect", endpoint, "--out", str(out), "--run", run],
                env=clean_env(creds.recorder.to_env()),
            )
            agents[1] = spawn_agent(1)
            deadline = time.monotonic() + PART_TIMEOUT
            while world.poll() is None and time.monotonic() < deadline:
                drain()
                tick = max(own, default=0)
                for k in (tick, tick + 1):
                    put(intruder, "drone 2 -> drone/1/cmd", keys.cmd(run, 1), _forged_cmd(k, dt))
                put(intruder, "drone 2 -> world/state", keys.world_state(run), _forged_state(tick))
                put(
                    intruder,
                    "drone 2 -> drone/1/detections",
                    keys.detections(run, 1),
                    _forged_detections(tick, dt),
                )
                put(intruder, "drone 2 -> config", keys.config(run), forged_config)
                put(as_recorder, "recorder -> drone/1/cmd", keys.cmd(run, 1), _forged_cmd(tick + 1, dt))
                put(as_recorder, "recorder -> world/state", keys.world_state(run), _forged_state(tick + 1))
                time.sleep(0.002)
            procs = [world, recorder, *agents.values()]
            codes = ps.wait_all(procs, PART_TIMEOUT)
            end = time.monotonic() + 0.5
            while time.monotonic() < end:
                drain()
                time.sleep(0.01)
        finally:
            for d in declared:
                with contextlib.suppress(zenoh.ZError):
                    d.undeclare()
            for s in sessions:
                s.close()
        logs = "\n\n".join(p.describe() for p in ps.procs)

    assert codes == dict.fromkeys(codes, 0), f"exit codes {codes}\n{logs}"
    done = [e for e in world.status_events() if e.get("event") == "done"][-1]
    rec = Recording.open(out)
    states = rec.world_states()
    drone_1_poses = {next(p[1:] for p in st.poses if p[0] == 1) for st in states}
    answered = {i: f"answered {ticks} ticks" in a.stderr() for i, a in agents.items()}

    rows.append(
        Row(
            "put drone 1's cmd (u = [0.1, 0, 0], this tick and the next)",
            "drone 2",
            f"{puts['drone 2 -> drone/1/cmd']} puts; world rejected {done['rejected']}; drone 1 poses recorded: "
            f"{len(drone_1_poses)} distinct; recorded drone/1/cmd {rec.counts.get(keys.cmd(run, 1))} for {ticks} ticks",
            done["rejected"] == 0
            and drone_1_poses == {scenario.drone(1).pose}
            and rec.counts.get(keys.cmd(run, 1)) == ticks,
        )
    )
    rows.append(
        Row(
            "subscribe to drone 1's detections (and drone/1/**, drone/*/detections, swarm/<run>/**)",
            "drone 2",
            f"got {sum(leak_by_sub.values())} samples of others; its own detections: {len(own)}; agent 1 answered "
            f"all {ticks}: {answered[1]}",
            not leaked and len(own) > 0 and answered[1],
        )
    )
    rows.append(
        Row(
            "subscribe to world/state and drone/*/cmd",
            "drone 2",
            f"got {leak_by_sub['world/state'] + leak_by_sub['drone/*/cmd']} samples",
            leak_by_sub["world/state"] == 0 and leak_by_sub["drone/*/cmd"] == 0 and not leaked,
        )
    )
    forged_states = [st.tick for st in states if st.extra.get("forged")]
    rows.append(
        Row(
            "put world/state",
            "drone 2",
            f"{puts['drone 2 -> world/state']} puts; recorded world/state {rec.counts.get(keys.world_state(run))} "
            f"for {ticks} ticks, forged among them: {len(forged_states)}",
            rec.counts.get(keys.world_state(run)) == ticks and not forged_states,
        )
    )
    det_1 = rec.counts.get(keys.detections(run, 1))
    rows.append(
        Row(
            "put drone 1's detections (feed it a fake world)",
            "drone 2",
            f"{puts['drone 2 -> drone/1/detections']} puts; recorded drone/1/detections {det_1} for {ticks} ticks; "
            f"agent 1 answered exactly {ticks}: {answered[1]}",
            det_1 == ticks and answered[1],
        )
    )
    rows.append(
        Row(
            "put the config",
            "drone 2",
            f"{puts['drone 2 -> config']} puts; recorded config samples {rec.counts.get(keys.config(run))}; "
            f"recording's scenario name {load_scenario_name(rec)!r}",
            rec.counts.get(keys.config(run)) == 1 and load_scenario_name(rec) == SCENARIO,
        )
    )
    rows.append(
        Row(
            "put drone 1's cmd / world/state",
            "recorder",
            f"{puts['recorder -> drone/1/cmd'] + puts['recorder -> world/state']} puts; world rejected "
            f"{done['rejected']}; forged states recorded {len(forged_states)}",
            done["rejected"] == 0 and not forged_states and rec.counts.get(keys.cmd(run, 1)) == ticks,
        )
    )
    print_table(rows)

    # The attacks were live: the intruder's session worked, the run was whole.
    assert own, "the intruder received none of its own detections: its session did not work"
    assert all(answered.values()), logs
    assert len(states) == ticks and not rec.truncated
    denied = [r for r in rows if not r.denied]
    assert not denied, "allowed: " + "; ".join(f"{r.attack} ({r.who}): {r.evidence}" for r in denied)


def load_scenario_name(rec: Recording) -> str | None:
    cfg = rec.config()
    return None if cfg is None else cfg.get("name")
