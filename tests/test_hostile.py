"""Hostile input on a live swarm, and broken scenario files through ``swarm run``.

A run is started by hand the way a multi-host deployment starts it (``swarm credentials``, then a world
with ``--credentials``, the recorder and one agent per drone, each with its own credentials in its
environment). While it runs, in-test Zenoh clients that hold real credentials flood two live keys with
garbage: drone 1's credentials flood ``drone/1/cmd`` (the world's input), the world's credentials flood
``drone/0/detections`` (agent 0's input). The run must finish as if nothing happened: exit 0, the CBF's
guarantees intact, every garbage command counted by the world and none of it integrated, the agents
answering every tick and logging the rejections a few times, not once per payload.

Every process goes through :class:`helpers.ProcessSet` (bounded waits, stopped by PID); every in-test
session is closed in ``finally``.
"""

from __future__ import annotations

import contextlib
import json
import math
import random
import re
import secrets
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import msgpack
import pytest
import zenoh
from helpers import CLI, Proc, ProcessSet, clean_env, free_endpoint, per_tick_counts

from swarm_runtime.bag.metrics import compute
from swarm_runtime.bag.recording import Recording
from swarm_runtime.scenario import Scenario, load_scenario, with_overrides
from swarm_runtime.wire import keys, messages
from swarm_runtime.wire.credentials import Credentials
from swarm_runtime.wire.transport import AGENT_RUNTIME_ENV, client_config, open_session

pytestmark = pytest.mark.slow

#: The hostile run (lockstep paper-coverage, 300 ticks).
HOSTILE_DURATION = 6.0
#: Bound on any by-hand process exiting by itself.
PART_TIMEOUT = 90.0
#: The flood stops once the world has played this fraction of the run: what it sent is then surely
#: processed long before the world's final count.
FLOOD_UNTIL = 0.8
#: Garbage per burst on drone/1/cmd (and half as many on drone/0/detections), and the pause between bursts.
BURST = 40
PAUSE_S = 0.002
#: At most this many payloads above 1 MiB per key (they are also recorded).
MAX_BIG = 2
#: A rejection log line per key at most every 10 s: a run of a few seconds logs a handful at most.
MAX_REJECT_LINES = 4

_REJECT_LINE = "dropped a sample on"


# ------------------------------------------------------------------------------------------ garbage


def _valid_cmd(tick: int) -> dict[str, Any]:
    return {
        "tick": tick,
        "t": tick * 0.02,
        "u": [0.0, 0.0, 0.0],
        "u_des": [0.0, 0.0, 0.0],
        "qp": {"status": "optimal", "solve_us": 1.0, "used": [1], "h": [[1, 1.0, 1.0, 1.0]]},
    }


def _valid_detections(tick: int) -> dict[str, Any]:
    return {
        "tick": tick,
        "t": tick * 0.02,
        "pose": [5.0, 3.8, -1.57],
        "neighbors": [[1, 1.0, 0.3], [2, 1.0, -0.3]],
    }


def _set(obj: dict[str, Any], path: str, value: Any) -> dict[str, Any]:
    """``obj`` with the field at dotted ``path`` (``qp.status``, ``u[1]``) replaced; ``...`` deletes it."""
    head, _, rest = path.partition(".")
    name, _, index = head.partition("[")
    if rest:
        obj[name] = _set(dict(obj[name]), rest, value)
    elif index:
        items = list(obj[name])
        items[int(index.rstrip("]"))] = value
        obj[name] = items
    elif value is ...:
        del obj[name]
    else:
        obj[name] = value
    return obj


def _deep(depth: int) -> Any:
    x: Any = []
    for _ in range(depth):
        x = [x]
    return x


NAN, INF = float("nan"), float("inf")


