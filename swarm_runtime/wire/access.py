"""The router's access-control rules for one run (Zenoh ``access_control``, default deny).

With credentials, the router authenticates every client by user name and password
(``transport/auth/usrpwd``, see :mod:`.credentials`) and enforces, per run, what each may declare, send
and receive:

* the world may do anything under ``swarm/<run>/**``;
* drone ``<id>`` may subscribe only to ``swarm/<run>/config`` and ``swarm/<run>/drone/<id>/**``, query the
  config (also ``swarm/*/config``, to find the run), put only ``swarm/<run>/drone/<id>/cmd``, declare its
  liveliness token ``swarm/<run>/drone/<id>/alive`` and watch ``swarm/<run>/world/alive``;
* the recorder (and a monitor) may read everything of the run and write nothing but the recorder's own
  liveliness token ``swarm/<run>/recorder/alive``;
* the viewer (``swarm view``) may read everything of the run and write nothing at all: no put, no
  token, no queryable, no reply;
* the operator of a hardware flight (``swarm stop`` / ``swarm estop``) may put ``swarm/<run>/world/ctl``
  and read ``swarm/<run>/world/events`` (the world's acknowledgement), nothing else; no other process may
  put ``world/ctl`` (the world, which serves it, aside).

What the router denies it drops silently; the sender gets no error. A drone that puts another drone's
command, or the world state, raises nothing: the sample goes nowhere. A subscriber on a key its owner may
not read (or wider than its grant, e.g. ``swarm/<run>/**`` for a drone) is accepted locally and refused by
the router as a whole: it receives only what its session gets anyway for its allowed subscribers. A
liveliness token on another's key is never seen; a query on a key not granted gets no reply.
A wrong password, an unknown user or no credentials at all make :func:`.transport.open_session` fail at once (the
router refuses the session); so do credentials offered to an open router (one started without them).

A declared publisher of a client (:func:`.transport.block_publisher`) sends only while it knows of a matching
subscriber, and it learns of one only through the router's ``declare_subscriber`` egress rule, which
matches the subscriber's key expression as declared. A drone is told of subscribers declared on
``swarm/<run>/drone/*/cmd`` (:func:`keys.cmd_all`) or on a key within it (``keys.cmd(run, i)``), so the
world must subscribe to commands with one of these: with only ``swarm/<run>/**`` the drone's publisher
stays silent, and so does ``session.put`` on a key for which the session has declared a publisher
(``session.put`` on a key without one always sends). Likewise a drone's declared
querier is told of a config queryable declared on ``swarm/<run>/config``.

Without credentials the router is open (anyone who reaches the endpoint may do anything); callers warn.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from swarm_runtime.wire import keys
from swarm_runtime.wire.credentials import Credentials, RunCredentials

__all__ = ["ALL_MESSAGES", "acl_config"]


#: Every message kind Zenoh 1.x access control filters.
ALL_MESSAGES: tuple[str, ...] = (
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "declare_queryable",
    "reply",
    "liveliness_token",
    "declare_liveliness_subscriber",
    "liveliness_query",
)


def _rule(rid: str, flow: str, messages: Iterable[str], key_exprs: Iterable[str]) -> dict[str, Any]:
    return {
        "id": rid,
        "permission": "allow",
        "flows": [flow],
        "messages": list(messages),
        "key_exprs": list(key_exprs),
    }


def acl_config(creds: RunCredentials) -> dict[str, Any]:
    """The router's ``access_control`` section for one run (default deny, allow rules per process).

    Flows are the router's: ``ingress`` is what a client sends to the router (its puts, its declarations
    of subscribers, queryables and tokens, its queries and replies), ``egress`` what the router sends to it
    (samples it receives, tokens it sees, replies to its queries, the declarations that let it know where
    to send).

    Parameters
    ----------
    creds : RunCredentials
        The run's credentials; subjects are matched by user name.

    Returns
    -------
    dict
        A JSON-able map for ``config.insert_json5("access_control", json.dumps(...))``.
    """
    run = creds.run
    everything = keys.run_all(run)
    config = keys.config(run)
    config_any = keys.config_any()
    world_alive = keys.world_alive(run)

    rules: list[dict[str, Any]] = []
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []

    def principal(name: str, cred: Credentials, its_rules: list[dict[str, Any]]) -> None:
        rules.extend(its_rules)
        subjects.append({"id": name, "usernames": [cred.user]})
        policies.append({"id": f"{name}-policy", "rules": [r["id"] for r in its_rules], "subjects": [name]})

    # The world: everything of the run, both ways (and the discovery query of others, forwarded to it).
    principal(
        "world",
        creds.world,
        [
            _rule("world-in", "ingress", ALL_MESSAGES, [everything]),
            _rule("world-out", "egress", ALL_MESSAGES, [everything]),
            _rule("world-out-discovery", "egress", ["query"], [config_any]),
        ],
    )

    # Readers: the recorder (with its own token), the monitor and the viewer (nothing to write at all).
    read_in = ["declare_subscriber", "query", "declare_liveliness_subscriber", "liveliness_query"]
    read_out = ["put", "delete", "reply", "liveliness_token", "declare_queryable"]
    readers = [("recorder", creds.recorder, True)]
    if creds.monitor is not None:
        readers.append(("monitor", creds.monitor, False))
    if creds.viewer is not None:
        readers.append(("viewer", creds.viewer, False))
    for name, cred, has_token in readers:
        its = [
            _rule(f"{name}-read-in", "ingress", read_in, [everything]),
            _rule(f"{name}-discovery-in", "ingress", ["query"], [config_any]),
            _rule(f"{name}-read-out", "egress", read_out, [everything]),
        ]
        if has_token:
            its.append(_rule(f"{name}-token-in", "ingress", ["liveliness_token"], [keys.recorder_alive(run)]))
        principal(name, cred, its)

    # The operator: world/ctl (stop, estop) and nothing else; nobody else may put it.
    if creds.operator is not None:
        principal(
            "operator",
            creds.operator,
            [
                _rule("operator-ctl-in", "ingress", ["put"], [keys.world_ctl(run)]),
                _rule("operator-events-in", "ingress", ["declare_subscriber"], [keys.world_events(run)]),
                _rule("operator-events-out", "egress", ["put"], [keys.world_events(run)]),
            ],
        )

    # Drones: their own detections and the config in, their own command out, their own token.
    for i in sorted(creds.drones):
        mine = f"{keys.drone_root(run, i)}/**"
        cmd = keys.cmd(run, i)
        principal(
            f"drone-{i}",
            creds.drones[i],
            [
                _rule(f"drone-{i}-sub-in", "ingress", ["declare_subscriber"], [config, mine]),
                _rule(f"drone-{i}-query-in", "ingress", ["query"], [config, config_any]),
                _rule(f"drone-{i}-put-in", "ingress", ["put"], [cmd]),
                _rule(f"drone-{i}-token-in", "ingress", ["liveliness_token"], [keys.drone_alive(run, i)]),
                _rule(
                    f"drone-{i}-world-alive-in",
                    "ingress",
                    ["declare_liveliness_subscriber", "liveliness_query"],
                    [world_alive],
                ),
                _rule(f"drone-{i}-data-out", "egress", ["put", "delete"], [config, mine]),
                _rule(f"drone-{i}-reply-out", "egress", ["reply"], [config]),
                # A declared publisher (or querier) of a client sends only once it has been told of a
                # matching subscriber (queryable): let the world's declarations through, as declared.
                _rule(f"drone-{i}-cmd-sub-out", "egress", ["declare_subscriber"], [keys.cmd_all(run)]),
                _rule(f"drone-{i}-queryable-out", "egress", ["declare_queryable"], [config]),
                _rule(f"drone-{i}-world-alive-out", "egress", ["liveliness_token"], [world_alive]),
            ],
        )

    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }
