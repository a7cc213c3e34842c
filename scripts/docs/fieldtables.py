"""The field tables of the reference, read from the validators themselves so that they cannot drift.

Nothing here lists a field by hand. A validator is probed with a minimal valid map plus one change:

- **which fields exist**: an unknown key ``__probe__`` put in a table makes the validator answer ``unknown
  field; allowed here: a, b, c`` (every validator of the project says it so), which names the table's fields;
  a value that is itself a table is then probed the same way, and a table with a ``kind`` choice is probed for
  each of its kinds (``task.density`` has ``mean`` and ``sigma`` only when ``kind = "gaussian"``);
- **the check**: each field is set to a few probe values (a string, a boolean, a negative number, zero, a
  large number...), and the distinct reasons the validator gives for refusing them are the check, as the
  user will read it (``must be > 0``, ``expected a boolean``);
- **the default**: the value the validated result holds when the field is left out (from the scenario's
  resolved map, or the validated object's attribute of that name), or "required" when leaving it out is an
  error.
"""

from __future__ import annotations

import copy
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

PROBE_KEY = "__probe__"
_ALLOWED = re.compile(r"unknown field; allowed here: (.*)$")
_CHOICES = re.compile(r"(?:must be one of|expected one of|one of)[: ]+(.*?)(?:[,;] got .*)?$")
#: Values each field is set to: what the validator says of those it refuses is the field's check.
PROBES: tuple[Any, ...] = ("x", True, -1, 0, 0.001, 0.5, 2.5, 200, 1e6, [0.5, 0.5], {})


@dataclass
class FieldDoc:
    """One field of a file format, as the validator sees it."""

    path: str
    default: str
    checks: list[str] = field(default_factory=list)
    accepted: list[str] = field(default_factory=list)
    only_with: str = ""


def _set(data: dict[str, Any], path: list[str | int], value: Any) -> dict[str, Any]:
    out = copy.deepcopy(data)
    node: Any = out
    for part in path[:-1]:
        if isinstance(part, int):
            node = node[part]
        else:
            node = node.setdefault(part, {})
            if not isinstance(node, dict | list):
                return out
    node[path[-1]] = value
    return out


def _delete(data: dict[str, Any], path: list[str | int]) -> dict[str, Any]:
    out = copy.deepcopy(data)
    node: Any = out
    for part in path[:-1]:
        node = node[part] if isinstance(part, int) else node.get(part, {})
    if isinstance(node, dict):
        node.pop(path[-1], None)
    return out


def _get(data: Any, path: list[str | int]) -> Any:
    node = data
    for part in path:
        node = node[part] if isinstance(part, int) or isinstance(node, Mapping) else getattr(node, part)
    return node


def _peek(data: Any, path: list[str | int]) -> Any:
    """The value at ``path`` of a plain map, or None where there is none."""
    try:
        return _get(data, path) if path else data
    except (KeyError, IndexError, TypeError, AttributeError):
        return None


def _parse_dotted(text: str) -> list[str | int]:
    """``drones[0].pose`` -> ``["drones", 0, "pose"]``."""
    out: list[str | int] = []
    for part in text.split("."):
        name, _, rest = part.partition("[")
        out.append(name)
        if rest:
            out.append(int(rest.rstrip("]")))
    return out


def dotted(path: list[str | int]) -> str:
    out = ""
    for part in path:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else part)
    return out


def _strip(reason: str) -> str:
    """The rule of a refusal, without the value that was refused (``must be > 0, got -1`` -> ``must be > 0``)."""
    reason = re.sub(r"\s*\(in [^)]*\)$", "", reason)
    reason = re.sub(r"[,;:]? got .*$", "", reason)
    reason = re.sub(r" \S*__probe__\S*", "", reason)
    return reason.strip().rstrip(",;:")


def _unused(doc: FieldDoc) -> bool:
    """Whether the validator refused the field only as unused here (``only used with ...``)."""
    return bool(doc.checks) and all(c.startswith("only used with") for c in doc.checks)


def _show(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, tuple | list):
        return "[" + ", ".join(_show(v) for v in value) + "]"
    if isinstance(value, Mapping):
        return "{ " + ", ".join(f"{k} = {_show(v)}" for k, v in value.items()) + " }" if value else "{}"
    if value is None:
        return "none"
    if hasattr(value, "__dataclass_fields__"):
        return _show({name: getattr(value, name) for name in value.__dataclass_fields__})
    return str(value)


