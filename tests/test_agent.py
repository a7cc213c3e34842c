"""The agent process's pure parts: which drones a process hosts and whose credentials each gets."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from drone_agent.agent import load_drone_credentials, parse_ids
from swarm_runtime.errors import TransportError
from swarm_runtime.wire.credentials import ENV_PASSWORD, ENV_USER, Credentials


def test_parse_ids_merges_ids_and_ranges_in_order_without_duplicates() -> None:
    assert parse_ids([3], None) == [3]
    assert parse_ids([0, 1], ["4-6,9"]) == [0, 1, 4, 5, 6, 9]
    assert parse_ids(None, ["0-2", "1-3"]) == [0, 1, 2, 3]


@pytest.mark.parametrize("bad", ["a-b", "3-1", "1-", "x"])
def test_parse_ids_rejects_a_bad_range(bad: str) -> None:
    with pytest.raises(ValueError, match="--ids"):
        parse_ids(None, [bad])


def test_parse_ids_needs_one_drone() -> None:
    with pytest.raises(ValueError, match="at least one"):
        parse_ids(None, None)


def test_each_drone_gets_its_own_credentials_from_a_drones_map(tmp_path: Path) -> None:
    path = tmp_path / "group.json"
    drones = {str(i): {"user": f"drone-{i}-r", "password": f"secret{i}"} for i in range(4)}
    path.write_text(json.dumps({"run": "r", "drones": drones}))
    got = load_drone_credentials(str(path), [1, 3])
    assert got == {1: Credentials("drone-1-r", "secret1"), 3: Credentials("drone-3-r", "secret3")}
    with pytest.raises(TransportError, match="drone 7"):
        load_drone_credentials(str(path), [1, 7])


def test_one_drone_file_serves_one_drone_only(tmp_path: Path) -> None:
    path = tmp_path / "drone-2.json"
    path.write_text(json.dumps({"run": "r", "drone": 2, "user": "drone-2-r", "password": "pw"}))
    assert load_drone_credentials(str(path), [2]) == {2: Credentials("drone-2-r", "pw")}
    with pytest.raises(TransportError, match="several drones"):
        load_drone_credentials(str(path), [2, 3])


def test_environment_credentials_serve_one_drone_only(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(ENV_USER, "drone-0-r")
    monkeypatch.setenv(ENV_PASSWORD, "pw")
    assert load_drone_credentials(None, [0]) == {0: Credentials("drone-0-r", "pw")}
    with pytest.raises(TransportError, match="several drones"):
        load_drone_credentials(None, [0, 1])
    monkeypatch.delenv(ENV_USER)
    monkeypatch.delenv(ENV_PASSWORD)
    assert load_drone_credentials(None, [0, 1]) == {0: None, 1: None}  # an open router
