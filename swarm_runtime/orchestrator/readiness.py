"""The children's status lines (``process.emit_status``) and the bounded waits on them.

A reader thread per child turns its stdout into events; the waits poll the children between events,
so a child that dies while we wait is reported at once rather than at the timeout.
"""

from __future__ import annotations

import queue
import threading
import time

from swarm_runtime.orchestrator.children import Child, Children
from swarm_runtime.orchestrator.summary import RunError
from swarm_runtime.process import parse_status


class WorldStatus:
    """The world's status events (``listening``, ``tick``, ``done``, ``failed``...), in order."""

    def __init__(self, world: Child) -> None:
        self.events: queue.Queue = queue.Queue()
        self._world = world
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self._world.proc.stdout is not None
        for raw in self._world.proc.stdout:
            event = parse_status(raw.decode("utf-8", errors="replace"))
            if event is not None:
                self.events.put(event)
        self.events.put({"event": "eof", "child": self._world.name})

    def next(self, children: Children, poll: float = 0.1) -> dict | None:
        """The next event, or ``None`` after ``poll`` s; raise :class:`RunError` if a child died."""
        children.check()
        try:
            return self.events.get(timeout=poll)
        except queue.Empty:
            return None

    def wait_for(self, name: str, children: Children, timeout: float) -> dict:
        """The first event ``name``; RunError on the world's ``failed``, a dead child, or ``timeout`` s."""
        deadline = time.monotonic() + timeout
        while True:
            event = self.next(children)
            if event is None:
                if time.monotonic() > deadline:
                    raise RunError(f"the world did not report '{name}' within {timeout:.0f} s")
                continue
            if event.get("event") == name:
                return event
            if event.get("event") == "failed":
                raise RunError(f"world: {event.get('reason')} (missing agents {event.get('missing')})")


class ViewerStatus:
    """The viewer's status events: the first says it serves (its URL), the last (``closed``) its counts."""

    def __init__(self, viewer: Child) -> None:
        self.events: list[dict] = []
        self._viewer = viewer
        self._ready = threading.Event()
        self.reader = threading.Thread(target=self._read, daemon=True)
        self.reader.start()

    def _read(self) -> None:
        assert self._viewer.proc.stdout is not None
        for raw in self._viewer.proc.stdout:
            event = parse_status(raw.decode("utf-8", errors="replace"))
            if event is not None:
                self.events.append(event)
                self._ready.set()

    def wait_ready(self, children: Children, timeout: float = 30.0) -> dict:
        """The viewer's first event (it serves); RunError if a child dies or after ``timeout`` s."""
        deadline = time.monotonic() + timeout
        while not self._ready.wait(0.1):
            children.check()
            if time.monotonic() > deadline:
                raise RunError(f"the viewer did not report ready within {timeout:.0f} s", self._viewer)
        return self.events[0]
