"""gen-files script: the reference pages generated at build time from the code, so that they cannot drift.

- ``reference/cli.md``: every verb and flag, from :func:`swarm_runtime.cli.build_parser` (and the forwarded
  verbs' own parsers);
- ``reference/scenario.md``, ``reference/sweep.md``, ``reference/hardware.md``: every field with its default
  and its check, probed from the validators (:mod:`fieldtables`);
- ``reference/messages.md``: every message kind's JSON Schema and every key, from ``swarm_runtime.wire``;
- ``reference/api/``: one mkdocstrings page per module, with a literate-nav ``SUMMARY.md``.

The pages are virtual (nothing is written to docs/). A failure here aborts the build.
"""

from __future__ import annotations

import argparse
import dataclasses
import inspect
import json
import os
import sys
import tomllib
from importlib import resources
from pathlib import Path

import mkdocs_gen_files

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(ROOT))
os.environ["COLUMNS"] = "100"  # argparse wraps usage lines to the terminal width

from fieldtables import FieldDoc, Prober, _get, markdown_table  # noqa: E402

GENERATED = "*Generated from the code at build time (`scripts/docs/gen_reference.py`); do not edit.*\n\n"


def write(path: str, text: str, edit: str | None = None) -> None:
    with mkdocs_gen_files.open(path, "w") as fh:
        fh.write(text)
    if edit:
        mkdocs_gen_files.set_edit_path(path, edit)


# ------------------------------------------------------------------------------------------------ CLI


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    out: dict[str, argparse.ArgumentParser] = {}
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            out.update(action.choices)
    return out


def _helps(parser: argparse.ArgumentParser) -> dict[str, str]:
    out: dict[str, str] = {}
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            out.update({a.dest: a.help or "" for a in action._choices_actions})
    return out


def _md(text: object) -> str:
    """Text for a table cell: pipes escaped; ``<`` and ``>`` escaped outside code spans (inside one, Markdown
    shows them as they are)."""
    parts = str(text).replace("|", "\\|").split("`")
    for i in range(0, len(parts), 2):
        parts[i] = parts[i].replace("<", "&lt;").replace(">", "&gt;")
    return "`".join(parts)


def _arguments_table(parser: argparse.ArgumentParser) -> str:
    rows = ["| argument | default | help |", "|---|---|---|"]
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction | argparse._HelpAction):
            continue
        if action.option_strings:
            metavar = action.metavar or (action.dest.upper() if action.nargs != 0 else "")
            if action.choices and not action.metavar:
                metavar = "{" + ",".join(map(str, action.choices)) + "}"
            name = ", ".join(action.option_strings) + (f" {metavar}" if metavar else "")
        else:
            name = action.metavar or action.dest
        default = action.default
        if (
            default in (None, False, argparse.SUPPRESS)
            or action.nargs == 0
            and default is False
            or isinstance(default, list)
            and not default
        ):
            shown = ""
        else:
            shown = f"`{default}`"
        extra = " (required)" if action.required and action.option_strings else ""
        if isinstance(action, argparse._AppendAction) and "repeatable" not in (action.help or ""):
            extra += " (repeatable)"
        rows.append(f"| `{name.replace('|', chr(92) + '|')}` | {shown} | {_md(action.help or '')}{extra} |")
    return "\n".join(rows) + "\n"


def _verb_section(prog: str, parser: argparse.ArgumentParser, helptext: str, level: int) -> list[str]:
    out = [f"{'#' * level} `{prog}`", ""]
    if helptext:
        out += [helptext[0].upper() + helptext[1:] + ".", ""]
    if parser.description and parser.description != helptext:
        out += [parser.description, ""]
    usage = parser.format_usage().strip()
    out += ["```text", usage.removeprefix("usage: "), "```", "", _arguments_table(parser)]
    helps = _helps(parser)
    for name, sub in _subparsers(parser).items():
        out += _verb_section(f"{prog} {name}", sub, helps.get(name, ""), level + 1)
    return out


