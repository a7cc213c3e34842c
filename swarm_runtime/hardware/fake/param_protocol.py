"""The fake autopilot's side of the MAVLink parameter protocol (mavlink.io/en/services/parameter.html), as
PX4 (``mavlink_parameters.cpp``) or ArduPilot (``GCS_Param.cpp``) answers a ground station:

- PARAM_REQUEST_LIST: every parameter as PARAM_VALUE (``param_count``, ``param_index``), at most
  :data:`BURST` per tick; PX4 sends ``_HASH_CHECK`` (type UINT32, index -1) first, and a second request
  during a dump restarts it without the hash.
- PARAM_REQUEST_READ: by name (``param_index`` < 0; PX4 answers ``_HASH_CHECK`` too) or by index; an
  unknown one gets PARAM_ERROR (DOES_NOT_EXIST) from PX4, nothing from ArduPilot.
- PARAM_SET: the value set and echoed as PARAM_VALUE to every client; unknown: PARAM_ERROR (PX4) or
  nothing (ArduPilot); a PX4 type mismatch changes and answers nothing; PX4's ``_HASH_CHECK`` set stops a
  dump (the ground station's cache matched).

Answers to a request go to the address that asked; an echoed set goes to every client.
"""

from __future__ import annotations

from collections import deque
from typing import Any

from .link import Writer
from .params import ParamTable

__all__ = ["BURST", "ParamServer"]

#: PARAM_VALUE messages per tick of a dump (PX4 sends up to 20 per cycle on UDP).
BURST = 20
_DOES_NOT_EXIST = 1
_UINT32 = 5


class ParamServer:
    """Answers parameter messages for one vehicle on ``mav`` (its pymavlink MAVLink object)."""

    def __init__(self, table: ParamTable, mav: Any, writer: Writer, *, px4: bool) -> None:
        self.table = table
        self.mav = mav
        self.writer = writer
        self.px4 = px4
        self._queue: deque[tuple[int, tuple[str, int]]] = deque()

    def handle(self, msg: Any, addr: tuple[str, int]) -> None:
        """One PARAM_REQUEST_LIST / PARAM_REQUEST_READ / PARAM_SET from ``addr``."""
        kind, table = msg.get_type(), self.table
        if getattr(msg, "target_component", 0) not in (0, 1):
            return
        if kind == "PARAM_REQUEST_LIST":
            restart = bool(self._queue)
            self._queue.clear()
            if self.px4 and not restart:
                self._queue.append((-1, addr))
            self._queue.extend((i, addr) for i in range(len(table)))
        elif kind == "PARAM_REQUEST_READ":
            name = msg.param_id
            if msg.param_index < 0 and self.px4 and name == "_HASH_CHECK":
                self._send(-1, addr)
                return
            index = table.index(name) if msg.param_index < 0 else int(msg.param_index)
            if table.by_index(index) is None:
                self._error(msg, addr, name, msg.param_index)
                return
            self._send(index, addr)
        elif kind == "PARAM_SET":
            name = msg.param_id
            if self.px4 and name == "_HASH_CHECK":
                self._queue.clear()
                return
            _, status = table.set(name, msg.param_value, msg.param_type)
            if status == "unknown":
                self._error(msg, addr, name, -1)
            elif status == "ok":
                self._send(table.index(name), None)

    def pump(self) -> None:
        """Send the next :data:`BURST` parameters of a dump in progress."""
        for _ in range(min(BURST, len(self._queue))):
            index, addr = self._queue.popleft()
            self._send(index, addr)

    def _error(self, msg: Any, addr: tuple[str, int], name: str, index: int) -> None:
        if not self.px4:
            return  # ArduPilot says nothing
        self.writer.reply_to = addr
        try:
            self.mav.param_error_send(
                msg.get_srcSystem(), msg.get_srcComponent(), name.encode()[:16], index, _DOES_NOT_EXIST
            )
        finally:
            self.writer.reply_to = None

    def _send(self, index: int, addr: tuple[str, int] | None) -> None:
        table = self.table
        self.writer.reply_to = addr
        try:
            if index < 0:  # param_index -1 travels as 65535 (uint16)
                self.mav.param_value_send(b"_HASH_CHECK", table.hash_value(), _UINT32, len(table), 65535)
            else:
                p = table.by_index(index)
                assert p is not None
                self.mav.param_value_send(p.name.encode(), table.encode(p), p.type, len(table), index)
        finally:
            self.writer.reply_to = None
