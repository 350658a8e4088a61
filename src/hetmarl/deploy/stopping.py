"""Ctrl-C for the long-running processes (robot, plant, deploy-local): a flag, not an exception.

Python's default SIGINT handler raises ``KeyboardInterrupt`` wherever the main thread happens to
be, for instance inside a zenoh call or between writing two lines of a log, and prints a
traceback. These processes instead set a flag that their loops check between ticks, so they finish
the tick, close their zenoh session (their peers then see them leave), print their summary and
exit with 128 + the signal number (130 for Ctrl-C, 143 for SIGTERM), the shell's convention. A
second Ctrl-C while shutting down changes nothing.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager

from hetmarl.errors import HetmarlError

SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Stop:
    def __init__(self) -> None:
        self.event = threading.Event()
        self.signal: int | None = None

    def __call__(self, signum: int, _frame=None) -> None:
        if self.signal is None:
            self.signal = signum
        self.event.set()

    @property
    def requested(self) -> bool:
        return self.event.is_set()

    def wait(self, seconds: float) -> bool:
        """Sleep up to ``seconds``; True if a stop was asked for (at once, not at the end)."""
        return self.event.wait(max(0.0, seconds))

    @property
    def exit_code(self) -> int:
        return 128 + (self.signal or signal.SIGINT)


@contextmanager
def stop_on_signals() -> Iterator[Stop]:
    """A ``Stop`` set by SIGINT and SIGTERM while the block runs; the old handlers come back after."""
    stop = Stop()
    if threading.current_thread() is not threading.main_thread():  # signals reach the main thread only
        yield stop
        return
    previous = {s: signal.signal(s, stop) for s in SIGNALS}
    try:
        yield stop
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)


def run_as_module(prog: str, add_arguments: Callable, settings_from: Callable, run: Callable, argv: list[str] | None) -> int:
    """``python -m hetmarl.deploy.MODULE``: the command without the CLI's other imports (a robot then
    starts in under a second). Parse ``argv``, ``run(settings_from(args))``, and a HetmarlError is
    one line and exit status 2, as in ``hetmarl``."""
    p = argparse.ArgumentParser(prog=prog)
    add_arguments(p)
    try:
        return run(settings_from(p.parse_args(argv)))
    except HetmarlError as err:
        print(f"hetmarl: error: {err}", file=sys.stderr)
        return 2