@dataclass
class Garbage:
    """An endless, seeded stream of payloads that a correct receiver of ``kind`` must reject (every one).

    ``ticks`` is the run's tick count: a well-formed message stamped with a tick at or beyond it is from
    the future for the world, whatever its current tick. For ``detections`` the stream holds only payloads
    that do not decode (a decodable detections message from the future would make agent 0 answer it, and
    the world then reject that answer: a different count).
    """

    kind: str
    ticks: int
    seed: int = 0
    sent: Counter[str] = field(default_factory=Counter)
    big: int = 0

    def __post_init__(self) -> None:
        self.rng = random.Random(self.seed)
        base = _valid_cmd if self.kind == "cmd" else _valid_detections
        self.base: Callable[[int], dict[str, Any]] = base
        fields = ["tick", "t", "u", "u_des", "qp", "qp.status", "qp.solve_us", "qp.used", "qp.h"]
        if self.kind == "detections":
            fields = ["tick", "t", "pose", "neighbors"]
        self.required = fields
        self.wrong_types: list[tuple[str, Any]] = [
            ("tick", "7"),
            ("tick", 7.0),
            ("tick", True),
            ("tick", None),
            ("t", "now"),
            ("t", [0.0]),
            ("t", False),
        ]
        self.non_finite: list[str] = ["t"]
        if self.kind == "cmd":
            self.wrong_types += [
                ("u", "abc"),
                ("u", {"vx": 0.1}),
                ("u", [0.1, 0.0]),
                ("u", [0.1, 0.0, 0.0, 0.0]),
                ("u", ["a", "b", "c"]),
                ("u", [True, 0.0, 0.0]),
                ("u", b"\x00" * 24),
                ("u_des", None),
                ("qp", []),
                ("qp", "optimal"),
                ("qp.status", 1),
                ("qp.status", "boom"),
                ("qp.solve_us", "fast"),
                ("qp.used", "1"),
                ("qp.used", [-1]),
                ("qp.used", [1.5]),
                ("qp.h", [[1, 2.0]]),
                ("qp.h", [["a", 1.0, 2.0, 3.0]]),
            ]
            self.non_finite += ["u[0]", "u[1]", "u[2]", "u_des[0]", "u_des[2]", "qp.solve_us"]
        else:
            self.wrong_types += [
                ("pose", "here"),
                ("pose", [1.0, 2.0]),
                ("pose", [1.0, "y", 0.0]),
                ("neighbors", {"1": [1.0, 0.0]}),
                ("neighbors", [[1, 2.0]]),
                ("neighbors", [["a", 1.0, 0.3]]),
                ("neighbors", [[-1, 1.0, 0.3]]),
                ("neighbors", [[1.5, 1.0, 0.3]]),
            ]
            self.non_finite += ["pose[0]", "pose[1]", "pose[2]"]
        self.makers: list[tuple[str, Callable[[], bytes]]] = [
            ("random bytes", self._random_bytes),
            ("not a map", self._not_a_map),
            ("missing field", self._missing_field),
            ("wrong type", self._wrong_type),
            ("NaN/inf", self._non_finite),
            ("negative tick", self._negative_tick),
            ("tick out of range", self._tick_out_of_range),
            ("only unknown fields", self._only_unknown_fields),
        ]
        if self.kind == "cmd":
            self.makers += [
                ("tick from the future", self._future_tick),
                ("unknown fields, future tick", self._unknown_fields_future),
            ]

    def _tick(self) -> int:
        return self.rng.randrange(self.ticks)

    def _pack(self, obj: Any) -> bytes:
        return msgpack.packb(obj, use_bin_type=True)

    def _random_bytes(self) -> bytes:
        return self.rng.randbytes(self.rng.randint(0, 96))

    def _not_a_map(self) -> bytes:
        return self._pack(
            self.rng.choice([0, -1, 1.5, "cmd", None, True, [1, 2, 3], b"\x00\x01", [self.base(1)]])
        )

    def _missing_field(self) -> bytes:
        return self._pack(_set(self.base(self._tick()), self.rng.choice(self.required), ...))

    def _wrong_type(self) -> bytes:
        path, value = self.rng.choice(self.wrong_types)
        return self._pack(_set(self.base(self._tick()), path, value))

    def _non_finite(self) -> bytes:
        path = self.rng.choice(self.non_finite)
        return self._pack(_set(self.base(self._tick()), path, self.rng.choice([NAN, INF, -INF])))

    def _negative_tick(self) -> bytes:
        if self.rng.random() < 0.25:
            return self._pack(_set(self.base(self._tick()), "t", -0.02))
        return self._pack(_set(self.base(0), "tick", self.rng.choice([-1, -2, -(2**31), -(2**63)])))

    def _tick_out_of_range(self) -> bytes:
        return self._pack(_set(self.base(0), "tick", self.rng.choice([2**62 + 1, 2**63, 2**64 - 1])))

    def _only_unknown_fields(self) -> bytes:
        return self._pack({"evil": 1, "__class__": "os.system", 7: [1, 2], "payload": b"\xff" * 16})

    def _future_tick(self) -> bytes:
        return self._pack(_set(self.base(0), "tick", self.ticks + self.rng.randrange(10**6)))

    def _unknown_fields_future(self) -> bytes:
        obj = _set(self.base(0), "tick", self.ticks + self.rng.randrange(10**6))
        obj.update({"evil": _deep(200), "u_override": [1e300, 0.0, 0.0], 42: "int key", "blob": b"\x00" * 64})
        return self._pack(obj)

    def _huge(self) -> tuple[str, bytes]:
        """A rare big one: lists and maps over the decoder's limits, deep nesting, an oversized payload."""
        variants: list[tuple[str, Callable[[], bytes]]] = [
            ("huge array", lambda: self._pack({"tick": 0, "t": 0.0, "items": list(range(20_000))})),
            ("deep nesting", lambda: b"\x91" * 100_000 + b"\xc0"),
            ("huge map", lambda: self._pack({f"k{i}": i for i in range(5_000)})),
        ]
        if self.kind == "cmd":
            variants += [
                ("huge array", lambda: self._pack(_set(self.base(self._tick()), "u", [0.0] * 20_000))),
                (
                    "huge array",
                    lambda: self._pack(_set(self.base(self._tick()), "qp.used", list(range(5_000)))),
                ),
                (
                    "huge array",
                    lambda: self._pack(_set(self.base(self._tick()), "qp.h", [[1, 1.0, 1.0, 1.0]] * 5_000)),
                ),
            ]
        else:
            variants += [
                (
                    "huge array",
                    lambda: self._pack(_set(self.base(self._tick()), "neighbors", [[1, 1.0, 0.0]] * 5_000)),
                ),
            ]
        if self.big < MAX_BIG:
            variants.append(
                ("oversized payload", lambda: self._pack({"tick": 0, "blob": b"\x00" * (5 << 20)}))
            )
        name, make = self.rng.choice(variants)
        payload = make()
        if len(payload) > 1 << 20:
            self.big += 1
        return name, payload

    def __iter__(self) -> Iterator[bytes]:
        n = 0
        while True:
            n += 1
            if n % 64 == 0:
                name, payload = self._huge()
            else:
                name, make = self.makers[n % len(self.makers)]
                payload = make()
            self.sent[name] += 1
            yield payload

    @property
    def total(self) -> int:
        return sum(self.sent.values())