class Prober:
    """Probe one validator.

    Parameters
    ----------
    validate : callable
        map -> validated object; raises ``error`` with ``.field`` and ``.reason``.
    error : type
        The validator's exception.
    resolved : callable, optional
        validated object -> a value at a path (default: the object's attributes by name).
    """

    def __init__(
        self,
        validate: Callable[[dict[str, Any]], Any],
        error: type[Exception] | tuple[type[Exception], ...],
        resolved: Callable[[Any, list[str | int]], Any] | None = None,
    ) -> None:
        self.validate = validate
        self.error = error
        self.resolved = resolved or _get

    def _reason(self, data: dict[str, Any]) -> tuple[str, str] | None:
        try:
            self.validate(data)
        except self.error as exc:
            return str(getattr(exc, "field", "")), str(getattr(exc, "reason", exc))
        return None

    def fields_of(self, base: dict[str, Any], path: list[str | int]) -> list[str] | None:
        """The field names of the table at ``path`` (None if it is not a table)."""
        target = _peek(base, path)
        if path and not isinstance(target, Mapping):
            probe = _set(base, path, {PROBE_KEY: 1})
        else:
            probe = _set(base, [*path, PROBE_KEY], 1)
        answer = self._reason(probe)
        if answer is None:
            return None
        match = _ALLOWED.search(answer[1])
        if not match or PROBE_KEY not in answer[0]:
            return None
        return [name.strip() for name in match.group(1).split(",") if name.strip()]

    def kinds_of(self, base: dict[str, Any], path: list[str | int]) -> list[str]:
        """The choices of a ``kind`` field at ``path`` (empty if it has none)."""
        answer = self._reason(_set(base, path, "__nokind__"))
        if answer is None:
            return []
        match = _CHOICES.search(answer[1])
        if not match:
            return []
        return [
            re.sub(r"[\"'`]", "", k).strip() for k in re.split(r",\s*|\s+or\s+", match.group(1)) if k.strip()
        ]

    def complete(self, data: dict[str, Any]) -> dict[str, Any]:
        """``data`` with the fields the validator calls required filled with the first probe it accepts
        there (a gaussian density needs a mean and a sigma before its other checks run)."""
        filled: dict[str, int] = {}
        for _ in range(100):
            answer = self._reason(data)
            if answer is None:
                return data
            where, reason = answer
            if reason.startswith("required") and where not in filled:
                filled[where] = 0
            elif where in filled and filled[where] + 1 < len(PROBES):
                filled[where] += 1
            else:
                return data
            data = _set(data, _parse_dotted(where), PROBES[filled[where]])
        return data

    def leaf(self, base: dict[str, Any], path: list[str | int], only_with: str) -> FieldDoc:
        doc = FieldDoc(dotted(path), "", only_with=only_with)
        absent = _delete(_set(base, path, None), path)  # the field left out, the tables above it there
        missing = self._reason(absent)
        if missing is not None and missing[0].startswith(dotted(path)):
            doc.default = "required"
        else:
            try:
                doc.default = _show(self.resolved(self.validate(absent), path))
            except (KeyError, AttributeError, IndexError, TypeError, self.error):
                doc.default = "-"
        for value in PROBES:
            answer = self._reason(_set(base, path, value))
            if answer is None:
                doc.accepted.append(_show(value))
                continue
            if not answer[0].startswith(dotted(path)):
                continue  # refused elsewhere (another field's check depends on this one)
            rule = _strip(answer[1])
            if rule and rule not in doc.checks:
                doc.checks.append(rule)
        return doc

    def walk(
        self, base: dict[str, Any], path: list[str | int] | None = None, only_with: str = ""
    ) -> list[FieldDoc]:
        """Every field under ``path`` of ``base`` (a valid map), in the validator's order."""
        path = path or []
        names = self.fields_of(base, path)
        if names is None:
            return [self.leaf(base, path, only_with)]
        out: list[FieldDoc] = []
        here = _peek(base, path)
        if "kind" in names and path:
            kinds = self.kinds_of(base, [*path, "kind"])
            if kinds:
                found: dict[str, tuple[FieldDoc, list[str]]] = {}
                for kind in kinds:
                    variant = self.complete(
                        _set(base, path, {**(here if isinstance(here, Mapping) else {}), "kind": kind})
                    )
                    for name in self.fields_of(variant, path) or []:
                        for doc in self.walk(variant, [*path, name], only_with):
                            usable = not _unused(doc)
                            if doc.path not in found:
                                found[doc.path] = (doc, [kind] if usable else [])
                                continue
                            kept, with_kinds = found[doc.path]
                            if usable:
                                with_kinds.append(kind)
                                if _unused(kept):  # the kind that uses the field says its check
                                    found[doc.path] = (doc, with_kinds)
                for doc, with_kinds in found.values():
                    if with_kinds and len(with_kinds) < len(kinds) and not doc.path.endswith(".kind"):
                        shown = " or ".join(f'"{k}"' for k in with_kinds)
                        doc.only_with = doc.only_with or f"{dotted([*path, 'kind'])} = {shown}"
                    out.append(doc)
                return out
        for name in names:
            sub = [*path, name]
            value = here.get(name) if isinstance(here, Mapping) else None
            if isinstance(value, list) and value and isinstance(value[0], Mapping):
                out.extend(self.walk(base, [*sub, 0], only_with))
            else:
                out.extend(self.walk(base, sub, only_with))
        return out


def markdown_table(docs: list[FieldDoc], *, index_as: str = "[i]") -> str:
    """The reference table: field, default, what the validator refuses (its own words), accepted probes."""
    rows = ["| field | default | check (the validator's words) |", "|---|---|---|"]
    for doc in docs:
        name = doc.path.replace("[0]", index_as)
        check = "; ".join(doc.checks) or "any value of the probes"
        if doc.only_with:
            check += f" *(only with `{doc.only_with.replace('[0]', index_as)}`)*"
        default = doc.default.replace("|", "\\|")
        rows.append(f"| `{name}` | `{default}` | {check.replace('|', chr(92) + '|')} |")
    return "\n".join(rows) + "\n"
