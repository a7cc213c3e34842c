"""Lockstep re-driving (``--lockstep``): a drone gets tick k's replayed detections only once it has answered
the last ones sent to it, as under a lockstep world (agents answer the newest detections they hold)."""

from __future__ import annotations

import threading
from typing import Any

from swarm_runtime.bag.recording import RecordedMessage
from swarm_runtime.bag.replay.session import wait_for
from swarm_runtime.errors import DecodeError
from swarm_runtime.wire import keys, messages

__all__ = ["Lockstep"]


class Lockstep:
    """The newest tick each drone has answered (from its cmd messages), and the gate before detections.

    Parameters
    ----------
    answer_timeout : float
        How long to wait for a drone's answer before sending it the next detections anyway, s.
    stop : threading.Event
        Ends every wait at once.
    """

    def __init__(self, answer_timeout: float, stop: threading.Event) -> None:
        self.answer_timeout = answer_timeout
        self.stop = stop
        self.answered: dict[int, int] = {}
        self.sent: dict[int, int] = {}
        #: Detections that went out before their drone answered the previous ones (a wait timed out).
        self.late = 0
        self.cond = threading.Condition()

    def on_cmd(self, sample: Any) -> None:
        """Subscriber callback on the run's cmd keys."""
        try:
            _, kind, drone = keys.parse(str(sample.key_expr))
            tick = messages.decode_cmd(sample.payload.to_bytes()).tick
        except (ValueError, DecodeError):
            return
        if kind != "cmd" or drone is None:
            return
        with self.cond:
            self.answered[drone] = max(tick, self.answered.get(drone, -1))
            self.cond.notify_all()

    def before_detections(self, drone: int, tick: int) -> bool:
        """Wait (bounded) until ``drone`` answered the last detections sent to it; False on time-out."""
        with self.cond:
            last = self.sent.get(drone)
            if not wait_for(
                self.cond,
                lambda: last is None or self.answered.get(drone, -1) >= last,
                self.answer_timeout,
                self.stop,
                poll=0.1,
            ):
                return False
            self.sent[drone] = tick
        return True

    def before_put(self, msg: RecordedMessage) -> None:
        """Call before publishing ``msg``: holds a drone's detections until it answered its last ones."""
        if msg.kind != "detections":
            return
        try:
            drone = keys.parse(msg.topic)[2]
            tick = messages.decode_detections(msg.payload).tick
        except (ValueError, DecodeError):
            return  # a recorded payload that never decoded: replayed as it was
        if drone is not None and not self.before_detections(drone, tick):
            self.late += 1
