"""The checks of one scenario field: each returns the value in its Python type or raises
:class:`~swarm_runtime.errors.ScenarioError` naming the field (its dotted path, e.g. ``cbf.beta_deg``)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from swarm_runtime.errors import ScenarioError

#: Largest integer accepted for ``seed`` and drone ids (TOML integers are 64-bit signed).
MAX_INT = 2**63 - 1
#: Tolerance, metres, for "on the boundary" of the room.
GEOM_EPS = 1e-9

Point = tuple[float, float]


def join(prefix: str, key: str) -> str:
    """The dotted path of ``key`` below ``prefix`` (``""`` is the top level)."""
    return f"{prefix}.{key}" if prefix else key


def show(value: Any) -> str:
    """A value as an error message quotes it (TOML spelling of booleans, cut at 80 characters)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def type_name(value: Any) -> str:
    """The TOML name of a value's type."""
    return {bool: "boolean", int: "integer", float: "float", str: "string", list: "array", dict: "table"}.get(
        type(value), type(value).__name__
    )


def mapping(value: Any, field_name: str) -> Mapping[str, Any]:
    """``value`` if it is a table."""
    if not isinstance(value, Mapping):
        raise ScenarioError(field_name or "<map>", f"expected a table, got {type_name(value)} {show(value)}")
    return value


def table(value: Any, field_name: str, allowed: tuple[str, ...]) -> Mapping[str, Any]:
    """``value`` if it is a table whose keys are all in ``allowed``."""
    for key in mapping(value, field_name):
        if not isinstance(key, str) or key not in allowed:
            raise ScenarioError(
                join(field_name, str(key)), f"unknown field; allowed here: {', '.join(allowed)}"
            )
    return value


def number(value: Any, field_name: str) -> float:
    """A finite int or float (not a boolean), as a float."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ScenarioError(field_name, f"expected a number, got {type_name(value)} {show(value)}")
    try:
        out = float(value)
    except OverflowError:
        raise ScenarioError(field_name, f"number too large: {show(value)}") from None
    if not math.isfinite(out):
        raise ScenarioError(field_name, f"must be finite, got {show(value)}")
    return out


def _signed(value: Any, field_name: str, unit: str, *, zero_allowed: bool) -> float:
    out = number(value, field_name)
    if out < 0.0 or (out == 0.0 and not zero_allowed):
        raise ScenarioError(field_name, f"must be {'>=' if zero_allowed else '>'} 0{unit}, got {show(value)}")
    return out


def positive(value: Any, field_name: str, unit: str = "") -> float:
    """A number > 0 (``unit`` is quoted in the error, e.g. ``" m"``)."""
    return _signed(value, field_name, unit, zero_allowed=False)


def non_negative(value: Any, field_name: str, unit: str = "") -> float:
    """A number >= 0."""
    return _signed(value, field_name, unit, zero_allowed=True)


def integer(value: Any, field_name: str, minimum: int) -> int:
    """An integer (not a boolean) in ``[minimum, MAX_INT]``."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise ScenarioError(field_name, f"expected an integer, got {type_name(value)} {show(value)}")
    if value < minimum:
        raise ScenarioError(field_name, f"must be an integer >= {minimum}, got {value}")
    if value > MAX_INT:
        raise ScenarioError(field_name, f"must be <= {MAX_INT}, got {value}")
    return int(value)


def string(value: Any, field_name: str) -> str:
    """A string."""
    if not isinstance(value, str):
        raise ScenarioError(field_name, f"expected a string, got {type_name(value)} {show(value)}")
    return value


def boolean(value: Any, field_name: str) -> bool:
    """A boolean."""
    if not isinstance(value, bool):
        raise ScenarioError(field_name, f"expected a boolean, got {type_name(value)} {show(value)}")
    return value


def choice(value: Any, field_name: str, choices: tuple[str, ...]) -> str:
    """One of the strings ``choices``."""
    text = string(value, field_name)
    if text not in choices:
        raise ScenarioError(field_name, f"must be one of {', '.join(choices)}; got {text!r}")
    return text


def vector(value: Any, field_name: str, n: int, what: str) -> tuple[float, ...]:
    """An array of ``n`` finite numbers (``what`` names it in the error, e.g. ``"a point [x, y]"``)."""
    if (
        not isinstance(value, list | tuple)
        or len(value) != n
        or any(isinstance(v, bool) or not isinstance(v, int | float) for v in value)
    ):
        raise ScenarioError(field_name, f"expected {what} ({n} numbers), got {show(value)}")
    return tuple(number(v, field_name) for v in value)


def point(value: Any, field_name: str) -> Point:
    """A point ``[x, y]``."""
    x, y = vector(value, field_name, 2, "a point [x, y]")
    return (x, y)


def wrap_angle(theta: float) -> float:
    """theta wrapped to (-pi, pi] (idempotent on values already in range)."""
    wrapped = math.remainder(theta, 2.0 * math.pi)
    return math.pi if wrapped <= -math.pi else wrapped


def _cross(o: Point, a: Point, b: Point) -> float:
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])


def convex_polygon(value: Any, field_name: str) -> tuple[Point, ...]:
    """A convex polygon of at least 3 points with non-zero area, returned counter-clockwise (a clockwise
    one is reversed, its first point kept first)."""
    if not isinstance(value, list | tuple):
        raise ScenarioError(field_name, f"expected an array of [x, y] points, got {show(value)}")
    points = [point(p, f"{field_name}[{i}]") for i, p in enumerate(value)]
    if len(points) < 3:
        raise ScenarioError(field_name, f"a polygon needs at least 3 points, got {len(points)}")
    n = len(points)
    area2 = sum(
        points[i][0] * points[(i + 1) % n][1] - points[(i + 1) % n][0] * points[i][1] for i in range(n)
    )
    scale = max(max(abs(c) for p in points for c in p), 1.0)
    if abs(area2) <= 1e-12 * scale * scale:
        raise ScenarioError(field_name, "polygon has zero area")
    if area2 < 0.0:  # clockwise: reverse, keeping the first point first
        points = [points[0], *points[:0:-1]]
    turning = 0.0
    for i in range(n):
        a, b, c = points[i - 1], points[i], points[(i + 1) % n]
        e1 = (b[0] - a[0], b[1] - a[1])
        e2 = (c[0] - b[0], c[1] - b[1])
        len1, len2 = math.hypot(*e1), math.hypot(*e2)
        if len1 == 0.0 or len2 == 0.0:
            raise ScenarioError(field_name, f"repeated vertex {list(b)}")
        cross = e1[0] * e2[1] - e1[1] * e2[0]
        dot = e1[0] * e2[0] + e1[1] * e2[1]
        eps = 1e-12 * len1 * len2
        if cross < -eps or (abs(cross) <= eps and dot < 0.0):
            raise ScenarioError(field_name, f"polygon is not convex (at vertex {list(b)})")
        turning += math.atan2(max(cross, 0.0), dot)
    if abs(turning - 2.0 * math.pi) > 1e-6:
        raise ScenarioError(field_name, "polygon is not convex (it winds more than once)")
    return tuple((float(x), float(y)) for x, y in points)


def inside(p: Point, bounds: tuple[Point, ...]) -> bool:
    """Whether ``p`` lies in the closed convex CCW polygon ``bounds``."""
    n = len(bounds)
    for i in range(n):
        a, b = bounds[i], bounds[(i + 1) % n]
        length = math.hypot(b[0] - a[0], b[1] - a[1])
        if _cross(a, b, p) < -GEOM_EPS * length:
            return False
    return True
