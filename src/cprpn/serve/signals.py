"""Stop signals of the long-running commands (``cprpn serve``, ``cprpn ros``).

Why one helper: both must stop promptly on SIGINT (Ctrl-C) and SIGTERM (``docker stop``, systemd,
``ros2 launch``), print no traceback, and exit with 128 + the signal (130, 143) as every cprpn
command does. During start-up (loading the network) a signal abandons start-up at once; while
serving, the command's own loop (or uvicorn, which takes the signals over while it runs) ends and
the command returns :attr:`StopSignals.exit_code`.
Nothing here imports a server or ROS.
"""
from __future__ import annotations

import logging
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
STOP_GRACE_S = 1.0  # how long work still running at a stop may take before it is abandoned


class Interrupted(Exception):
    """A stop signal arrived during start-up."""


class StopSignals:
    """``with StopSignals() as stop:`` records the first SIGINT/SIGTERM in ``stop.signum``.

    During start-up the handler also raises :class:`Interrupted`; after :meth:`serving` it only
    records the signal and calls ``wake`` (the command polls ``stop.signum`` or is told to stop by
    ``wake``). The previous handlers come back on exit.
    """

    def __init__(self) -> None:
        self.signum: int | None = None
        self._starting = True
        self._wake: Callable[[], None] | None = None
        self._previous: dict = {}

    def serving(self, wake: Callable[[], None] | None = None) -> None:
        """Start-up is over: a signal no longer raises; ``wake()`` is called instead."""
        self._starting = False
        self._wake = wake

    def __enter__(self) -> StopSignals:
        for sig in STOP_SIGNALS:
            self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def reclaim(self) -> None:
        """Install the handlers again: a library that replaced one (``ray.init`` sets its own
        SIGTERM handler) no longer gets the signal; the handlers restored on exit are unchanged."""
        for sig in STOP_SIGNALS:
            signal.signal(sig, self._handle)

    def __exit__(self, *exc) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)

    def _handle(self, signum: int, frame) -> None:
        if self.signum is not None:
            return
        self.signum = signum
        if self._starting:
            raise Interrupted(signum)
        if self._wake is not None:
            self._wake()

    @property
    def name(self) -> str:
        return signal.Signals(self.signum).name if self.signum is not None else ""

    @property
    def exit_code(self) -> int:
        """0 without a signal, else 128 + the signal: 130 after SIGINT, 143 after SIGTERM."""
        return 0 if self.signum is None else 128 + self.signum


def leave_if_busy(idle: Callable[[float], bool], exit_code: int, say: Callable[[str], None],
                  grace_s: float = STOP_GRACE_S) -> None:
    """Wait up to ``grace_s`` for ``idle(timeout) -> bool``; if work is still running then, say
    so and end the process now with ``exit_code``: a planning thread cannot be interrupted, and
    Python would otherwise wait for it at exit (a SIGTERM mid-plan kept ``cprpn ros`` for the
    whole plan, 30 s and more)."""
    if idle(grace_s):
        return
    say(f"work still running after {grace_s:g} s: abandoned")
    exit_now(exit_code)


def exit_now(exit_code: int) -> None:
    """End the process with ``exit_code`` now, output flushed, without the interpreter's teardown
    (with torch and numba loaded it takes 0.7 s alone and seconds on a busy machine: a stopped
    service, or a replica whose supervisor died, would linger that long)."""
    logging.shutdown()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(exit_code)


def wait_until(cond: Callable[[], bool], timeout_s: float, period_s: float = 0.02) -> bool:
    """Poll ``cond`` until it holds (True) or ``timeout_s`` passes (False)."""
    deadline = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() >= deadline:
            return False
        time.sleep(period_s)
    return True


class BusyCount:
    """How many callbacks are running, for a stop that waits for them (:func:`leave_if_busy`):
    ``with busy.running():`` around each, ``busy.wait_idle(timeout_s)`` when stopping."""

    def __init__(self) -> None:
        self._n = 0
        self._idle = threading.Condition()

    @contextmanager
    def running(self) -> Iterator[None]:
        with self._idle:
            self._n += 1
        try:
            yield
        finally:
            with self._idle:
                self._n -= 1
                self._idle.notify_all()

    def wait_idle(self, timeout_s: float) -> bool:
        """True once no callback runs (False if one still does after ``timeout_s``)."""
        with self._idle:
            return self._idle.wait_for(lambda: self._n == 0, timeout_s)
