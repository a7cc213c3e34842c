"""Sweep files: which randomized lockstep runs to make, validated; the built-in sweeps live in ``sweeps/``.

A sweep file (TOML) names what varies: the drone counts, the seeds per count, the room, the density, the
duration and dt, how the random starts are drawn, and the variants to compare, each a partial scenario
merged over the base (dotted keys name scenario fields)::

    name = "standard"
    description = "one line"
    base = "paper-coverage"          # optional: a scenario (built-in or file) giving gains and task
    counts = [3, 4, 6, 8, 10, 12]    # drone counts
    seeds = 17                       # seeds per count: first_seed .. first_seed + seeds - 1
    first_seed = 0
    duration = 40.0                  # s of sim time per run
    dt = 0.02
    room = [[0, 0], [10, 0], [10, 6], [0, 6]]
    density = { kind = "uniform" }

    [starts]                         # swarm_runtime.sweep.starts.StartSpec; every field optional
    margin = 0.5
    min_separation = 0.75            # default 1.5 D
    headings = "random"              # or "facing"
    require = "connected"            # or "complete"

    [variants.paper]
    world.proximity_range = 0.0
    cbf.relaxation = "uniform"

A variant may set any scenario table (``world``, ``cbf``, ``task``, ``sensor``, ...) but the drones, the
name and the seed, which are the sweep's; the scenario validator checks what it sets. Optional ``levels``
are a second axis of named overrides (sensor levels, typically), crossed with the variants: every
variant runs at every level, the level merged over the variant (``cross = ["levels", "variants"]``
merges the other way round)::

    cross = ["variants", "levels"]   # the default when [levels] is given

    [levels.perfect]                 # an empty level: the variant as it is

    [levels.poor]
    sensor.camera = { bearing_std_deg = 2.0, range_std = 0.1, p_detect = 0.8 }

A run is then labelled with its variant and its level (``results.csv``'s ``level`` column, empty without
levels).

Every field is checked on load; the first problem raises :class:`SweepError` naming the field
(``counts[2]``, ``variants.safe.cbf.relaxation``...), and ``swarm sweep`` exits 2 with that one line.
"""

from __future__ import annotations

import copy
import math
import pathlib
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import resources
from typing import Any

from swarm_runtime.control.cbf import CbfParams
from swarm_runtime.errors import ScenarioError, SwarmError
from swarm_runtime.scenario import Scenario, load_scenario, scenario_from_map
from swarm_runtime.scenario.overrides import Setting, set_in_map
from swarm_runtime.sweep.starts import HEADINGS, REQUIREMENTS, StartSpec, random_start

__all__ = [
    "RunSpec",
    "Sweep",
    "SweepError",
    "builtin_sweeps",
    "load_sweep",
    "sweep_from_map",
]

_TOP_FIELDS = (
    "name",
    "description",
    "base",
    "counts",
    "seeds",
    "first_seed",
    "duration",
    "dt",
    "room",
    "density",
    "starts",
    "variants",
    "levels",
    "cross",
)
_START_FIELDS = (
    "margin",
    "min_separation",
    "headings",
    "heading_noise_deg",
    "cluster_radius",
    "require",
    "max_tries",
)
#: Scenario keys a variant or level may not set: the sweep's own (any other is the scenario validator's).
SWEEP_OWNED = ("name", "seed", "drones", "description")
#: The axes a sweep crosses, in the order their overrides are merged by default.
AXES = ("variants", "levels")
#: Largest number of runs one sweep file may ask for.
MAX_RUNS = 100_000


class SweepError(SwarmError):
    """A sweep file is invalid.

    Attributes
    ----------
    field : str
        Dotted path of the offending field, e.g. ``counts[1]`` or ``variants.safe.cbf.relaxation``.
    reason : str
        Why the value was rejected.
    """

    def __init__(self, field: str, reason: str) -> None:
        self.field = field
        self.reason = reason
        super().__init__(f"{field}: {reason}")


