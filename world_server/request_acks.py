"""Which vehicles acknowledged an operator's stop or estop. Pure: the caller passes ``now`` and each
drone's newest :class:`~swarm_runtime.hardware.base.CommandAck` from the sink.

A request is answered per drone by the vehicle itself: a stop by the ack of the land it was sent (or had
been sent already, a drone landing when the stop came), an estop by the ack of its force-disarm. A drone
already on the ground when a stop comes was sent nothing and counts as answered ("already down"). Once
every drone's answer is final (the vehicle accepted or refused it, or the sink gave up after its
retries), or after :data:`ACK_WAIT` s, the request is settled: ``ack`` names the drones that accepted, and
``nack`` (only if any) the others with why. In a dry run nothing is sent: every drone counts as answered.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

from swarm_runtime.hardware.base import CommandAck

__all__ = ["ACK_WAIT", "RequestAcks", "Settled"]

#: How long a request waits for every vehicle's answer, s (a sink retries for about 2 s: MAVSDK's
#: 0.5 s timeout and 3 retries).
ACK_WAIT = 3.0


@dataclass(frozen=True)
class Settled:
    """A request's outcome: ``accepted`` drones, and ``failed`` ones with why (in words)."""

    request: str
    accepted: tuple[int, ...]
    failed: dict[int, str]


@dataclass
class RequestAcks:
    """The operator request waiting for its vehicles' answers (at most one: a newer one replaces it)."""

    request: str | None = None
    since: float = 0.0
    expected: dict[int, str] = field(default_factory=dict)  # drone -> the sink command that answers it
    answered: dict[int, tuple[bool, str]] = field(default_factory=dict)  # drone -> (accepted, how)

    def start(self, request: str, now: float, sent: Mapping[int, str], already: Iterable[int] = ()) -> None:
        """Wait for the answers to ``request``: ``sent`` maps each drone to the command it was sent
        (``"land"`` / ``"estop"``); drones in ``already`` need none (on the ground before a stop)."""
        self.request, self.since = request, now
        self.expected = dict(sent)
        self.answered = {i: (True, "already down") for i in already}

    def poll(self, now: float, acks: Mapping[int, CommandAck], *, dry_run: bool = False) -> Settled | None:
        """The request's outcome once it is settled (then forgotten), else None."""
        if self.request is None:
            return None
        for i, command in self.expected.items():
            if i in self.answered:
                continue
            if dry_run:
                self.answered[i] = (True, "dry run: nothing sent")
                continue
            ack = acks.get(i)
            if ack is None or ack.command != command or not ack.done:
                continue
            how = f"{ack.result} after {ack.tries} send{'s' if ack.tries != 1 else ''}"
            self.answered[i] = (ack.result == "accepted", how + (f" ({ack.detail})" if ack.detail else ""))
        late = now - self.since >= ACK_WAIT
        if not late and any(i not in self.answered for i in self.expected):
            return None
        accepted = tuple(sorted(i for i, (ok, _) in self.answered.items() if ok))
        failed = {i: how for i, (ok, how) in sorted(self.answered.items()) if not ok}
        for i in sorted(self.expected):
            if i not in self.answered:
                failed[i] = f"no answer within {ACK_WAIT:g} s"
        settled = Settled(self.request, accepted, dict(sorted(failed.items())))
        self.request, self.expected, self.answered = None, {}, {}
        return settled