def test_the_garbage_is_all_rejected_by_the_decoders() -> None:
    """The streams' premise, checked offline: every payload fails its decoder or (cmd) is from the future."""
    ticks = 300
    for kind in ("cmd", "detections"):
        gen = Garbage(kind, ticks, seed=1)
        decoder = messages.decode_cmd if kind == "cmd" else messages.decode_detections
        for payload, _ in zip(gen, range(3_000), strict=False):
            try:
                msg = decoder(payload)
            except messages.DecodeError:
                continue
            assert kind == "cmd" and msg.tick >= ticks, f"{kind}: decodes and is not from the future: {msg}"
        assert len(gen.sent) >= 10, gen.sent


# ------------------------------------------------------------------------------------------ the run


@dataclass
class LiveRun:
    """The processes of one by-hand run with credentials, and how to reach it."""

    run: str
    endpoint: str
    scenario: Scenario
    out: Path
    creds_dir: Path
    world: Proc
    recorder: Proc
    agents: dict[int, Proc]

    def creds(self, who: str) -> Credentials:
        """``world``, ``recorder``, ``monitor`` or ``drone-<id>``'s credentials, from the files written by
        ``swarm credentials``."""
        if who.startswith("drone-") or who == "recorder":
            return Credentials.from_dict(json.loads((self.creds_dir / f"{who}.json").read_text()))
        return Credentials.from_dict(json.loads((self.creds_dir / "run.json").read_text())[who])

    @property
    def procs(self) -> list[Proc]:
        return [self.world, self.recorder, *self.agents.values()]


