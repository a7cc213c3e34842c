"""Shared pytest configuration of the test suite.

The suite runs on two pytest-xdist workers (``-n 2 --dist loadgroup`` in pyproject's ``addopts``): each test
goes to whichever worker is free, except that the tests of a module that share a module-scoped fixture (a
recording, a docs build, a flight) are kept on one worker (:func:`pytest_collection_modifyitems`), so the
fixture is built once and not once per worker. ``-n 0`` runs the suite in this one process.

Before the workers run a test, the controller has the compiled kernels loaded, or compiled and cached on a
fresh clone, once, in a child process (:func:`pytest_configure`, :func:`pytest_xdist_node_collection_finished`):
otherwise the first agents of one worker's run would wait on the compile lock while the other worker's test
compiles, and their start-up waits would count the compile (a quarter of a minute of CPU).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

# ``import helpers`` from any test module, whatever pytest's import mode.
_TESTS = str(Path(__file__).resolve().parent)
if _TESTS not in sys.path:
    sys.path.insert(0, _TESTS)

#: Where an xdist worker puts the lines a test wrote to the terminal past the capture (its own terminal is
#: not the user's): sent to the controller with the worker's output, printed in its summary.
_RELAYED = "swarm_relayed_lines"

#: Fixture scopes whose value is built once per module or wider: such a module's users share a worker.
_SHARED_SCOPES = ("module", "package", "session")


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers",
        "slow: starts real processes (world, recorder, agents) over Zenoh; the default command runs it, "
        "deselect with -m 'not slow'",
    )
    if hasattr(config, "workerinput"):  # an xdist worker
        config.pluginmanager.register(_LineRelay(config), "swarm-line-relay")
    elif getattr(config.option, "numprocesses", 0):  # the xdist controller: warm while the workers start
        config.stash[_WARMING_KEY] = subprocess.Popen(
            [sys.executable, "-c", "from swarm_runtime.control.kernels.warm import warm_up; warm_up()"],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
        )


def pytest_unconfigure(config: pytest.Config) -> None:
    """A warm-up child still running (the session ended before a worker collected) is stopped."""
    proc = config.stash.get(_WARMING_KEY, None)
    if proc is not None and proc.poll() is None:
        proc.kill()
        proc.communicate()


#: The controller's warm-up child (:func:`pytest_configure`).
_WARMING_KEY = pytest.StashKey[subprocess.Popen]()

#: At most this long, s, for the kernels to compile on a fresh clone (about 20 s of CPU on the 2-core machine).
WARM_TIMEOUT = 600


@pytest.hookimpl(optionalhook=True)  # an xdist hook: unknown without xdist
def pytest_xdist_node_collection_finished(node, ids) -> None:
    """The first worker to finish collecting waits for the warm-up before any test is scheduled; a
    warm-up that fails is reported, and the tests that need the kernels then fail by themselves."""
    proc = node.config.stash.get(_WARMING_KEY, None)
    if proc is None or proc.returncode is not None:
        return
    try:
        _, err = proc.communicate(timeout=WARM_TIMEOUT)
    except subprocess.TimeoutExpired:
        proc.kill()
        _, err = proc.communicate()
    if proc.returncode != 0:
        reporter = node.config.pluginmanager.getplugin("terminalreporter")
        if reporter is not None:
            reporter.write_line(
                f"kernel warm-up failed (exit {proc.returncode}):\n{err.decode(errors='replace')[-2000:]}"
            )


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Put every test that asks for a module-scoped (or wider) fixture of its module, directly or through
    another fixture, in its module's xdist group.

    Under ``--dist loadgroup`` a group runs on one worker, so a module's recording or docs build is made
    once; every other test is scheduled on its own. An autouse fixture alone does not group a module (it
    runs on each worker that has one of its tests: ``tests/test_faults.py``'s table of figures, printed by
    each worker for its share of the tests). Without xdist the mark does nothing.
    """
    for item in items:
        info = getattr(item, "_fixtureinfo", None)
        if info is None:
            continue
        module = item.nodeid.split("::", 1)[0]
        if any(
            (defs := info.name2fixturedefs.get(name))
            and defs[-1].scope in _SHARED_SCOPES
            and defs[-1].baseid == module  # defined in the test's module
            for name in _requested(item, info)
        ):
            item.add_marker(pytest.mark.xdist_group(module))


def _requested(item: pytest.Item, info) -> set[str]:
    """The fixtures ``item`` asks for (its arguments and ``usefixtures``) and those they ask for, autouse
    fixtures left out."""
    todo = list(info.argnames) + [n for m in item.iter_markers("usefixtures") for n in m.args]
    seen: set[str] = set()
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        if defs := info.name2fixturedefs.get(name):
            todo.extend(defs[-1].argnames)
    return seen


class _LineRelay:
    """On an xdist worker: a copy of every line written with the terminal reporter's ``write_line`` during
    a test (its setup, call or teardown: e.g. ``tests/test_faults.py``'s table of figures, printed past the
    capture at the end of its module) goes to the controller, which prints it at the end of the run."""

    def __init__(self, config: pytest.Config) -> None:
        self.config = config
        self.lines: list[str] = config.workeroutput.setdefault(_RELAYED, [])  # type: ignore[attr-defined]
        self.in_test = False

    @pytest.hookimpl(trylast=True)
    def pytest_sessionstart(self, session: pytest.Session) -> None:
        reporter = self.config.pluginmanager.getplugin("terminalreporter")
        if reporter is None:
            return
        write_line = reporter.write_line

        def relayed(line: str, **markup: bool) -> None:
            if self.in_test:
                self.lines.append(str(line))
            write_line(line, **markup)

        reporter.write_line = relayed

    @pytest.hookimpl(wrapper=True)
    def pytest_runtest_protocol(self, item: pytest.Item, nextitem: pytest.Item | None):
        self.in_test = True
        try:
            return (yield)
        finally:
            self.in_test = False


@pytest.hookimpl(optionalhook=True)  # an xdist hook: unknown without xdist
def pytest_testnodedown(node, error) -> None:
    """The controller collects the lines a worker relayed (:class:`_LineRelay`)."""
    lines = getattr(node, "workeroutput", {}).get(_RELAYED)
    if lines:
        node.config.stash.setdefault(_RELAYED_KEY, []).extend(lines)


_RELAYED_KEY = pytest.StashKey[list]()


def pytest_terminal_summary(terminalreporter, exitstatus: int, config: pytest.Config) -> None:
    for line in config.stash.get(_RELAYED_KEY, []):
        terminalreporter.write_line(line)
