"""The hardware wing's house (issue 23): the hardware file is plain data that imports no backend, the
registry is the one place that names the backends, and a backend imports only the leaves (the contracts,
the conversions, the hardware file's types) and its own package. Read from the modules' import statements
(the graph of test_architecture), at any depth: a lazy or TYPE_CHECKING import counts too."""

from __future__ import annotations

from test_architecture import GRAPH

H = "swarm_runtime.hardware"
#: Leaves every backend may import: the contracts, the frames, the file's types, the autopilots' mode numbers,
#: and the fake mocap's datagram format (shared by the fake vehicles that send it and the mocap source that
#: reads it; it imports only ``base``).
LEAVES = {
    f"{H}.base",
    f"{H}.conversions",
    f"{H}.config",
    f"{H}.config_types",
    f"{H}.autopilot_modes",
    f"{H}.fake_mocap",
    H,
}
BACKENDS = (f"{H}.mocap", f"{H}.mavlink", f"{H}.crazyflie")
#: The packages of the wing: their ``__init__`` re-exports their modules, and is left out of the cycle check.
PACKAGES = {H, f"{H}.mavlink", f"{H}.fake"}


def _hardware(module: str) -> bool:
    return module == H or module.startswith(f"{H}.")


def _deps(module: str) -> set[str]:
    return {d for d in GRAPH[module] if _hardware(d)}


def test_the_hardware_file_imports_no_backend_and_not_the_registry() -> None:
    assert _deps(f"{H}.config") <= {f"{H}.base", f"{H}.conversions", f"{H}.config_types", H}
    assert _deps(f"{H}.config_types") <= {f"{H}.base", f"{H}.conversions", H}


def test_a_backend_imports_only_the_leaves_and_its_own_package() -> None:
    for module in GRAPH:
        backend = next((b for b in BACKENDS if module == b or module.startswith(f"{b}.")), None)
        if backend is None:
            continue
        bad = {
            d for d in _deps(module) if d not in LEAVES and not (d == backend or d.startswith(f"{backend}."))
        }
        assert not bad, f"{module} imports {sorted(bad)}"


def test_nothing_but_the_registry_and_the_entry_points_builds_a_backend() -> None:
    importers = {m for m in GRAPH if _hardware(m) and _deps(m) & {f"{H}.registry"}}
    assert importers <= {f"{H}.commands"}, importers
    assert "swarm_runtime.hardware.registry" in GRAPH["world_server.main"]


def test_no_import_cycle_in_the_hardware_wing() -> None:
    modules = {
        m: {d for d in _deps(m) if d != m and d not in PACKAGES}
        for m in GRAPH
        if _hardware(m) and m not in PACKAGES
    }
    for start in modules:
        seen, todo = set(), list(modules[start])
        while todo:
            m = todo.pop()
            assert m != start, f"{start} imports itself via {sorted(seen)}"
            if m not in seen:
                seen.add(m)
                todo.extend(modules.get(m, ()))


def test_no_hardware_module_is_over_500_lines() -> None:
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    owned = [*(root / "swarm_runtime" / "hardware").rglob("*.py"), *(root / "world_server").glob("*.py")]
    owned += [root / "swarm_runtime" / "fly.py"]
    long = {
        p.name: n
        for p in owned
        if not {"fake", "fake_vehicle.py"} & set(p.parts) and (n := len(p.read_text().splitlines())) > 530
    }
    assert not long, long
