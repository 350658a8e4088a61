"""Process-wide state changed only for the duration of a ``with`` block: torch's CPU thread
count, and what Ctrl-C does; and how many cores this process may use.

A command that a script starts with ``&`` inherits SIGINT ignored (POSIX shells do this for
background jobs without job control), so ``kill -INT`` would do nothing; ``sigint_armed`` gives
such a process Python's Ctrl-C back for as long as it trains.

``torch.set_num_threads`` is process-wide: a library call that sets it and returns leaves the
caller's program running at a thread count it never chose.
"""

from __future__ import annotations

import os
import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager

import torch


def usable_cores() -> int:
    """The cores this process may run on (its CPU affinity where the OS has one), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


@contextmanager
def torch_threads(n: int) -> Iterator[None]:
    """Run the block with ``n`` torch CPU threads, then restore the previous count (also on errors)."""
    previous = torch.get_num_threads()
    if n != previous:  # setting it costs a thread-pool resize; skip when nothing changes
        torch.set_num_threads(n)
    try:
        yield
    finally:
        if torch.get_num_threads() != previous:
            torch.set_num_threads(previous)


@contextmanager
def sigint_deferred() -> Iterator[None]:
    """Hold Ctrl-C (SIGINT) back until the block ends, then hand it to the handler that was in
    place (Python's own raises ``KeyboardInterrupt``), so that the block's writes happen all or
    none (the trainer's metrics row and the state it falls back on). The handler sees it as if it
    had just arrived: a sweep worker's records that its run is stopping, so that a second Ctrl-C
    does not cut the final save short. Main thread only, as every signal handler."""
    caught: list[int] = []
    previous = signal.signal(signal.SIGINT, lambda signum, frame: caught.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
    if caught:
        if callable(previous):
            previous(signal.SIGINT, None)
        elif previous != signal.SIG_IGN:  # SIG_DFL, or a handler set outside Python
            raise KeyboardInterrupt


@contextmanager
def sigint_armed() -> Iterator[None]:
    """Run the block with Ctrl-C (SIGINT) raising ``KeyboardInterrupt``, also where this process
    inherited SIGINT ignored, then restore what it was. A handler the caller installed is kept.
    Outside the main thread, where no handler can be set, the block runs as it is."""
    previous = signal.getsignal(signal.SIGINT)
    rearm = threading.current_thread() is threading.main_thread() and previous in (None, signal.SIG_IGN)
    if rearm:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        yield
    finally:
        if rearm:
            signal.signal(signal.SIGINT, previous if previous is not None else signal.SIG_DFL)