def gen_cli() -> None:
    from swarm_runtime.cli import build_parser
    from swarm_runtime.cli.parts import PASSTHROUGH, passthrough_parser

    root = build_parser()
    out = ["# Command-line reference", "", GENERATED.strip(), ""]
    out += [
        "Every verb of `swarm` and each of its flags, as `swarm VERB -h` prints them. The verbs at a glance, the "
        "exit codes and the built-in scenarios: [the overview](command-line.md).",
        "",
        "```text",
        root.format_usage().strip().removeprefix("usage: "),
        "```",
        "",
        _arguments_table(root),
    ]
    helps = _helps(root)
    verbs = _subparsers(root)
    assert {"run", "fly", "sweep", "world", "info", "plot"} <= set(verbs), sorted(verbs)
    for name, sub in verbs.items():
        parser = passthrough_parser(name) if name in PASSTHROUGH else sub
        out += _verb_section(f"swarm {name}", parser, helps.get(name, ""), 2)
    text = "\n".join(out)
    assert "--set KEY=VALUE" in text
    write("reference/cli.md", text + "\n", "swarm_runtime/cli/__init__.py")


# ---------------------------------------------------------------------------------------------- fields


_FIELDS_NOTE = (
    "The table is read from the validator itself: its fields are those it accepts, the default is what the "
    "validated result holds when the field is left out (`required`: leaving it out is an error; `-`: not kept "
    "under that name), and the check is the validator's own words for the probe values it refused (a string, "
    "a boolean, a negative number, zero, a large number, an array, a table). A bad field exits 2 naming it.\n\n"
)


def _scenario_resolved(scenario, path):
    try:
        node = scenario.to_map()
        for part in path:
            node = node[part]
        return node
    except (KeyError, IndexError, TypeError):
        return _get(scenario, path)


def gen_scenario() -> None:
    from swarm_runtime.errors import ScenarioError
    from swarm_runtime.scenario import scenario_from_map

    base = {"name": "probe", "drones": [{"id": 0, "pose": [1.0, 1.0, 0.0]}]}
    docs = Prober(scenario_from_map, ScenarioError, _scenario_resolved).walk(base)
    paths = {d.path for d in docs}
    assert {
        "cbf.range_row",
        "world.proximity_range",
        "sensor.camera.latency_ticks",
        "drones[0].pose",
    } <= paths
    text = (
        "# Scenario fields\n\n" + GENERATED + "A scenario is a TOML file (or a built-in, `swarm list`); "
        "`--set KEY=VALUE` sets any of these fields from the command line, checked the same way "
        "([your own scenario](../tutorials/own-scenario.md)). What the fields mean: "
        "[the method](../explanation/method.md), [sensing and tracks](../explanation/sensing.md), "
        "[safety beyond the detected neighbours](../explanation/beyond-detected.md).\n\n"
        + _FIELDS_NOTE
        + markdown_table(docs)
    )
    write("reference/scenario.md", text, "swarm_runtime/scenario/validate.py")


def _sweep_resolved(sweep, path):
    node = sweep
    for part in path:
        node = getattr(node, part) if dataclasses.is_dataclass(node) else node[part]
    return node


def gen_sweep() -> None:
    from swarm_runtime.sweep.spec import SweepError, sweep_from_map

    base = {"counts": [3], "seeds": 1, "variants": {"a": {}}}
    docs = Prober(sweep_from_map, SweepError, _sweep_resolved).walk(base)
    assert {"counts", "starts.headings", "variants"} <= {d.path for d in docs}
    text = (
        "# Sweep fields\n\n" + GENERATED + "A sweep file names the runs of `swarm sweep` "
        "([a sweep and its plots](../tutorials/sweep.md)). A variant or a level is a partial scenario: its "
        "fields are [the scenario's](scenario.md), checked by the scenario validator.\n\n"
        + _FIELDS_NOTE
        + markdown_table(docs)
    )
    write("reference/sweep.md", text, "swarm_runtime/sweep/spec.py")


