"""Ctrl-C for the long-running processes (robot, plant, deploy-local): a flag, not an exception.

Python's default SIGINT handler raises ``KeyboardInterrupt`` wherever the main thread happens to
be, for instance inside a zenoh call or between writing two lines of a log, and prints a
traceback. These processes instead set a flag that their loops check between ticks, so they finish
the tick, close their zenoh session (their peers then see them leave), print their summary and
exit with 128 + the signal number (130 for Ctrl-C, 143 for SIGTERM), the shell's convention. A
second Ctrl-C while shutting down changes nothing.

``deploy-local`` starts its children with SIGINT and SIGTERM blocked (``signals_blocked``): a
signal that reaches a child while it is still importing stays pending, instead of raising
``KeyboardInterrupt`` in the import, and is delivered as the flag once ``stop_on_signals`` has
installed it. It also names itself in each child's environment (``PARENT_ENV``); a child then
watches its parent (``watch_parent``) and stops, with 129 (as after a hang-up), when the parent is
gone, whatever killed it: a ``kill -9`` of deploy-local leaves no robot behind.
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager

from hetmarl.errors import HetmarlError

SIGNALS = (signal.SIGINT, signal.SIGTERM)
PARENT_ENV = "HETMARL_PARENT_PID"
"""Set by deploy-local in its children's environment: the pid whose end ends them."""
SCRATCH_ENV = "HETMARL_PARENT_SCRATCH"
"""Set by deploy-local with its temporary export directory: an orphaned child removes it."""
PARENT_GONE = signal.SIGHUP
"""The signal number a stop for a vanished parent is reported as (exit status 129)."""
WATCH_EVERY = 0.1  # seconds between two looks at the parent
GONE_GRACE = 5.0  # seconds an orphaned child gets to finish its tick and close before it exits anyway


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

    @property
    def why(self) -> str:
        return "stopped: its parent process is gone" if self.signal == PARENT_GONE else "stopped by signal"


_current: list[Stop] = []  # the Stop of the running ``stop_on_signals`` block, for ``watch_parent``


@contextmanager
def stop_on_signals() -> Iterator[Stop]:
    """A ``Stop`` set by SIGINT and SIGTERM while the block runs; the old handlers come back after.

    The handlers are installed before the two signals are unblocked, so one that came while they
    were blocked (``signals_blocked``) sets the flag as soon as the block begins."""
    stop = Stop()
    if threading.current_thread() is not threading.main_thread():  # signals reach the main thread only
        yield stop
        return
    previous = {s: signal.signal(s, stop) for s in SIGNALS}
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_UNBLOCK, SIGNALS)
    _current.append(stop)
    try:
        yield stop
    finally:
        _current.remove(stop)
        for s, handler in previous.items():
            signal.signal(s, handler)


@contextmanager
def signals_blocked() -> Iterator[None]:
    """SIGINT and SIGTERM held back in this thread while the block runs: a process started inside
    inherits the mask, and a signal sent to it waits until it unblocks them. Elsewhere than POSIX,
    nothing is held."""
    if not hasattr(signal, "pthread_sigmask"):
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, SIGNALS)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def watch_parent() -> None:
    """When ``PARENT_ENV`` names this process's parent, stop once that parent is gone.

    The look is at ``os.getppid()``: a process whose parent dies is handed to another (init or a
    subreaper), whatever the cause. Its output then goes nowhere (the pipes' reader is gone), so it
    is sent to the null device; the running ``stop_on_signals`` block is stopped (exit 129), and a
    process that has none yet, or that does not finish within ``GONE_GRACE``, exits at once. The
    parent's temporary export (``SCRATCH_ENV``) is removed on the way."""
    value = os.environ.get(PARENT_ENV, "")
    if not value.isdigit():
        return
    parent = int(value)

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(WATCH_EVERY)
        null = os.open(os.devnull, os.O_WRONLY)
        os.dup2(null, 1)
        os.dup2(null, 2)
        scratch = os.environ.get(SCRATCH_ENV)
        if scratch:
            shutil.rmtree(scratch, ignore_errors=True)
        if _current:
            _current[-1](PARENT_GONE)
            time.sleep(GONE_GRACE)
        os._exit(128 + PARENT_GONE)

    threading.Thread(target=watch, name="watch-parent", daemon=True).start()


def run_as_module(prog: str, add_arguments: Callable, settings_from: Callable, run: Callable, argv: list[str] | None) -> int:
    """``python -m hetmarl.deploy.MODULE``: the command without the CLI's other imports (a robot then
    starts in under a second). Parse ``argv``, ``run(settings_from(args))``, and a HetmarlError is
    one line and exit status 2, as in ``hetmarl``; a Ctrl-C before the run's own handler is
    installed is exit status 130, without a traceback."""
    watch_parent()
    p = argparse.ArgumentParser(prog=prog)
    add_arguments(p)
    try:
        return run(settings_from(p.parse_args(argv)))
    except HetmarlError as err:
        print(f"hetmarl: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