def start_run(
    ps: ProcessSet,
    tmp: Path,
    scenario_name: str,
    duration: float,
    agent_env: dict[int, dict[str, str]] | None = None,
) -> LiveRun:
    """``swarm credentials``, then world (``--credentials``, ``--wait-recorder``), recorder and agents by hand,
    each with its own credentials in its environment, never on the command line."""
    scenario = with_overrides(load_scenario(scenario_name), duration=duration)
    run = f"hostile-{secrets.token_hex(3)}"
    endpoint = free_endpoint()
    creds_dir = tmp / "creds"
    made = ps.run(
        "credentials", [*CLI, "credentials", scenario_name, "--run", run, "--out", str(creds_dir)], 60
    )
    assert made.returncode == 0, made.describe()
    out = tmp / "hostile.mcap"
    world = ps.spawn(
        "world",
        [
            *CLI,
            "world",
            scenario_name,
            "--listen",
            endpoint,
            "--run",
            run,
            "--wait-recorder",
            "--duration",
            str(duration),
            "--credentials",
            str(creds_dir / "run.json"),
        ],
    )
    world.wait_event("listening", PART_TIMEOUT)
    live = LiveRun(run, endpoint, scenario, out, creds_dir, world, None, {})  # type: ignore[arg-type]
    live.recorder = ps.spawn(
        "recorder",
        [*CLI, "record", "--connect", endpoint, "--out", str(out), "--run", run],
        env=clean_env(live.creds("recorder").to_env()),
    )
    for i in scenario.drone_ids:
        env = clean_env(
            {**live.creds(f"drone-{i}").to_env(), **AGENT_RUNTIME_ENV, **(agent_env or {}).get(i, {})}
        )
        live.agents[i] = ps.spawn(
            f"agent-{i}", [*CLI, "agent", "--id", str(i), "--connect", endpoint, "--run", run], env=env
        )
    return live


class StateFollower:
    """A fast callback on world/state: the latest tick the world has published, and its rejected count."""

    def __init__(self) -> None:
        self.tick = -1
        self.rejected = 0
        self.lock = threading.Lock()

    def __call__(self, sample: zenoh.Sample) -> None:
        with contextlib.suppress(messages.DecodeError):
            st = messages.decode_world_state(sample.payload.to_bytes())
            with self.lock:
                self.tick = max(self.tick, st.tick)
                self.rejected = max(self.rejected, int(st.extra.get("rejected", 0)))


def done_event(world: Proc) -> dict[str, Any]:
    events = [e for e in world.status_events() if e.get("event") == "done"]
    assert events, f"the world reported no 'done'\n{world.describe()}"
    return events[-1]


def reject_lines(proc: Proc, key: str | None = None) -> list[str]:
    return [
        line for line in proc.stderr().splitlines() if _REJECT_LINE in line and (key is None or key in line)
    ]


def assert_physical(rec: Recording, scenario: Scenario) -> None:
    """Every recorded pose is finite and every drone moved at most as fast as its limits allow
    (|v| <= v_max, |omega| <= omega_max): nothing but honest commands reached the integrator."""
    states = rec.world_states()
    assert len(states) == scenario.ticks, f"{len(states)} world states for {scenario.ticks} ticks"
    dt, v_max, w_max = scenario.dt, scenario.cbf.v_max, scenario.cbf.omega_max
    prev: dict[int, tuple[float, float, float]] = {}
    for st in states:
        for i, x, y, th in st.poses:
            assert all(math.isfinite(v) for v in (x, y, th)), f"tick {st.tick}: drone {i} pose {(x, y, th)}"
            if i in prev:
                px, py, pth = prev[i]
                step = math.hypot(x - px, y - py)
                turn = abs(math.remainder(th - pth, math.tau))
                assert step <= v_max * dt * (1 + 1e-3) + 1e-12, f"tick {st.tick}: drone {i} moved {step} m"
                assert turn <= w_max * dt * (1 + 1e-3) + 1e-12, f"tick {st.tick}: drone {i} turned {turn} rad"
            prev[i] = (x, y, th)