def gen_hardware() -> None:
    from swarm_runtime.errors import ScenarioError
    from swarm_runtime.hardware import config as hardware_config

    names = hardware_config.builtin_hardware_names()
    prober = Prober(lambda m: hardware_config.hardware_from_map(m, default_name="probe"), ScenarioError)
    merged: dict[str, FieldDoc] = {}
    unused: dict[str, list[str]] = {}
    for name in names:
        text = resources.files("swarm_runtime.hardware").joinpath("files", f"{name}.toml").read_text("utf-8")
        for doc in prober.walk(tomllib.loads(text)):
            only = [c for c in doc.checks if c.startswith("only used with")]
            if only:
                unused.setdefault(doc.path, []).append(only[0].removeprefix("only used with "))
                merged.setdefault(doc.path, doc)
                continue
            kept = merged.get(doc.path)
            if (
                kept is None
                or any(c.startswith("only used with") for c in kept.checks)
                or len(doc.checks) > len(kept.checks)
            ):
                merged[doc.path] = doc
    for path, doc in merged.items():
        doc.checks = [c for c in doc.checks if not c.startswith("only used with")]
        if path in unused and not doc.checks:
            doc.checks = [f"only used with {unused[path][0]}"]
        elif path in unused:
            doc.only_with = unused[path][0] if len(set(unused[path])) == 1 else ""
    # a table's own row only where none of its fields has one (the table is unused by every built-in file)
    docs = [d for d in merged.values() if not any(other.startswith(d.path + ".") for other in merged)]
    first = tomllib.loads(
        resources.files("swarm_runtime.hardware").joinpath("files", f"{names[0]}.toml").read_text("utf-8")
    )
    order = prober.fields_of(first, []) or []  # the validator's own order of the tables
    docs.sort(
        key=lambda d: (
            order.index(d.path.split(".")[0].split("[")[0])
            if d.path.split(".")[0].split("[")[0] in order
            else len(order)
        )
    )
    assert {"supervisor.pose_timeout", "sink.kind", "drones[0].endpoint"} <= {d.path for d in docs}
    text = (
        "# Hardware fields\n\n"
        + GENERATED
        + "A hardware file says where `swarm fly` gets its poses and sends its "
        "commands ([write a hardware file](../how-to/hardware-file.md), where each field's meaning is "
        f"explained). Probed on the built-in files ({', '.join(f'`{n}`' for n in names)}); a field the "
        "chosen backends do not use is refused, which the check says.\n\n"
        + _FIELDS_NOTE
        + markdown_table(docs)
    )
    write("reference/hardware.md", text, "swarm_runtime/hardware/config.py")


# -------------------------------------------------------------------------------------- messages, keys


def gen_messages() -> None:
    from swarm_runtime.wire import keys, messages

    schemas = messages.SCHEMAS
    assert {"detections", "cmd", "world_state", "config"} <= set(schemas), sorted(schemas)
    out = ["# Messages and keys", "", GENERATED.strip(), ""]
    out += [
        "Every message is a msgpack map; its JSON Schema is the schema of its MCAP channel (`jsonschema` "
        "encoding) and of its Foxglove-readable copy. The wire format lives in `swarm_runtime/wire/`, the "
        "key layout in `swarm_runtime/wire/keys.py`, nowhere else. The recordings' layout: "
        "[Recordings](recordings.md).",
        "",
        "## Keys",
        "",
        "| function | key | carries |",
        "|---|---|---|",
    ]
    for name, func in inspect.getmembers(keys, inspect.isfunction):
        if name.startswith("_") or func.__module__ != keys.__name__:
            continue
        params = list(inspect.signature(func).parameters)
        if not params or params[0] != "run" or any(p not in ("run", "drone_id") for p in params):
            continue
        args = {"run": "RUN", "drone_id": 0}
        raw = func(**{p: args[p] for p in params})
        if not isinstance(raw, str) or not raw.startswith(f"{keys.PREFIX}/"):
            continue  # not a key (check_run_id)
        key = raw.replace("RUN", "<run>").replace("/0/", "/<id>/")
        if key.endswith("/0"):
            key = key[:-2] + "/<id>"
        doc = inspect.getdoc(func) or ""
        first = doc.split("\n\n")[0].replace("\n", " ")
        carries = first.split(":", 1)[1].strip() if first.startswith("``") and ":" in first else first
        if carries.rstrip(".").strip("`") in (raw, key) or carries.startswith(f"``{keys.PREFIX}/"):
            carries = ""
        kind = keys.message_kind(func(**{p: ("r" if p == "run" else 0) for p in params}))
        carries = _md(carries.replace("``", "`")) + (f" (message `{kind}`)" if kind else "")
        out.append(f"| `keys.{name}` | `{key.replace('|', chr(92) + '|')}` | {carries} |")
    out += ["", "## Message kinds", ""]
    for kind, schema in schemas.items():
        title = schema.get("title", kind)
        out += [f"### `{kind}` ({title})", ""]
        if schema.get("description"):
            out += [schema["description"], ""]
        props = schema.get("properties", {})
        required = set(schema.get("required", ()))
        if props:
            out += ["| field | type | required | description |", "|---|---|---|---|"]
            for field_name, spec in props.items():
                kind_of = spec.get("type", "")
                if isinstance(kind_of, list):
                    kind_of = " or ".join(kind_of)
                if "enum" in spec:
                    kind_of += " (" + ", ".join(map(str, spec["enum"])) + ")"
                out.append(
                    f"| `{field_name}` | {_md(kind_of)} | {'yes' if field_name in required else ''} | "
                    f"{_md(spec.get('description', ''))} |"
                )
            out.append("")
        out += [
            '??? note "The JSON Schema"',
            "",
            "    ```json",
            *("    " + line for line in json.dumps(schema, indent=2).splitlines()),
            "    ```",
            "",
        ]
    write("reference/messages.md", "\n".join(out) + "\n", "swarm_runtime/wire/messages.py")


