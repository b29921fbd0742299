"""Busy processes beside a benchmark run (``cprpn bench --contention N``).

A robot's computer is never idle, and a planner whose threads stall when other processes want the
cores is not usable there; so the bench can measure itself under load. :class:`Contention` starts
N processes that each keep one core busy with plain integer arithmetic (a fresh interpreter
running a few lines, no NumPy, no BLAS threads, so one process is exactly one core's worth of
demand), waits until every one is spinning, and stops them when its ``with`` block ends, however
it ends (terminate, then kill). They are bounded on their own too: each exits at its deadline
(``max_s``) or as soon as the process that started it is gone, so a killed bench leaves nothing
behind for long.
"""
from __future__ import annotations

import os
import subprocess
import sys

from cprpn.errors import ConfigError

CONTENTION_MAX_S = 6 * 3600.0  # a busy process's own deadline: no bench run lasts longer
STOP_TIMEOUT_S = 5.0           # grace between terminate and kill

# argv: [duration_s, parent_pid]. Prints one line when spinning; checks the clock and its parent
# every few thousand iterations (~1 ms) and exits when the deadline passed or the parent changed.
_SPIN = """\
import os, sys, time
end = time.monotonic() + float(sys.argv[1])
parent = int(sys.argv[2])
print("spinning", flush=True)
x = 1
while time.monotonic() < end and os.getppid() == parent:
    for _ in range(5000):
        x = (x * 1103515245 + 12345) & 0xFFFFFFFF
"""


class Contention:
    """``with Contention(n) as load: ...`` runs the block beside ``n`` busy processes.

    ``load.pids`` are their process ids; ``load.ended_early`` says (after the block) whether any
    exited before it was stopped (its deadline came first), i.e. the load did not last the run.
    ``n = 0`` does nothing.
    """

    def __init__(self, n: int, max_s: float = CONTENTION_MAX_S) -> None:
        if isinstance(n, bool) or not isinstance(n, int) or n < 0:
            raise ConfigError(f"--contention must be a whole number of processes >= 0, got {n!r}")
        if not max_s > 0:
            raise ConfigError(f"contention deadline must be positive, got {max_s!r}")
        self.n = n
        self.max_s = float(max_s)
        self._procs: list[subprocess.Popen] = []
        self.ended_early = False

    @property
    def pids(self) -> list[int]:
        return [p.pid for p in self._procs]

    def __enter__(self) -> "Contention":
        try:
            for _ in range(self.n):
                self._procs.append(subprocess.Popen(
                    [sys.executable, "-I", "-c", _SPIN, repr(self.max_s), str(os.getpid())],
                    stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                    text=True))
            for p in self._procs:  # each prints one line once it spins (EOF if it died)
                if p.stdout.readline().strip() != "spinning":
                    raise ConfigError("contention: a busy process failed to start")
        except BaseException:
            self._stop()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop()

    def _stop(self) -> None:
        self.ended_early = any(p.poll() is not None for p in self._procs)
        for p in self._procs:
            if p.poll() is None:
                p.terminate()
        for p in self._procs:
            try:
                p.wait(STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
            if p.stdout is not None:
                p.stdout.close()