@dataclass(frozen=True)
class RunSpec:
    """One run of a sweep: what to run and how to label it (picklable, sent to worker processes).

    Parameters
    ----------
    variant : str
        The variant's name.
    n : int
        Number of drones.
    seed : int
        The start's seed.
    scenario_toml : str
        The run's full scenario, as TOML text (``swarm run`` accepts it as a file).
    level : str
        The level's name (``""`` in a sweep without levels).
    """

    variant: str
    n: int
    seed: int
    scenario_toml: str
    level: str = ""

    @property
    def needs_physics(self) -> bool:
        """Whether the run's plant is crazyflow, which needs the optional extra ``physics``."""
        plant = tomllib.loads(self.scenario_toml).get("plant", {})
        return isinstance(plant, dict) and plant.get("kind") == "crazyflow"

    @property
    def name(self) -> str:
        """``<variant>[-<level>]-n<N>-s<seed>``: the run's label and file stem."""
        label = f"{self.variant}-{self.level}" if self.level else self.variant
        return f"{label}-n{self.n}-s{self.seed}"


@dataclass(frozen=True)
class Sweep:
    """A validated sweep file. Build one with :func:`load_sweep` or :func:`sweep_from_map`."""

    name: str
    description: str
    base: Scenario | None
    counts: tuple[int, ...]
    seeds: tuple[int, ...]
    duration: float
    dt: float
    room: tuple[tuple[float, float], ...]
    density: dict[str, Any]
    starts: StartSpec
    variants: dict[str, dict[str, Any]] = field(default_factory=dict)
    levels: dict[str, dict[str, Any]] = field(default_factory=dict)
    cross: tuple[str, ...] = AXES
    #: ``--set KEY=VALUE`` of ``swarm sweep``, applied to every run after its variant and level.
    settings: tuple[Setting, ...] = ()

    @property
    def size(self) -> int:
        """Number of runs: counts x seeds x variants (x levels)."""
        return len(self.counts) * len(self.seeds) * len(self.variants) * max(1, len(self.levels))

    @property
    def level_names(self) -> tuple[str, ...]:
        """The levels, or ``("",)`` for a sweep without levels."""
        return tuple(self.levels) or ("",)

    @property
    def safe_distance(self) -> float:
        """D of the first variant, m (the starts keep 1.5 D by default)."""
        cbf = self._base_map(next(iter(self.variants))).get("cbf", {})
        return float(cbf.get("safe_distance", CbfParams().safe_distance))

    def scenario(self, variant: str, n: int, seed: int, level: str = "") -> Scenario:
        """The scenario of one run: the base, the sweep's room, density and timing, the variant and the
        level, the start.

        Raises
        ------
        swarm_runtime.sweep.starts.StartError
            If no feasible start is found for ``(n, seed)``.
        """
        return self._scenario_at(variant, n, seed, level, random_start(n, seed, self.starts))

    def _scenario_at(
        self, variant: str, n: int, seed: int, level: str, poses: list[tuple[float, float, float]]
    ) -> Scenario:
        data = self._base_map(variant, level)
        label = f"{variant}-{level}" if level else variant
        data["name"] = f"{self.name}-{label}-n{n}-s{seed}"
        data["seed"] = seed
        data["drones"] = [{"id": i, "pose": list(p)} for i, p in enumerate(poses)]
        return scenario_from_map(data, source="<sweep>")

    def runs(self) -> list[RunSpec]:
        """Every run of the sweep, largest drone counts first (the longest runs start first)."""
        out = []
        for n in sorted(self.counts, reverse=True):
            for seed in self.seeds:
                # One draw per (n, seed): every variant and level starts there (the sensing sweep's 720
                # runs share 60 starts; drawing each run's took most of the 24 s before the first run).
                poses = random_start(n, seed, self.starts)
                for variant in self.variants:
                    for level in self.level_names:
                        toml = self._scenario_at(variant, n, seed, level, poses).to_toml()
                        out.append(RunSpec(variant, n, seed, toml, level))
        return out

    def _base_map(self, variant: str, level: str = "") -> dict[str, Any]:
        data = self.base.to_map() if self.base is not None else {}
        data.pop("drones", None)
        data["description"] = f"sweep {self.name}, variant {variant}" + (f", level {level}" if level else "")
        data["dt"], data["duration"], data["mode"] = self.dt, self.duration, "lockstep"
        data.setdefault("world", {})["bounds"] = [list(p) for p in self.room]
        data.setdefault("task", {})["density"] = copy.deepcopy(self.density)
        overrides = {"variants": self.variants[variant], "levels": self.levels.get(level, {})}
        for axis in self.cross:
            data = _merge(data, overrides[axis])
        for setting in self.settings:
            set_in_map(data, setting.key, setting.value)
        return data


