"""The house: which part of the package may import which (read from the modules' import statements)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("swarm_runtime", "world_server", "drone_agent")


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _imports(path: Path) -> set[str]:
    """Every module that ``path`` imports, absolute (relative imports resolved), at any depth."""
    name = _module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                module = ".".join([*base, node.module] if node.module else base)
            else:
                module = node.module or ""
            found.add(module)
            # `from pkg import mod` imports pkg.mod when it is a module
            found.update(f"{module}.{alias.name}" for alias in node.names)
    return found


def _graph() -> dict[str, set[str]]:
    modules = {
        _module_name(p): p
        for pkg in PACKAGES
        for p in (ROOT / pkg).rglob("*.py")
        if "__pycache__" not in p.parts
    }
    return {name: {m for m in _imports(path) if m in modules} for name, path in modules.items()}


GRAPH = _graph()


def _part(module: str) -> str:
    """``swarm_runtime.control.cbf`` -> ``swarm_runtime.control``; root modules are their own part."""
    parts = module.split(".")
    if parts[0] == "swarm_runtime" and len(parts) > 2:
        return ".".join(parts[:2])
    return module if parts[0] == "swarm_runtime" else parts[0]


def test_graph_covers_the_package() -> None:
    assert "swarm_runtime.control.cbf" in GRAPH and "swarm_runtime.wire.messages" in GRAPH
    assert "swarm_runtime.control.cbf" in GRAPH["swarm_runtime.control.controller"]


def test_control_imports_only_control_and_the_errors() -> None:
    for module, deps in GRAPH.items():
        if _part(module) == "swarm_runtime.control":
            bad = {d for d in deps if _part(d) not in ("swarm_runtime.control", "swarm_runtime.errors")}
            bad.discard("swarm_runtime")  # the package's __init__ holds only the errors and the version
            assert not bad, f"{module} imports {sorted(bad)}"


def _wings() -> list[str]:
    """Every part that holds modules of its own: each sub-package of swarm_runtime, world_server and
    drone_agent (the root modules, errors.py, process.py..., are one module each and cannot circle)."""
    return sorted({_part(m) for m in GRAPH if _part(m) != m or m in ("world_server", "drone_agent")})


def _cycle_in(part: str) -> list[str] | None:
    """One import circle among the modules of ``part`` (at any depth: imports inside functions count), as
    the list of modules around it, or None. The part's own ``__init__``, which re-exports its modules, is
    left out, and so is a module's import of a package above it (``from . import style`` in
    ``bag/plots/barriers.py``): Python has begun that package before the module, so no order is at stake."""

    def above(d: str, m: str) -> bool:
        return m.startswith(f"{d}.")

    modules = {
        m: sorted(d for d in deps if _part(d) == part and d not in (m, part) and not above(d, m))
        for m, deps in GRAPH.items()
        if _part(m) == part and m != part
    }
    state: dict[str, int] = {}  # 1 on the current path, 2 done
    path: list[str] = []

    def visit(m: str) -> list[str] | None:
        state[m] = 1
        path.append(m)
        for d in modules.get(m, ()):
            if state.get(d) == 1:
                return [*path[path.index(d) :], d]
            if d not in state and (found := visit(d)):
                return found
        path.pop()
        state[m] = 2
        return None

    for start in sorted(modules):
        if start not in state and (found := visit(start)):
            return found
    return None


#: Wings with a circle that an engineer is removing now (issue 23: the hardware file as plain data and a
#: backend registry, branch `vsup`); each is a strict xfail, so the test fails the day the circle is gone
#: and the entry must then be deleted.
CIRCLES_BEING_REMOVED: dict[str, str] = {}


def _wing_param(part: str):
    reason = CIRCLES_BEING_REMOVED.get(part)
    return pytest.param(part, marks=pytest.mark.xfail(strict=True, reason=reason)) if reason else part


def test_the_wings_are_found() -> None:
    wings = _wings()
    for part in ("swarm_runtime.control", "swarm_runtime.hardware", "swarm_runtime.cli", "world_server"):
        assert part in wings, wings


@pytest.mark.parametrize("part", [_wing_param(p) for p in _wings()])
def test_no_import_cycle_among_the_modules_of_a_wing(part: str) -> None:
    """No two modules of a wing import each other, directly or through others (issue 17: control's barrier
    and cbf did; scenario's schema and validate did; issue 23: every wing, hardware's six-file circle)."""
    cycle = _cycle_in(part)
    assert cycle is None, f"import circle in {part}: {' -> '.join(cycle)}"


def test_the_cycle_finder_finds_a_cycle() -> None:
    """The finder is not blind: a made-up two-module circle is found."""
    GRAPH["swarm_runtime.control._probe_a"] = {"swarm_runtime.control._probe_b"}
    GRAPH["swarm_runtime.control._probe_b"] = {"swarm_runtime.control._probe_a"}
    try:
        assert _cycle_in("swarm_runtime.control") is not None
    finally:
        del GRAPH["swarm_runtime.control._probe_a"], GRAPH["swarm_runtime.control._probe_b"]


#: No module over ~500 lines (issue 23): the "~" is 10 %, so a module of 510 lines passes and one of 582
#: does not (the issue's offenders were 573 to 882 lines).
MAX_MODULE_LINES = 550

#: Modules over the limit that another engineer is splitting now (issue 23); the lead empties this at merge.
#: An entry that is no longer over the limit fails the test, so the list cannot go stale.
BEING_SPLIT = {
}


def _module_lines() -> dict[str, int]:
    return {m: len(p.read_text(encoding="utf-8").splitlines()) for m, p in _paths().items()}


def test_no_module_is_over_about_500_lines() -> None:
    lines = _module_lines()
    over = {m: n for m, n in lines.items() if n > MAX_MODULE_LINES and m not in BEING_SPLIT}
    listed = ", ".join(f"{m} ({n})" for m, n in sorted(over.items(), key=lambda kv: -kv[1]))
    assert not over, f"modules over {MAX_MODULE_LINES} lines (split them along their concepts): {listed}"
    done = sorted(m for m in BEING_SPLIT if lines.get(m, 0) <= MAX_MODULE_LINES)
    assert not done, f"split already: delete {done} from BEING_SPLIT"


@pytest.mark.parametrize("part", ["swarm_runtime.control", "swarm_runtime.wire"])
def test_no_transport_or_file_library_where_it_does_not_belong(part: str) -> None:
    banned = {"zenoh", "mcap"} if part == "swarm_runtime.control" else {"mcap"}
    for module, path in ((m, p) for m, p in _paths().items() if _part(m) == part):
        third_party = {i.split(".")[0] for i in _imports(path)}
        assert not third_party & banned, f"{module} imports {sorted(third_party & banned)}"


def test_wire_does_not_import_bag() -> None:
    for module, deps in GRAPH.items():
        if _part(module) == "swarm_runtime.wire":
            assert not {d for d in deps if _part(d) == "swarm_runtime.bag"}, module


def test_world_and_agent_never_import_each_other() -> None:
    for module, deps in GRAPH.items():
        top = module.split(".")[0]
        other = {"world_server": "drone_agent", "drone_agent": "world_server"}.get(top)
        if other:
            assert not {d for d in deps if d.split(".")[0] == other}, module


def test_no_cycle_between_the_parts() -> None:
    parts: dict[str, set[str]] = {}
    for module, deps in GRAPH.items():
        parts.setdefault(_part(module), set()).update(_part(d) for d in deps if _part(d) != _part(module))
    subpackages = {
        p
        for p in parts
        if p.count(".") == 1 and p.split(".")[1] in ("control", "wire", "bag", "sweep", "hardware")
    }
    for a in subpackages:
        seen, stack = set(), [d for d in parts[a] if d in subpackages]
        while stack:
            b = stack.pop()
            assert b != a, f"{a} imports itself back through {sorted(seen)}"
            if b not in seen:
                seen.add(b)
                stack.extend(d for d in parts.get(b, ()) if d in subpackages)


HARDWARE_MAY_IMPORT = (
    "swarm_runtime.hardware",
    "swarm_runtime.control",
    "swarm_runtime.dynamics",  # the fake vehicles fly the world's lag model
    "swarm_runtime.errors",
    "swarm_runtime.scenario",
    "swarm_runtime.process",
)


def test_the_hardware_wing_imports_only_control_errors_scenario_and_process() -> None:
    assert "swarm_runtime.hardware.mavlink" in GRAPH and "swarm_runtime.hardware.crazyflie" in GRAPH
    for module, deps in GRAPH.items():
        if _part(module) == "swarm_runtime.hardware":
            bad = {d for d in deps if _part(d) not in HARDWARE_MAY_IMPORT}
            bad.discard("swarm_runtime")
            assert not bad, f"{module} imports {sorted(bad)}"


def test_the_plants_are_pure() -> None:
    """swarm_runtime.dynamics (the world's, the engine's and the fakes' plants) imports nothing of the
    package but the errors (and the scenario's plant table, for type hints only): no Zenoh, no files."""
    assert "swarm_runtime.dynamics.lag" in GRAPH
    for module, path in _paths().items():
        if _part(module) != "swarm_runtime.dynamics":
            continue
        bad = {d for d in GRAPH[module] if _part(d) not in ("swarm_runtime.dynamics", "swarm_runtime.errors")}
        bad -= {"swarm_runtime", "swarm_runtime.scenario.plant", "swarm_runtime.scenario"}
        assert not bad, f"{module} imports {sorted(bad)}"
        third_party = {i.split(".")[0] for i in _imports(path)}
        assert not third_party & {"zenoh", "mcap", "msgpack"}, module


def test_cflib_is_imported_only_by_the_crazyflie_backend() -> None:
    """cflib is GPL and an optional extra: nothing else may need it."""
    importers = {m for m, p in _paths().items() if "cflib" in {i.split(".")[0] for i in _imports(p)}}
    assert importers == {"swarm_runtime.hardware.crazyflie"}


def test_the_crazyflie_backend_imports_cflib_lazily() -> None:
    """Importing the module (as build_sink does) must not need cflib: every cflib import is in a function."""
    path = _paths()["swarm_runtime.hardware.crazyflie"]
    tree = ast.parse(path.read_text(encoding="utf-8"))
    for node in tree.body:
        if isinstance(node, ast.Import | ast.ImportFrom):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else [node.module or ""]
            assert not any(n.split(".")[0] == "cflib" for n in names), ast.dump(node)


def _paths() -> dict[str, Path]:
    return {
        _module_name(p): p
        for pkg in PACKAGES
        for p in (ROOT / pkg).rglob("*.py")
        if "__pycache__" not in p.parts
    }
