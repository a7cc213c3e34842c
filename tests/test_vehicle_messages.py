"""``world/vehicles``: the key, the round trip, the strict decoder and the schema (every property typed)."""

from __future__ import annotations

import math

import msgpack
import pytest

from swarm_runtime.errors import DecodeError
from swarm_runtime.wire import keys
from swarm_runtime.wire.vehicle_messages import (
    KIND,
    SCHEMA,
    VehicleReport,
    VehicleRow,
    decode_vehicle_report,
    encode_vehicle_report,
)


def test_the_key_and_its_kind() -> None:
    key = keys.world_vehicles("r-1")
    assert key == "swarm/r-1/world/vehicles"
    assert keys.parse(key) == ("r-1", "world/vehicles", None)
    assert keys.message_kind(key) == KIND == "world_vehicles"


def test_round_trip_keeps_what_is_known_and_leaves_out_what_is_not() -> None:
    full = VehicleRow(
        0,
        "flying",
        "OFFBOARD",
        True,
        True,
        "in_air",
        11.1,
        3.7,
        80.0,
        "Failsafe activated",
        True,
        120,
        2,
        0.04,
    )
    bare = VehicleRow(1, link_ok=False, battery_v=math.nan)  # a non-finite reading is not sent
    msg = VehicleReport(7, 0.14, (full, bare))
    payload = encode_vehicle_report(msg)
    assert msgpack.unpackb(payload)["vehicles"][1] == {"id": 1, "link_ok": False}
    back = decode_vehicle_report(payload)
    assert back == VehicleReport(7, 0.14, (full, VehicleRow(1, link_ok=False)))


@pytest.mark.parametrize(
    ("row", "field"),
    [
        ({"mode": "X"}, "vehicles[0].id"),
        ({"id": -1}, "vehicles[0].id"),
        ({"id": 0, "armed": 1}, "vehicles[0].armed"),
        ({"id": 0, "sent": 1.5}, "vehicles[0].sent"),
        ({"id": 0, "battery_v": float("inf")}, "vehicles[0].battery_v"),
        ({"id": 0, "landed": "flying"}, "vehicles[0].landed"),
        ({"id": 0, "mode": 3}, "vehicles[0].mode"),
    ],
)
def test_a_bad_row_names_its_field(row: dict, field: str) -> None:
    payload = msgpack.packb({"tick": 0, "t": 0.0, "vehicles": [row]})
    with pytest.raises(DecodeError) as info:
        decode_vehicle_report(payload)
    assert field in str(info.value)


def test_garbage_and_missing_fields_are_refused() -> None:
    for payload in (b"\xc1", msgpack.packb([1, 2]), msgpack.packb({"tick": 0, "t": 0.0})):
        with pytest.raises(DecodeError):
            decode_vehicle_report(payload)


def test_the_schema_types_every_property_and_accepts_an_encoded_message() -> None:
    row = SCHEMA["properties"]["vehicles"]["items"]
    assert set(row["properties"]) == set(VehicleRow.__dataclass_fields__)
    assert all("type" in p for p in row["properties"].values())
    jsonschema = pytest.importorskip("jsonschema")
    msg = VehicleReport(1, 0.02, (VehicleRow(0, "hovering", "OFFBOARD", True, True, "in_air", sent=3),))
    jsonschema.validate(msgpack.unpackb(encode_vehicle_report(msg)), SCHEMA)