def _merge(base: dict[str, Any], override: Mapping[str, Any]) -> dict[str, Any]:
    """``base`` with ``override`` merged in table by table (a non-table value replaces)."""
    out = copy.deepcopy(base)
    for key, value in override.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping) and key != "density":
            out[key] = _merge(dict(out[key]), value)
        else:
            out[key] = copy.deepcopy(value)
    return out


# ------------------------------------------------------------------------------------------- validation


def _show(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _int(value: Any, name: str, minimum: int, maximum: int = 2**31) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise SweepError(name, f"expected an integer, got {_show(value)}")
    if not minimum <= value <= maximum:
        raise SweepError(name, f"must be an integer in [{minimum}, {maximum}], got {value}")
    return value


def _number(value: Any, name: str, *, positive: bool = False, minimum: float | None = None) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise SweepError(name, f"expected a finite number, got {_show(value)}")
    if positive and value <= 0:
        raise SweepError(name, f"must be > 0, got {value}")
    if minimum is not None and value < minimum:
        raise SweepError(name, f"must be >= {minimum}, got {value}")
    return float(value)


def _table(value: Any, name: str, allowed: tuple[str, ...] | None) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise SweepError(name or "<sweep>", f"expected a table, got {_show(value)}")
    for key in value:
        if allowed is not None and key not in allowed:
            where = f"{name}.{key}" if name else key
            raise SweepError(where, f"unknown field; allowed here: {', '.join(allowed)}")
    return value


def _counts(value: Any) -> tuple[int, ...]:
    if not isinstance(value, list) or not value:
        raise SweepError("counts", f"expected a non-empty array of drone counts, got {_show(value)}")
    counts = tuple(_int(v, f"counts[{i}]", 1, 1000) for i, v in enumerate(value))
    if len(set(counts)) != len(counts):
        raise SweepError("counts", f"repeated drone count in {list(counts)}")
    return counts


def _starts(value: Any, safe_distance: float, beta_deg: float, detection_range: float, room) -> StartSpec:
    table = _table(value, "starts", _START_FIELDS)
    kwargs: dict[str, Any] = {
        "bounds": room,
        "beta_deg": beta_deg,
        "detection_range": detection_range,
        "min_separation": 1.5 * safe_distance,
    }
    for key in ("margin", "min_separation", "heading_noise_deg"):
        if key in table:
            kwargs[key] = _number(table[key], f"starts.{key}", minimum=0.0)
    if "cluster_radius" in table:
        kwargs["cluster_radius"] = _number(table["cluster_radius"], "starts.cluster_radius", positive=True)
    if "max_tries" in table:
        kwargs["max_tries"] = _int(table["max_tries"], "starts.max_tries", 1, 10_000_000)
    for key, choices in (("headings", HEADINGS), ("require", REQUIREMENTS)):
        if key in table:
            if table[key] not in choices:
                raise SweepError(
                    f"starts.{key}", f"must be one of {', '.join(choices)}; got {_show(table[key])}"
                )
            kwargs[key] = table[key]
    if kwargs["min_separation"] < safe_distance:
        raise SweepError(
            "starts.min_separation",
            f"must be >= cbf.safe_distance = {safe_distance} m (a start must be safe)",
        )
    return StartSpec(**kwargs)


def _overrides(value: Any, axis: str) -> dict[str, dict[str, Any]]:
    """The named override tables of ``variants`` or ``levels``: names checked, the sweep's own keys refused."""
    out: dict[str, dict[str, Any]] = {}
    for vname, override in _table(value, axis, None).items():
        if not re.fullmatch(r"[A-Za-z0-9_-]+", vname):
            raise SweepError(f"{axis}.{vname}", f"a {axis[:-1]} name is letters, digits, '_' or '-'")
        table = _table(override, f"{axis}.{vname}", None)
        for key in table:
            if key in SWEEP_OWNED:
                raise SweepError(f"{axis}.{vname}.{key}", "set by the sweep, not by a variant or level")
        out[vname] = dict(table)
    return out


def _cross(value: Any) -> tuple[str, ...]:
    if not isinstance(value, list) or sorted(value) != sorted(AXES):
        raise SweepError("cross", f"must list {' and '.join(AXES)} (in merge order), got {_show(value)}")
    return tuple(value)


def sweep_from_map(data: Mapping[str, Any], *, default_name: str = "sweep") -> Sweep:
    """Validate a sweep map (the TOML structure) and build the :class:`Sweep`.

    Raises
    ------
    SweepError
        On the first invalid, unknown or missing field, naming it.
    """
    _table(data, "", _TOP_FIELDS)
    name = data.get("name", default_name)
    if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9_.-]+", name):
        raise SweepError("name", f"must be letters, digits, '_', '.' or '-', got {_show(name)}")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise SweepError("description", f"expected a string, got {_show(description)}")
    base = None
    if "base" in data:
        if not isinstance(data["base"], str):
            raise SweepError("base", f"expected a scenario name or file, got {_show(data['base'])}")
        try:
            base = load_scenario(data["base"])
        except ScenarioError as exc:
            raise SweepError("base", str(exc)) from None
    for key in ("counts", "seeds", "variants"):
        if key not in data:
            raise SweepError(key, "required")
    counts = _counts(data["counts"])
    first_seed = _int(data.get("first_seed", 0), "first_seed", 0, 2**62)
    seeds = tuple(range(first_seed, first_seed + _int(data["seeds"], "seeds", 1, MAX_RUNS)))
    duration = _number(data.get("duration", base.duration if base else 60.0), "duration", positive=True)
    dt = _number(data.get("dt", base.dt if base else 0.02), "dt", positive=True)
    if duration < dt:
        raise SweepError("duration", f"must be >= dt = {dt} s, got {duration}")
    reference = (
        base
        if base is not None
        else scenario_from_map({"name": "x", "drones": [{"id": 0, "pose": [1, 1, 0]}]})
    )
    room_raw = data.get("room", [list(p) for p in reference.world.bounds])
    density = data.get("density", reference.task.density.to_map())
    try:
        xs, ys = [float(p[0]) for p in room_raw], [float(p[1]) for p in room_raw]
        inside = [sum(xs) / len(xs), sum(ys) / len(ys), 0.0]  # a convex polygon holds its vertices' mean
    except (TypeError, ValueError, IndexError, ZeroDivisionError):
        inside = [0.0, 0.0, 0.0]  # the validator names what is wrong with the room
    probe = {"name": "probe", "world": {"bounds": room_raw}, "task": {"density": density}}
    try:  # the room and the density are checked by the scenario validator itself
        room = scenario_from_map({**probe, "drones": [{"id": 0, "pose": inside}]}).world.bounds
    except ScenarioError as exc:
        for prefix, name in (("world.bounds", "room"), ("task.density", "density")):
            if exc.field.startswith(prefix):
                raise SweepError(name + exc.field[len(prefix) :], exc.reason) from None
        raise SweepError("room", exc.reason) from None
    variants = _overrides(data["variants"], "variants")
    if not variants:
        raise SweepError("variants", "name at least one variant, e.g. [variants.paper]")
    levels = _overrides(data.get("levels", {}), "levels")
    if "levels" in data and not levels:
        raise SweepError("levels", "name at least one level, e.g. [levels.perfect], or leave levels out")
    if "cross" in data and not levels:
        raise SweepError("cross", "crosses the variants with [levels]: define some")
    cross = _cross(data["cross"]) if "cross" in data else AXES
    if len(counts) * len(seeds) * len(variants) * max(1, len(levels)) > MAX_RUNS:
        raise SweepError("seeds", f"the sweep asks for more than {MAX_RUNS} runs")
    sweep = Sweep(
        name, description, base, counts, seeds, duration, dt, room, dict(density), StartSpec(), variants,
        levels, cross,
    )  # fmt: skip
    # Each variant (at each level) must give a valid scenario; the field is named under the variant, or
    # under the level when the level set it.
    centre = (sum(p[0] for p in room) / len(room), sum(p[1] for p in room) / len(room))
    resolved = {}
    for vname in variants:
        for level in sweep.level_names:
            trial = {
                **sweep._base_map(vname, level),
                "name": "probe",
                "drones": [{"id": 0, "pose": [*centre, 0.0]}],
            }
            try:
                resolved[vname, level] = scenario_from_map(trial)
            except ScenarioError as exc:
                owner = (
                    f"levels.{level}" if level and _sets(levels[level], exc.field) else f"variants.{vname}"
                )
                raise SweepError(f"{owner}.{exc.field}", exc.reason) from None
    first = next(iter(resolved.values()))
    starts = _starts(
        data.get("starts", {}), first.cbf.safe_distance, first.cbf.beta_deg, first.world.detection_range, room
    )
    return Sweep(
        name,
        description,
        base,
        counts,
        seeds,
        duration,
        dt,
        room,
        dict(density),
        starts,
        variants,
        levels,
        cross,
    )


