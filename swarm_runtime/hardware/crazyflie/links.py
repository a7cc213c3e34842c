"""Opening many links at once: one thread per link, joined against one deadline, so that ten drones
connect in the time of the slowest one instead of the sum.

cflib's own ``Swarm.open_links`` does the same through ``parallel_safe`` (a thread per URI, joined), but
its join has no timeout and its error names no drone ("One or more threads raised an exception"); a
flight needs both. Knows nothing of cflib: the Crazyflie sink (:mod:`swarm_runtime.hardware.crazyflie`) passes how to open,
close and give up on one link.
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Callable, Mapping
from typing import Generic, TypeVar

from ..base import HardwareError

__all__ = ["open_in_parallel"]

K = TypeVar("K")
T = TypeVar("T")
R = TypeVar("R")


class _Slot(Generic[R]):
    def __init__(self) -> None:
        self.done = threading.Event()
        self.result: R | None = None
        self.error: BaseException | None = None
        self.abandoned = False


def open_in_parallel(
    items: Mapping[int, T],
    open_one: Callable[[int, T], R],
    close_one: Callable[[int, R], None],
    *,
    timeout: float,
    abandon: Callable[[int, T], None] | None = None,
    what: str = "link",
) -> dict[int, R]:
    """Open every item at once, each on a thread of its own; all or nothing.

    Parameters
    ----------
    items : mapping of int to T
        Drone id -> what to open (a link URI...).
    open_one : callable
        ``open_one(drone, item)``: opens it (blocking) and returns the open thing, or raises.
    close_one : callable
        ``close_one(drone, opened)``: closes one that opened (called for every opened one when another
        failed, and for one that opens after the deadline).
    timeout : float
        Bound on the whole, s: a link not open by then counts as failed.
    abandon : callable, optional
        ``abandon(drone, item)``: releases an ``open_one`` still blocked at the deadline (e.g. tells the
        library the connection failed), so that its thread ends.
    what : str
        Names the items in the error ("link").

    Returns
    -------
    dict of int to R
        Drone id -> what ``open_one`` returned, for every item.

    Raises
    ------
    HardwareError
        Naming every drone that failed or timed out and why; every one that opened is closed again.
    """
    slots: dict[int, _Slot[R]] = {d: _Slot() for d in items}
    lock = threading.Lock()

    def work(drone: int, item: T) -> None:
        slot = slots[drone]
        try:
            result = open_one(drone, item)
        except BaseException as exc:  # reported to the caller, never lost on the thread
            slot.error = exc
            slot.done.set()
            return
        with lock:
            late = slot.abandoned
            if not late:
                slot.result = result
                slot.done.set()
        if late:  # opened after the caller gave up on it: nobody else will close it
            _close_quietly(close_one, drone, result)

    threads = [
        threading.Thread(target=work, args=(d, item), name=f"open-{what}-{d}", daemon=True)
        for d, item in items.items()
    ]
    for th in threads:
        th.start()
    deadline = time.monotonic() + timeout
    for d in items:
        slots[d].done.wait(max(0.0, deadline - time.monotonic()))
    failures: dict[int, str] = {}
    with lock:
        for d, slot in slots.items():
            if not slot.done.is_set():
                slot.abandoned = True
                failures[d] = f"not open after {timeout:g} s"
            elif slot.error is not None:
                failures[d] = str(slot.error) or type(slot.error).__name__
    if not failures:
        return {d: slot.result for d, slot in slots.items()}  # type: ignore[misc]
    for d, slot in slots.items():
        if d not in failures and slot.result is not None:
            _close_quietly(close_one, d, slot.result)
    if abandon is not None:
        for d in failures:
            if slots[d].abandoned:
                with contextlib.suppress(Exception):  # giving up must not hide why we give up
                    abandon(d, items[d])
    detail = "; ".join(f"drone {d}: cannot open {items[d]}: {why}" for d, why in sorted(failures.items()))
    raise HardwareError(f"{what}s: {detail} (the other {what}s were closed again)")


def _close_quietly(close_one: Callable[[int, R], None], drone: int, opened: R) -> None:
    with contextlib.suppress(Exception):  # closing after a failure: the failure is what the caller must see
        close_one(drone, opened)
