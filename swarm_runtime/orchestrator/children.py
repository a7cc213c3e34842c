"""The children of a run: fresh interpreters, each in its own session, each told to die with us.

Children are never forked from a Zenoh process (a fresh ``sys.executable``), each in its own session so a
terminal's Ctrl-C reaches only the orchestrator, which stops them in order (:mod:`.shutdown`). Each is
also given ``PR_SET_PDEATHSIG``, so not even a SIGKILLed orchestrator leaves orphans.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import subprocess
import sys
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path

from swarm_runtime.orchestrator.summary import RunError

_PR_SET_PDEATHSIG = 1


def die_with_parent() -> None:
    """Ask the kernel to SIGTERM this process when its parent dies (Linux; silently nothing elsewhere).

    Runs in the child between fork and exec: no Zenoh, no threads there."""
    with contextlib.suppress(Exception):
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)


@dataclass
class Child:
    """One child process and the tail of its stderr."""

    name: str
    proc: subprocess.Popen
    log_path: Path
    expected_exit: bool = False

    def tail(self, lines: int = 8) -> str:
        try:
            with open(self.log_path, encoding="utf-8", errors="replace") as fh:
                return "".join(deque(fh, maxlen=lines)).rstrip()
        except OSError:
            return ""

    def alive(self) -> bool:
        return self.proc.poll() is None

    def signal(self, sig: int) -> None:
        with contextlib.suppress(ProcessLookupError):
            self.proc.send_signal(sig)


class Children:
    """The processes one run started, in start order; their stderr goes to ``log_dir/<name>.log``."""

    def __init__(self, log_dir: Path) -> None:
        self.log_dir = log_dir
        self.all: list[Child] = []

    def __iter__(self):
        return iter(self.all)

    def __bool__(self) -> bool:
        return bool(self.all)

    def spawn(
        self, name: str, argv: list[str], env_extra: dict[str, str], capture_stdout: bool = False
    ) -> Child:
        """Start ``python argv...`` with ``env_extra`` on top of our environment."""
        log_path = self.log_dir / f"{name}.log"
        env = {**os.environ, "PYTHONUNBUFFERED": "1", **env_extra}
        # Only our children's own credentials travel, and never on the command line.
        with open(log_path, "wb") as err:
            proc = subprocess.Popen(
                [sys.executable, *argv],
                stdin=subprocess.DEVNULL,
                stdout=subprocess.PIPE if capture_stdout else subprocess.DEVNULL,
                stderr=err,
                env=env,
                start_new_session=True,
                preexec_fn=die_with_parent,
                close_fds=True,
            )
        child = Child(name, proc, log_path)
        self.all.append(child)
        return child

    def check(self) -> None:
        """Raise :class:`RunError` (naming the child) for the first one that exited unexpectedly."""
        for child in self.all:
            code = child.proc.poll()
            if code is not None and not child.expected_exit:
                child.expected_exit = True
                raise RunError(f"{child.name} (pid {child.proc.pid}) exited with code {code}", child)

    def expect_exits(self) -> None:
        """From now on a child's exit is no failure (the run is over or being stopped)."""
        for child in self.all:
            child.expected_exit = True

    def close_pipes(self) -> None:
        for c in self.all:
            if c.proc.stdout is not None:
                with contextlib.suppress(Exception):
                    c.proc.stdout.close()


def wait_all(children: list[Child], timeout: float) -> None:
    """Wait for each of ``children`` to exit, ``timeout`` s in all; those still up are left as they are."""
    deadline = time.monotonic() + timeout
    for c in children:
        with contextlib.suppress(subprocess.TimeoutExpired):
            c.proc.wait(timeout=max(0.0, deadline - time.monotonic()))
