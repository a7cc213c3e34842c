"""The router's access rules for one run, as data (over real Zenoh: tests/test_transport.py, test_acl.py)."""

from __future__ import annotations

from swarm_runtime.wire import keys
from swarm_runtime.wire.access import acl_config
from swarm_runtime.wire.credentials import RunCredentials

RUN = "r1"


def test_acl_shape() -> None:
    creds = RunCredentials.generate(RUN, [1, 2])
    acl = acl_config(creds)
    assert acl["enabled"] is True and acl["default_permission"] == "deny"
    by_id = {s["id"]: s["usernames"] for s in acl["subjects"]}
    assert by_id["drone-1"] == ["drone-1-r1"] and by_id["world"] == ["world-r1"]
    rule_ids = {r["id"] for r in acl["rules"]}
    assert len(rule_ids) == len(acl["rules"])
    for p in acl["policies"]:
        assert set(p["rules"]) <= rule_ids
    # Drone 1's rules never name drone 2.
    d1 = next(p for p in acl["policies"] if p["subjects"] == ["drone-1"])
    d1_keys = [k for r in acl["rules"] if r["id"] in d1["rules"] for k in r["key_exprs"]]
    assert not any("/drone/2" in k for k in d1_keys)
    # No drone may put anything but its own command.
    puts = {
        k
        for r in acl["rules"]
        if r["id"] in d1["rules"] and r["flows"] == ["ingress"] and "put" in r["messages"]
        for k in r["key_exprs"]
    }
    assert puts == {keys.cmd(RUN, 1)}
