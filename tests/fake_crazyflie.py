"""A fake of cflib's ``Crazyflie`` object with a fake firmware behind its log port (used by
test_hardware_crazyflie, test_hardware_crazyflie_status and test_plant). No radio is ever touched.

What is real: cflib's ``SyncCrazyflie`` (it opens the fake), cflib's ``Log`` (the TOC lookups, the
block's create / start / delete handshake) and ``LogConfig`` (the packing of the block and the unpacking
of every report). What is fake: the firmware's side of the log port (it answers the handshake the way
``crazyflie-firmware``'s ``log.c`` does, and packs the variables the test scripts into log-data packets),
the radio (:class:`FakeRadio`: packets and reports at a fixed rate, until a drone goes silent) and every
command part (``commander``, ``high_level_commander``, ``supervisor``, ``extpos``, ``param`` are Mocks).
"""

from __future__ import annotations

import struct
import threading
import time
from unittest import mock

from cflib.crazyflie.log import CHAN_LOGDATA, CHAN_SETTINGS, Log, LogTocElement
from cflib.crazyflie.toc import Toc
from cflib.crtp.crtpstack import CRTPPacket, CRTPPort

# cflib's log settings commands (cflib/crazyflie/log.py)
_CREATE, _DELETE, _START, _STOP, _RESET, _CREATE_V2 = 0, 2, 3, 4, 5, 6

#: The firmware's log TOC the fake holds by default: name -> stored-as type.
FIRMWARE_TOC = {"supervisor.info": "uint16_t", "pm.vbat": "float", "pm.state": "int8_t"}

# supervisor.info bits (cflib/crazyflie/supervisor.py)
CAN_FLY, ARMED, FLYING, TUMBLED, LOCKED, CRASHED = 1 << 3, 1 << 1, 1 << 4, 1 << 5, 1 << 6, 1 << 7
READY = 1 | CAN_FLY  # can be armed, can fly


class _Caller:
    """cflib.utils.callbacks.Caller's shape: add / remove / call."""

    def __init__(self) -> None:
        self.callbacks = []

    def add_callback(self, cb) -> None:
        if cb not in self.callbacks:
            self.callbacks.append(cb)

    def remove_callback(self, cb) -> None:
        self.callbacks.remove(cb)

    def call(self, *args) -> None:
        for cb in list(self.callbacks):
            cb(*args)


class _Driver:
    """What the sink sees of cflib's link driver: present while the link is open."""

    needs_resending = False


def _toc(variables: dict[str, str]) -> Toc:
    toc = Toc()
    for ident, (full, ctype) in enumerate(variables.items()):
        group, name = full.split(".")
        data = (
            bytes([LogTocElement.get_id_from_cstring(ctype)]) + group.encode() + b"\0" + name.encode() + b"\0"
        )
        toc.add_element(LogTocElement(ident, data))
    return toc


