"""Shared pytest configuration of the test suite."""

from __future__ import annotations

import sys
from pathlib import Path

# ``import helpers`` from any test module, whatever pytest's import mode.
_TESTS = str(Path(__file__).resolve().parent)
if _TESTS not in sys.path:
    sys.path.insert(0, _TESTS)


def pytest_configure(config) -> None:
    config.addinivalue_line(
        "markers",
        "slow: starts real processes (world, recorder, agents) over Zenoh; the default command runs it, "
        "deselect with -m 'not slow'",
    )