def _sets(override: Mapping[str, Any], dotted: str) -> bool:
    """Whether ``override`` sets the scenario field ``dotted`` (or a table above or below it)."""
    node: Any = override
    for part in dotted.split("."):
        part = part.split("[")[0]
        if not isinstance(node, Mapping):
            return True
        if part not in node:
            return False
        node = node[part]
    return True


# ------------------------------------------------------------------------------------------- loading


def _builtin_dir() -> Any:
    return resources.files("swarm_runtime").joinpath("sweeps")


def builtin_sweeps() -> list[str]:
    """Names of the built-in sweep files, sorted."""
    directory = _builtin_dir()
    if not directory.is_dir():
        return []
    return sorted(p.name[: -len(".toml")] for p in directory.iterdir() if p.name.endswith(".toml"))


def load_sweep(name_or_path: str) -> Sweep:
    """Load a built-in sweep by name (``standard``) or a sweep file by path.

    Raises
    ------
    SweepError
        ``field="sweep"`` if there is no such built-in or file, ``"<toml>"`` on a syntax error, else as
        :func:`sweep_from_map`.
    """
    text = str(name_or_path)
    looks_like_path = "/" in text or "\\" in text or text.endswith(".toml")
    if not looks_like_path and text in builtin_sweeps():
        content, stem = _builtin_dir().joinpath(f"{text}.toml").read_text(encoding="utf-8"), text
    else:
        path = pathlib.Path(text)
        if not path.is_file():
            raise SweepError(
                "sweep", f"no sweep file or built-in sweep {text!r}; built-ins: {', '.join(builtin_sweeps())}"
            )
        try:
            content, stem = path.read_text(encoding="utf-8"), path.stem
        except (OSError, UnicodeDecodeError) as exc:
            raise SweepError("sweep", f"cannot read {text}: {exc}") from None
    try:
        data = tomllib.loads(content)
    except tomllib.TOMLDecodeError as exc:
        raise SweepError("<toml>", f"invalid TOML in {text}: {exc}") from None
    return sweep_from_map(data, default_name=re.sub(r"[^A-Za-z0-9_.-]", "-", stem))