class FakeCrazyflie:
    """What SyncCrazyflie and the sink use of cflib's Crazyflie.

    Parameters
    ----------
    fail : str, optional
        Opening fails with this message (cflib's ``connection_failed``).
    open_delay : float
        s that opening takes (a TOC download).
    hang : bool
        Opening never answers (until ``connection_failed`` is fired by someone else).
    toc : dict, optional
        The firmware's log variables (default :data:`FIRMWARE_TOC`).
    """

    def __init__(
        self, fail: str | None = None, *, open_delay: float = 0.0, hang: bool = False, toc=None
    ) -> None:
        self.fail = fail
        self.open_delay = open_delay
        self.hang = hang
        for name in (
            "connected",
            "connection_failed",
            "disconnected",
            "fully_connected",
            "connection_lost",
            "packet_received",
        ):
            setattr(self, name, _Caller())
        self.commander = mock.Mock()
        self.high_level_commander = mock.Mock()
        self.supervisor = mock.Mock()
        self.extpos = mock.Mock()
        self.param = mock.Mock()
        self.opened: list[str] = []
        self.closed = 0
        self.link = None
        self._port_callbacks: dict[int, list] = {}
        self.log = Log(self)  # cflib's own: it registers on the logging port
        self.log.toc = _toc(FIRMWARE_TOC if toc is None else toc)
        # the firmware's state, scripted by the test
        self.values = {"supervisor.info": READY, "pm.vbat": 4.05, "pm.state": 0}
        self.silent = False
        self.sent_log_commands: list[tuple[int, ...]] = []
        self._started_blocks: dict[int, object] = {}
        self._ms = 0

    # -------------------------------------------------------------------------- cflib's Crazyflie API

    def open_link(self, uri: str) -> None:
        self.opened.append(uri)
        if self.hang:
            return
        time.sleep(self.open_delay)
        if self.fail:
            self.connection_failed.call(uri, self.fail)
        else:
            self.link = _Driver()
            self.connected.call(uri)

    def close_link(self) -> None:
        self.closed += 1
        self.link = None
        self.disconnected.call(self.opened[-1] if self.opened else "")

    def add_port_callback(self, port: int, cb) -> None:
        self._port_callbacks.setdefault(port, []).append(cb)

    def send_packet(self, pk: CRTPPacket, expected_reply=(), resend=False, timeout=0.2) -> None:
        if self.link is None:
            return  # what cflib does on a closed link: nothing, silently
        if pk.port == CRTPPort.LOGGING and pk.channel == CHAN_SETTINGS:
            self._firmware_log_settings(tuple(pk.data))

    # ----------------------------------------------------------------------------- the fake firmware

    def _reply(self, port: int, channel: int, data) -> None:
        pk = CRTPPacket((port << 4) | channel, list(data))
        for cb in list(self._port_callbacks.get(port, [])):
            cb(pk)

    def _firmware_log_settings(self, data: tuple[int, ...]) -> None:
        """The firmware's log.c: create / start / stop / delete answered with status 0."""
        self.sent_log_commands.append(data)
        cmd, block = data[0], data[1] if len(data) > 1 else 0
        if cmd in (_CREATE, _CREATE_V2):
            self._reply(CRTPPort.LOGGING, CHAN_SETTINGS, (cmd, block, 0))  # cflib then sends START
        elif cmd == _START:
            self._started_blocks[block] = True
            self._reply(CRTPPort.LOGGING, CHAN_SETTINGS, (cmd, block, 0))
        elif cmd in (_STOP, _DELETE):
            self._started_blocks.pop(block, None)
            self._reply(CRTPPort.LOGGING, CHAN_SETTINGS, (cmd, block, 0))

    def started_blocks(self) -> list:
        return [b for b in self.log.log_blocks if b.id in self._started_blocks and b.started]

    def tick(self, with_report: bool = True) -> None:
        """One radio exchange: a packet from the drone, and (``with_report``) a log report of every
        started block with the scripted values. Nothing while :attr:`silent`."""
        if self.silent or self.link is None:
            return
        self.packet_received.call(None)
        if not with_report:
            return
        self._ms = (self._ms + 100) & 0xFFFFFF
        for block in self.started_blocks():
            payload = b"".join(
                struct.pack(LogTocElement.get_unpack_string_from_id(v.fetch_as), self.values[v.name])
                for v in block.variables
            )
            stamp = (self._ms & 0xFF, (self._ms >> 8) & 0xFF, (self._ms >> 16) & 0xFF)
            self._reply(CRTPPort.LOGGING, CHAN_LOGDATA, (block.id, *stamp, *payload))


class FakeRadio:
    """The radio's polling for a set of fakes, on a thread: a packet every ``period`` s, a log report
    every ``report_every`` packets (10 Hz by default, the sink's block period)."""

    def __init__(self, fakes: list[FakeCrazyflie], period: float = 0.02, report_every: int = 5) -> None:
        self.fakes = fakes
        self.period = period
        self.report_every = report_every
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        n = 0
        while not self._stop.wait(self.period):
            n += 1
            for cf in list(self.fakes):
                cf.tick(with_report=n % self.report_every == 0)

    def __enter__(self) -> FakeRadio:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(5.0)