# ------------------------------------------------------------------------------------------ import map


def _imports(path: Path, module: str) -> set[str]:
    """Every module ``path`` imports, absolute (relative imports resolved), at any depth (as
    ``tests/test_architecture.py`` reads them)."""
    import ast

    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                name = ".".join([*base, node.module] if node.module else base)
            else:
                name = node.module or ""
            found.add(name)
            found.update(f"{name}.{alias.name}" for alias in node.names)
    return found


def _wing(module: str) -> str:
    parts = module.split(".")
    if parts[0] == "swarm_runtime":
        return ".".join(parts[:2]) if len(parts) > 1 else module
    return parts[0]


def gen_imports() -> None:
    modules: dict[str, Path] = {}
    for package in ("swarm_runtime", "world_server", "drone_agent"):
        for path in (ROOT / package).rglob("*.py"):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            modules[".".join(parts)] = path
    edges: dict[str, set[str]] = {}
    sizes: dict[str, int] = {}
    for module, path in modules.items():
        wing = _wing(module)
        sizes[wing] = sizes.get(wing, 0) + 1
        for dep in _imports(path, module):
            if dep in modules and _wing(dep) != wing and _wing(dep) != "swarm_runtime":
                edges.setdefault(wing, set()).add(_wing(dep))
    assert "swarm_runtime.control" in edges.get("swarm_runtime.wire", set()), edges
    node = {w: w.replace("swarm_runtime.", "").replace(".", "_") for w in sizes}
    out = [
        "# The import map",
        "",
        GENERATED.strip(),
        "",
        "Which wing imports which, read from every module's import statements (imports inside functions "
        "count), as `tests/test_architecture.py` reads them; an arrow points from the importer to the "
        "imported. The test forbids an import circle inside any wing and between `control`, `wire`, `bag`, "
        "`sweep` and `hardware`; `control` imports only itself and the errors; `world_server` and "
        "`drone_agent` never import each other. Why the house is laid out so: "
        "[the architecture](../explanation/architecture.md).",
        "",
        "```mermaid",
        "flowchart TD",
    ]
    for wing in sorted(sizes):
        if wing == "swarm_runtime":
            continue
        label = wing.replace("swarm_runtime.", "") + (f" ({sizes[wing]} modules)" if sizes[wing] > 1 else "")
        out.append(f'  {node[wing]}["{label}"]')
    for wing in sorted(edges):
        for dep in sorted(edges[wing]):
            if wing != "swarm_runtime" and dep != "swarm_runtime.errors":
                out.append(f"  {node[wing]} --> {node[dep]}")
    out += ["```", "", "Every wing may import `errors` (left out of the picture).", ""]
    out += ["| wing | modules | imports |", "|---|---|---|"]
    for wing in sorted(sizes):
        deps = ", ".join(f"`{d}`" for d in sorted(edges.get(wing, ()))) or "-"
        out.append(f"| `{wing}` | {sizes[wing]} | {deps} |")
    write("reference/imports.md", "\n".join(out) + "\n", "tests/test_architecture.py")


# ------------------------------------------------------------------------------------------------ API


def gen_api() -> None:
    nav = mkdocs_gen_files.Nav()
    for package in ("swarm_runtime", "world_server", "drone_agent"):
        for path in sorted((ROOT / package).rglob("*.py")):
            module = path.relative_to(ROOT).with_suffix("")
            parts = tuple(module.parts)
            if parts[-1] == "__main__" or "__pycache__" in parts:
                continue
            if parts[-1] == "__init__":
                parts = parts[:-1]
                doc_path = Path(*parts, "index.md")
            else:
                doc_path = module.with_suffix(".md")
            nav[parts] = doc_path.as_posix()
            write(
                f"reference/api/{doc_path.as_posix()}",
                f"::: {'.'.join(parts)}\n",
                path.relative_to(ROOT).as_posix(),
            )
    with mkdocs_gen_files.open("reference/api/SUMMARY.md", "w") as fh:
        fh.writelines(nav.build_literate_nav())


gen_cli()
gen_scenario()
gen_sweep()
gen_hardware()
gen_messages()
gen_imports()
gen_api()