# ------------------------------------------------------------------------------------------ the flood


@pytest.mark.timeout(200)
def test_a_flood_of_garbage_on_live_keys_changes_nothing(tmp_path: Path) -> None:
    with ProcessSet(tmp_path / "logs") as ps:
        live = start_run(ps, tmp_path, "paper-coverage", HOSTILE_DURATION)
        sc = live.scenario
        ticks = sc.ticks
        cmd_key, det_key = keys.cmd(live.run, 1), keys.detections(live.run, 0)
        cmd_garbage = Garbage("cmd", ticks, seed=11)
        det_garbage = Garbage("detections", ticks, seed=12)
        follower = StateFollower()
        flood_ticks: list[int] = []
        sessions: list[zenoh.Session] = []
        subs: list[Any] = []
        block = zenoh.CongestionControl.BLOCK
        t_flood = 0.0
        try:
            # drone 1's credentials (a second session of that user) and the world's.
            as_drone_1 = open_session(
                client_config(live.endpoint, live.creds("drone-1")), what="hostile drone 1"
            )
            sessions.append(as_drone_1)
            as_world = open_session(client_config(live.endpoint, live.creds("world")), what="hostile world")
            sessions.append(as_world)
            subs.append(as_world.declare_subscriber(keys.world_state(live.run), follower))
            cmds, dets = iter(cmd_garbage), iter(det_garbage)
            deadline = time.monotonic() + PART_TIMEOUT
            stop_tick = int(FLOOD_UNTIL * ticks)
            t0 = None
            while live.world.poll() is None and time.monotonic() < deadline:
                tick = follower.tick
                if tick >= stop_tick:
                    break
                if tick < 0:  # not started yet: the flood is to hit the run while it goes
                    time.sleep(0.005)
                    continue
                t0 = t0 or time.monotonic()
                flood_ticks.append(tick)
                for _ in range(BURST):
                    as_drone_1.put(cmd_key, next(cmds), congestion_control=block)
                for _ in range(BURST // 2):
                    as_world.put(det_key, next(dets), congestion_control=block)
                time.sleep(PAUSE_S)
            t_flood = time.monotonic() - (t0 or time.monotonic())
            codes = ps.wait_all(live.procs, PART_TIMEOUT)
        finally:
            for sub in subs:
                with contextlib.suppress(zenoh.ZError):
                    sub.undeclare()
            for s in sessions:
                s.close()
        logs = "\n\n".join(p.describe() for p in live.procs)

    assert codes == dict.fromkeys(codes, 0), f"exit codes {codes}\n{logs}"
    done = done_event(live.world)
    n_cmd, n_det = cmd_garbage.total, det_garbage.total
    print(
        f"\nhostile flood: {n_cmd} garbage cmd payloads on drone/1/cmd, {n_det} garbage detections on "
        f"drone/0/detections, over ticks {flood_ticks[0] if flood_ticks else '-'}..{flood_ticks[-1] if flood_ticks else '-'} "
        f"of {ticks} ({t_flood:.2f} s); world rejected {done['rejected']}; crashes: 0"
    )
    print("  cmd garbage by kind:       ", dict(sorted(cmd_garbage.sent.items())))
    print("  detections garbage by kind:", dict(sorted(det_garbage.sent.items())))
    assert n_cmd >= 1_000 and n_det >= 500, "the flood was too small to mean anything"
    assert flood_ticks and flood_ticks[0] < ticks // 4, f"the flood began late (tick {flood_ticks[:1]})"
    assert done["ticks"] == ticks, done

    rec = Recording.open(live.out)
    assert not rec.truncated
    # The router delivered the whole flood (to the recorder, and so to the world), congestion control BLOCK.
    assert rec.counts[cmd_key] == ticks + n_cmd, (rec.counts[cmd_key], ticks, n_cmd)
    assert rec.counts[det_key] == ticks + n_det, (rec.counts[det_key], ticks, n_det)
    # ...and the world counted every garbage command it got: all of them, and nothing else.
    assert done["rejected"] <= n_cmd, f"the world rejected {done['rejected']} > {n_cmd} sent"
    assert done["rejected"] == n_cmd, f"the world rejected {done['rejected']} of {n_cmd} garbage commands"
    m = compute(rec)
    assert m.rejected_by_world <= done["rejected"]
    assert m.rejected_by_world >= n_cmd - BURST * 2, "world/state's rejected count lags far behind"

    # The agents survived and kept answering every tick; none was timed out, no drone hovered.
    assert all(v == 0 for v in done["agent_timeouts"].values()), done
    assert all(v == 0 for v in done["hover_ticks"].values()), done
    for agent in live.agents.values():
        assert f"answered {ticks} ticks" in agent.stderr(), agent.describe()
    answered = re.search(r"answered (\d+) ticks, rejected (\d+) samples", live.agents[0].stderr())
    assert answered and int(answered[2]) == n_det, live.agents[0].describe()
    counts = per_tick_counts(rec, "cmd")
    for i in sc.drone_ids:
        honest = Counter({k: n for k, n in counts[i].items() if k < ticks})
        assert honest == Counter(range(ticks)), f"drone {i}: not exactly one command per tick"
    # Rejections were logged, rate-limited: a handful of lines for thousands of payloads.
    world_lines, agent_lines = reject_lines(live.world, cmd_key), reject_lines(live.agents[0], det_key)
    print(f"  rejection log lines: world {len(world_lines)}, agent 0 {len(agent_lines)}")
    assert 1 <= len(world_lines) <= MAX_REJECT_LINES, world_lines
    assert 1 <= len(agent_lines) <= MAX_REJECT_LINES, agent_lines
    assert all(not reject_lines(a) for i, a in live.agents.items() if i != 0)
    for p in live.procs:
        assert "Traceback" not in p.stderr(), p.describe()

    # Safety held and nothing non-finite (or faster than the limits) reached the integrator.
    assert m.initial_edges and m.initial_edges_lost == [], m.initial_edges_lost
    assert m.min_pair_distance_guarded is not None and m.min_pair_distance_guarded >= sc.cbf.safe_distance
    assert m.collisions_guarded == 0
    assert_physical(rec, sc)


#: Finite but absurd: |(vx, vy)| ~ 2.4e308, omega 50 rad/s (phi = 1 rad a tick): one exact SE(2) step of
#: this overflows to inf. Every field is a finite float64, so the decoder lets it through.
ABSURD_U = (1.7e308, -1.7e308, 50.0)


@pytest.mark.timeout(150)
def test_a_finite_but_absurd_command_never_reaches_the_integrator(tmp_path: Path) -> None:
    """Drone 1's credentials (a compromised drone, or a buggy agent) send, for the tick being played, a
    well-formed command with finite but absurd values, before drone 1's own agent (slowed by the test
    hook) answers. The world must not integrate it: not to a non-finite pose, not faster than the
    vehicle's limits (which is also what every neighbour's CBF assumes of it)."""
    duration = 1.0
    with ProcessSet(tmp_path / "logs") as ps:
        live = start_run(
            ps, tmp_path, "paper-coverage", duration, agent_env={1: {"SWARM_TEST_AGENT_DELAY": "0.05"}}
        )
        cmd_key = keys.cmd(live.run, 1)
        session = open_session(client_config(live.endpoint, live.creds("drone-1")), what="absurd drone 1")
        sub = None
        sent = poisoned = 0
        try:
            sub = session.declare_subscriber(keys.detections(live.run, 1), zenoh.handlers.RingChannel(16))
            deadline = time.monotonic() + PART_TIMEOUT
            while live.world.poll() is None and time.monotonic() < deadline:
                s = sub.try_recv()
                if s is None:
                    time.sleep(0.0005)
                    continue
                try:
                    det = messages.decode_detections(s.payload.to_bytes())
                except messages.DecodeError:  # what the world sends once the damage is done
                    poisoned += 1
                    continue
                qp = messages.QpReport("optimal", 1.0, (), ())
                cmd = messages.Command(det.tick, det.t, ABSURD_U, ABSURD_U, qp)
                session.put(
                    cmd_key, messages.encode_cmd(cmd), congestion_control=zenoh.CongestionControl.BLOCK
                )
                sent += 1
            codes = ps.wait_all(live.procs, PART_TIMEOUT)
        finally:
            if sub is not None:
                with contextlib.suppress(zenoh.ZError):
                    sub.undeclare()
            session.close()
        logs = "\n\n".join(p.describe() for p in live.procs)
    print(
        f"\nabsurd commands sent for drone 1: {sent}; undecodable detections of drone 1 seen: {poisoned}; "
        f"exit codes {codes}"
    )
    assert sent > 0, logs
    assert codes == dict.fromkeys(codes, 0), f"exit codes {codes}\n{logs}"
    rec = Recording.open(live.out)
    assert_physical(rec, live.scenario)


# ------------------------------------------------------------------------------------ scenario files


def _builtin_text(name: str) -> str:
    return resources.files("swarm_runtime").joinpath("scenarios", f"{name}.toml").read_text(encoding="utf-8")


def _edit(old: str, new: str) -> Callable[[str], str]:
    def apply(text: str) -> str:
        assert old in text, f"the built-in no longer holds {old!r}"
        return text.replace(old, new, 1)

    return apply


#: (case, edit of paper-coverage-symmetric's TOML text, the field the message must name)
BROKEN: list[tuple[str, Callable[[str], str], str]] = [
    ("unknown field", _edit("seed = 0\n", "seed = 0\nbogus = 1\n"), "bogus"),
    ("wrong type", _edit("dt = 0.02", 'dt = "fast"'), "dt"),
    ("beta 200", _edit("beta_deg = 100.0", "beta_deg = 200.0"), "cbf.beta_deg"),
    ("drone outside bounds", _edit("pose = [5.000000, 3.800000,", "pose = [50.0, 3.8,"), "drones[0].pose"),
    ("two drones closer than D", _edit("pose = [4.307180, 2.600000,", "pose = [5.1, 3.8,"), "drones[1].pose"),
    ("non-positive dt", _edit("dt = 0.02", "dt = 0.0"), "dt"),
    ("negative dt", _edit("dt = 0.02", "dt = -0.02"), "dt"),
    ("duplicate id", _edit("id = 2", "id = 1"), "drones[2].id"),
    ("unknown mode", _edit('mode = "lockstep"', 'mode = "warp"'), "mode"),
    ("not TOML", _edit("[world]", "[world"), "toml"),
]


@pytest.mark.timeout(60)
@pytest.mark.parametrize(("case", "edit", "field_name"), BROKEN, ids=[c for c, _, _ in BROKEN])
def test_swarm_run_refuses_a_broken_scenario_in_one_line(
    tmp_path: Path, case: str, edit: Callable[[str], str], field_name: str
) -> None:
    path = tmp_path / f"{case.replace(' ', '-')}.toml"
    path.write_text(edit(_builtin_text("paper-coverage-symmetric")), encoding="utf-8")
    out = tmp_path / "never.mcap"
    with ProcessSet(tmp_path / "logs") as ps:
        proc = ps.run("swarm-run", [*CLI, "run", str(path), "--json", "--out", str(out)], 45)
    err = proc.stderr()
    lines = [line for line in err.splitlines() if line.strip()]
    assert proc.returncode == 2, proc.describe()
    assert "Traceback" not in err, err
    assert len(lines) == 1, f"expected exactly one line on stderr, got {len(lines)}:\n{err}"
    assert field_name in lines[0], f"the message does not name {field_name!r}: {lines[0]}"
    assert proc.stdout().strip() == "", "no summary for a run that never started"
    assert not out.exists(), "no recording for a run that never started"
