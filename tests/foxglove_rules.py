"""Foxglove's rules for a JSON channel's JSON Schema, as a checker (used by test_scene and test_view).

:func:`foxglove_schema_errors` applies the rules of the JSON Schema reader of the Foxglove app
(``parseJsonSchema`` in ``packages/mcap-support/src/parseJsonSchema.ts`` of the app's open-source code,
carried on as Lichtblick): a channel's schema is turned into field types, and one property it cannot type
makes it reject the whole channel ("Unsupported type undefined for status"). The rules:

* the root and every nested object schema must say ``"type": "object"``; ``properties`` may be missing;
* a property with ``oneOf`` is accepted only if every alternative has a numeric ``const`` (a named
  constant: its ``title`` is the name); any other ``oneOf`` is rejected;
* otherwise its ``type`` must be exactly one of ``boolean``, ``string`` (``contentEncoding`` absent or
  ``base64``), ``number``, ``integer``, ``object`` (checked recursively) or ``array``: no ``null``, no
  missing type (an ``enum``-only field), no list of types (so no nullable union ``["number", "null"]``:
  an optional field is left out of ``required`` instead);
* an array's ``items`` must be one schema whose ``type`` is ``boolean``, ``string`` (without
  ``contentEncoding``), ``number``, ``integer`` or ``object``: no array of arrays, no tuple
  (``prefixItems``) without ``items``.

test_scene.py checks every channel of a real export against them, and every message against its schema.
"""

from __future__ import annotations

import json
import math
from typing import Any

_SCALARS = {"boolean", "number", "integer"}


def _js(value: Any) -> str:
    """``JSON.stringify`` as Foxglove's messages print it (a missing value is ``undefined``)."""
    return "undefined" if value is None else json.dumps(value)


def foxglove_schema_errors(schema: Any, name: str = "") -> list[str]:
    """Why Foxglove's JSON Schema reader would reject ``schema`` (empty: it accepts it)."""
    errors: list[str] = []

    def check_object(s: Any, path: str) -> None:
        if not isinstance(s, dict) or s.get("type") != "object":
            got = s.get("type") if isinstance(s, dict) else s
            errors.append(f'{path or name}: expected "type": "object", got {json.dumps(got)}')
            return
        props = s.get("properties", {})
        if not isinstance(props, dict):
            errors.append(f"{path or name}: properties is not an object")
            return
        for field, fs in props.items():
            where = f"{path}.{field}" if path else field
            if not isinstance(fs, dict):
                errors.append(f"{where}: schema is not an object")
                continue
            if isinstance(fs.get("oneOf"), list):
                ok = all(
                    isinstance(alt, dict)
                    and isinstance(alt.get("const"), int | float)
                    and not isinstance(alt.get("const"), bool)
                    and isinstance(alt.get("title"), str)
                    for alt in fs["oneOf"]
                )
                if not ok:
                    errors.append(f"{where}: oneOf alternatives must have number values (and titles)")
                continue
            kind = fs.get("type")
            if not isinstance(kind, str):  # missing (enum-only), null, or a union such as ["number", "null"]
                errors.append(f"Unsupported type {_js(kind)} for {where}")
            elif kind in _SCALARS:
                pass
            elif kind == "string":
                if fs.get("contentEncoding") not in (None, "base64"):
                    errors.append(f"{where}: unsupported contentEncoding {fs['contentEncoding']!r}")
            elif kind == "object":
                check_object(fs, where)
            elif kind == "array":
                items = fs.get("items")
                if not isinstance(items, dict):
                    errors.append(f"{where}: array without one items schema")
                    continue
                item = items.get("type")
                if item in _SCALARS:
                    pass
                elif item == "string":
                    if items.get("contentEncoding") is not None:
                        errors.append(f"{where}[]: contentEncoding on array items")
                elif item == "object":
                    check_object(items, where)
                else:
                    errors.append(f"Unsupported type {_js(item)} for array item {where}")
            else:
                errors.append(f"Unsupported type {_js(kind)} for {where}")

    check_object(schema, "")
    return errors


def message_errors(msg: Any, schema: dict[str, Any], path: str = "") -> list[str]:
    """Where ``msg`` does not have the types ``schema`` declares (or has an undeclared or missing key)."""
    out: list[str] = []
    props = schema.get("properties", {})
    for key in schema.get("required", []):
        if key not in msg:
            out.append(f"{path}{key}: required, missing")
    for key, value in msg.items():
        where = f"{path}{key}"
        if key not in props:
            out.append(f"{where}: not declared in the schema")
            continue
        fs = props[key]
        kind = fs["type"]
        if kind == "array":
            if not isinstance(value, list):
                out.append(f"{where}: not an array")
                continue
            for n, v in enumerate(value):
                out += _value_errors(v, fs["items"], f"{where}[{n}]")
        else:
            out += _value_errors(value, fs, where)
    return out


def _value_errors(value: Any, fs: dict[str, Any], where: str) -> list[str]:
    kind = fs["type"]
    if kind == "object":
        return (
            message_errors(value, fs, where + ".") if isinstance(value, dict) else [f"{where}: not an object"]
        )
    ok = {
        "boolean": isinstance(value, bool),
        "integer": isinstance(value, int) and not isinstance(value, bool),
        "number": isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value),
        "string": isinstance(value, str),
    }[kind]
    return [] if ok else [f"{where}: {value!r} is not a {kind}"]
