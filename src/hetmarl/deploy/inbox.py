"""What the transport's callbacks, on zenoh's own threads, hand to one process's loop.

``Inbox`` is the part the plant's ``ActionBox`` and a robot's ``RobotInbox`` share: one
condition that the callbacks write under and the loop waits on, the count of payloads that do not
decode, the robots present under a liveliness key, and a wait that wakes every ``SLICE`` seconds
to look at the stop flag. What each one receives, and when a tick counts as complete, is its own.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import TypeVar

from hetmarl.deploy import wire
from hetmarl.deploy.stopping import Stop
from hetmarl.deploy.transport import Watcher

SLICE = 0.1  # the longest a wait sleeps before looking at the stop flag again

Decoded = TypeVar("Decoded")


class Inbox:
    """State that the transport's callbacks write and one loop reads, behind ``cond``, for a team
    of ``n`` robots. ``cond`` is reentrant: a caller may hold it across ``wait_until`` and what it
    reads afterwards, so that nothing arrives in between."""

    def __init__(self, n: int):
        self.n = n
        self.cond = threading.Condition()
        self.malformed = 0

    def decoded(self, decode: Callable[[bytes], Decoded], payload: bytes) -> Decoded | None:
        """``decode(payload)``, or None for a payload that is not what its key carries: counted in
        ``malformed`` instead of raised on the callback's thread."""
        try:
            return decode(payload)
        except wire.WireError:
            self.malformed += 1
            return None

    def presence(self, which: set[int]) -> Watcher:
        """A liveliness watcher that keeps ``which`` the set of robots (0 to n - 1) whose token is
        present; every change wakes the loop."""

        def on_change(key: str, present: bool) -> None:
            try:
                j = wire.robot_of(key)
            except wire.WireError:
                return
            with self.cond:
                if 0 <= j < self.n:
                    (which.add if present else which.discard)(j)
                self.cond.notify_all()

        return on_change

    def wait_until(self, done: Callable[[], bool], until: float, stop: Stop) -> None:
        """Sleep until ``done()`` (checked under the lock), a stop, or the time ``until``
        (``time.perf_counter``)."""
        with self.cond:
            while not done() and not stop.requested:
                left = until - time.perf_counter()
                if left <= 0:
                    return
                self.cond.wait(min(left, SLICE))
