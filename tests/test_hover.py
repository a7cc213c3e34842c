"""world_server.hover: a realtime hover told as a stall of the world or a slow agent."""

from __future__ import annotations

import pytest

from world_server.hover import world_stalled

DT, STALE = 0.02, 0.2


def on_time(ticks: int, t0: float = 100.0, late: float = 0.001) -> list[float]:
    """Detections that went out ``late`` s after each tick's start."""
    return [t0 + k * DT + late for k in range(ticks)]


def test_a_world_on_time_never_stalls() -> None:
    sent = on_time(500)
    for k in range(500):
        now = 100.0 + (k + 1) * DT + 0.0005  # the end of tick k's period, a little late
        assert not world_stalled(now, sent[: k + 1], k, DT, STALE)


def test_the_start_is_no_stall() -> None:
    assert not world_stalled(100.0 + 0.5 * DT, [100.0], 0, DT, STALE)  # no tick a period old yet


@pytest.mark.parametrize("pause", [0.25, 0.5, 2.0])
def test_a_world_frozen_longer_than_stale_after_stalls(pause: float) -> None:
    """Frozen ``pause`` s after sending tick 9: at tick 9's collection no agent could have flown."""
    sent = on_time(10)
    now = sent[9] + pause
    assert world_stalled(now, sent, 9, DT, STALE)
    # it catches up: ticks 10, 11, ... go out back to back; until one is a period old, still a stall
    sent.append(now + 0.001)
    assert world_stalled(now + 0.002, sent, 10, DT, STALE)
    for _ in range(11, 30):
        sent.append(sent[-1] + 0.002)
    later = sent[-1] + 0.001
    assert not world_stalled(later, sent, len(sent) - 1, DT, STALE)  # tick 20 went out 20 ms before


def test_a_pause_shorter_than_stale_after_is_no_stall() -> None:
    sent = on_time(10)
    assert not world_stalled(sent[9] + STALE - DT, sent, 9, DT, STALE)


def test_the_bound_is_stale_after_from_the_newest_tick_a_period_old() -> None:
    sent = on_time(10, late=0.0)
    # tick 8 went out at 100.16; at 100.36 + 1 ms it is just over stale_after old and tick 9 (100.18)
    # is a period old too: tick 9 decides, 0.181 s, no stall
    assert not world_stalled(100.361, sent, 9, DT, STALE)
    assert world_stalled(100.381 + 0.001, sent, 9, DT, STALE)
