"""swarm_runtime.progress: the one progress bar of every verb."""

from __future__ import annotations

import ast
import io
from pathlib import Path

from rich.console import Console

from swarm_runtime.progress import ProgressBar, recording_bar

ROOT = Path(__file__).resolve().parents[1]


def _terminal() -> tuple[Console, io.StringIO]:
    out = io.StringIO()
    return Console(file=out, force_terminal=True, width=120, highlight=False), out


def test_silent_without_a_terminal(capsys) -> None:
    with recording_bar(10, "x") as bar:
        assert not bar.shown
        bar.advance()
        bar.describe("y")
        bar.update(5, total=20)
    assert capsys.readouterr().err == ""


def test_disabled_shows_nothing_even_on_a_terminal() -> None:
    console, out = _terminal()
    bar = ProgressBar("x", 10, enabled=False, console=console)
    bar.update(3)
    bar.close()
    assert not bar.shown and out.getvalue() == ""


def test_the_columns_a_verb_picks_are_drawn() -> None:
    console, out = _terminal()
    bar = ProgressBar("sweep", 40, count="of", fields=("last",), remaining=True, console=console)
    bar.update(12, last="safe N=6 s3", force=True)
    bar._bar.refresh()  # draw now rather than at rich's next refresh
    bar.close()
    text = out.getvalue()
    assert "sweep" in text and "12/40" in text and "safe N=6 s3" in text

    console, out = _terminal()
    with ProgressBar("plotting", 8, count="percent", console=console) as bar:
        bar.advance(2)
        bar.describe("run.mcap: coverage")
        bar._bar.refresh()
    assert "run.mcap: coverage" in out.getvalue() and " 25%" in out.getvalue()


def test_updates_are_throttled_unless_forced() -> None:
    console, _ = _terminal()
    bar = ProgressBar("replay", 100, count="of", fields=("extra",), every=60.0, console=console)
    bar.update(1, extra="pass 1")
    bar.update(50, extra="pass 1")  # within the minute: dropped
    task = bar._bar.tasks[0]
    assert task.completed == 1
    bar.update(100, force=True, extra="")
    assert task.completed == 100 and task.fields["extra"] == ""
    bar.close()
    bar.close()  # idempotent


def test_no_other_module_builds_a_rich_progress_bar() -> None:
    """One home: every verb's bar comes from swarm_runtime.progress."""
    users = []
    for pkg in ("swarm_runtime", "world_server", "drone_agent"):
        for path in (ROOT / pkg).rglob("*.py"):
            for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
                if isinstance(node, ast.ImportFrom) and node.module == "rich.progress":
                    users.append(str(path.relative_to(ROOT)))
    assert users == ["swarm_runtime/progress.py"], users
