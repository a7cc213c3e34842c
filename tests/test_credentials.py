"""Credentials: one process's user and password, a run's set, and the 0600 files that hold them."""

from __future__ import annotations

import json
import os
import stat
from pathlib import Path

import pytest

from swarm_runtime.errors import TransportError
from swarm_runtime.wire import discovery
from swarm_runtime.wire.credentials import Credentials, RunCredentials, dictionary_file, write_private

RUN = "r1"


def test_credentials_env_round_trip() -> None:
    c = Credentials("drone-1-r1", "s3cret")
    env = c.to_env()
    assert env == {"SWARM_ZENOH_USER": "drone-1-r1", "SWARM_ZENOH_PASSWORD": "s3cret"}
    assert Credentials.from_env(env) == c
    assert Credentials.from_env({}) is None
    with pytest.raises(TransportError, match="SWARM_ZENOH_PASSWORD"):
        Credentials.from_env({"SWARM_ZENOH_USER": "u"})
    assert "s3cret" not in repr(c)


@pytest.mark.parametrize("bad", ["", "a:b", "a\nb", " a"])
def test_credentials_reject_what_the_dictionary_cannot_hold(bad: str) -> None:
    with pytest.raises(ValueError):
        Credentials(bad, "pw")
    with pytest.raises(ValueError):
        Credentials("user", bad)


def test_run_credentials_file_round_trip_is_private(tmp_path: Path) -> None:
    creds = RunCredentials.generate("run-7", [0, 3, 12])
    assert creds.world.user == "world-run-7"
    assert creds.recorder.user == "recorder-run-7"
    assert creds.drones[3].user == "drone-3-run-7"
    users = [c.user for c in creds.all()]
    assert len(set(users)) == len(users)
    assert len({c.password for c in creds.all()}) == len(users)

    path = tmp_path / "creds.json"
    creds.to_file(path)
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert RunCredentials.from_file(path) == creds
    assert list(tmp_path.iterdir()) == [path]  # no temp file left beside it

    # Overwriting a file that was readable by others leaves it private too.
    path.chmod(0o644)
    creds.to_file(path)
    assert stat.S_IMODE(path.stat().st_mode) == 0o600

    with pytest.raises(TransportError, match="credentials file"):
        RunCredentials.from_file(tmp_path / "missing.json")
    (tmp_path / "bad.json").write_text(json.dumps({"run": "x"}))
    with pytest.raises(TransportError, match="lack"):
        RunCredentials.from_file(tmp_path / "bad.json")


def test_write_private(tmp_path: Path) -> None:
    path = write_private(tmp_path / "drone-1.json", "secret\n")
    assert path.read_text() == "secret\n"
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert list(tmp_path.iterdir()) == [path]


def test_for_drone_holds_only_that_drone() -> None:
    creds = RunCredentials.generate(RUN, [1, 2])
    part = creds.for_drone(2)
    assert part == {"run": RUN, "drone": 2, "user": "drone-2-r1", "password": creds.drones[2].password}
    json.dumps(part)
    assert Credentials.from_dict(part) == creds.drones[2]
    with pytest.raises(KeyError):
        creds.for_drone(5)


def test_invalid_run_id_rejected() -> None:
    with pytest.raises(ValueError):
        RunCredentials.generate("a/b", [1])


def test_one_process_credentials_from_a_file(tmp_path: Path) -> None:
    creds = RunCredentials.generate(RUN, [1, 2])
    path = write_private(tmp_path / "drone-2.json", json.dumps(creds.for_drone(2)))
    assert Credentials.from_file(path) == creds.drones[2]
    assert discovery.load_credentials(str(path)) == creds.drones[2]
    assert discovery.load_credentials(None) == Credentials.from_env()
    for name, text, reason in [
        ("missing.json", None, "No such file"),
        ("list.json", "[1, 2]", "not a JSON object"),
        ("garbage.json", "{user", "Expecting"),
        ("nouser.json", json.dumps({"password": "p"}), "lack 'user'"),
        ("colon.json", json.dumps({"user": "a:b", "password": "p"}), "may not contain"),
    ]:
        if text is not None:
            (tmp_path / name).write_text(text)
        with pytest.raises(TransportError, match=f"credentials file {tmp_path / name}: .*{reason}"):
            Credentials.from_file(tmp_path / name)
        with pytest.raises(TransportError, match=reason):
            discovery.load_credentials(str(tmp_path / name))


def test_dictionary_file_is_private_and_holds_every_user() -> None:
    creds = RunCredentials.generate(RUN, [1, 2])
    path = dictionary_file(creds)
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    lines = path.read_text().splitlines()
    assert lines == [f"{c.user}:{c.password}" for c in creds.all()]
    assert creds.world.password not in os.environ.values()
