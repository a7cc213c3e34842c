"""The format's primitives: msgpack in and out, the limits a payload must keep, and the checked readers of one
field each (a wrong type, a non-finite number or a missing field raises :class:`DecodeError` naming it)."""

from __future__ import annotations

import math
from typing import Any

import msgpack

from swarm_runtime.errors import DecodeError

#: QP status values of the cmd message (here because the cmd codec, the fast decoder, the lossless check
#: and the schema all read them).
QP_STATUSES = ("optimal", "unconstrained", "relaxed", "hold")

#: Upper bound on list lengths accepted on the wire (a hostile payload cannot make us allocate more).
MAX_ITEMS = 4096
#: Upper bound on payload size accepted on the wire, bytes.
MAX_PAYLOAD = 4 * 1024 * 1024
#: Largest integer magnitude accepted (msgpack's 64 bits, with room).
_INT_LIMIT = 2**62


def _pack(obj: dict[str, Any]) -> bytes:
    return msgpack.packb(obj, use_bin_type=True)


def _f(x: float) -> float:
    return float(x)


def unpack(kind: str, payload: bytes | bytearray | memoryview) -> dict[str, Any]:
    """msgpack-decode ``payload`` into a map, or raise :class:`DecodeError`."""
    data = bytes(payload)
    if len(data) > MAX_PAYLOAD:
        raise DecodeError(kind, f"payload of {len(data)} bytes exceeds {MAX_PAYLOAD}")
    try:
        obj = msgpack.unpackb(
            data, raw=False, strict_map_key=False, max_array_len=MAX_ITEMS * 4, max_map_len=MAX_ITEMS
        )
    except Exception as exc:  # msgpack raises several unrelated types on garbage
        raise DecodeError(kind, f"not msgpack ({type(exc).__name__}: {exc})") from None
    if not isinstance(obj, dict):
        raise DecodeError(kind, f"expected a map, got {type(obj).__name__}")
    return obj


def _get(kind: str, obj: dict[str, Any], name: str, where: str | None = None) -> Any:
    if name not in obj:
        raise DecodeError(kind, "missing field", where or name)
    return obj[name]


def _int(kind: str, value: Any, name: str, minimum: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise DecodeError(kind, f"expected int, got {type(value).__name__}", name)
    if minimum is not None and value < minimum:
        raise DecodeError(kind, f"must be >= {minimum}, got {value}", name)
    if abs(value) > 2**62:
        raise DecodeError(kind, "integer out of range", name)
    return value


def _float(kind: str, value: Any, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise DecodeError(kind, f"expected a number, got {type(value).__name__}", name)
    out = float(value)
    if not math.isfinite(out):
        raise DecodeError(kind, f"non-finite number {out}", name)
    return out


def _list(kind: str, value: Any, name: str, length: int | None = None) -> list[Any]:
    if not isinstance(value, list | tuple):
        raise DecodeError(kind, f"expected a list, got {type(value).__name__}", name)
    if length is not None and len(value) != length:
        raise DecodeError(kind, f"expected {length} items, got {len(value)}", name)
    if len(value) > MAX_ITEMS:
        raise DecodeError(kind, f"{len(value)} items exceed {MAX_ITEMS}", name)
    return list(value)


def _vec(kind: str, value: Any, name: str, length: int) -> tuple[float, ...]:
    return tuple(_float(kind, v, f"{name}[{i}]") for i, v in enumerate(_list(kind, value, name, length)))


def _stamp(kind: str, obj: dict[str, Any]) -> tuple[int, float]:
    tick = _int(kind, _get(kind, obj, "tick"), "tick", minimum=0)
    t = _float(kind, _get(kind, obj, "t"), "t")
    if t < 0:
        raise DecodeError(kind, f"must be >= 0, got {t}", "t")
    return tick, t


def _check_finite(kind: str, extra: dict[Any, Any]) -> None:
    """Reject a non-finite float anywhere inside the pass-through fields (iteratively: no recursion limit)."""
    stack: list[tuple[str, Any]] = [(str(k), v) for k, v in extra.items()]
    while stack:
        where, value = stack.pop()
        if isinstance(value, float) and not math.isfinite(value):
            raise DecodeError(kind, f"non-finite number {value}", where)
        if isinstance(value, list | tuple):
            stack.extend((f"{where}[{i}]", v) for i, v in enumerate(value))
        elif isinstance(value, dict):
            stack.extend((f"{where}.{k}", v) for k, v in value.items())


def _str(kind: str, value: Any, name: str, max_len: int = 4096) -> str:
    if not isinstance(value, str):
        raise DecodeError(kind, f"expected a string, got {type(value).__name__}", name)
    if len(value) > max_len:
        raise DecodeError(kind, f"string of {len(value)} characters exceeds {max_len}", name)
    return value
