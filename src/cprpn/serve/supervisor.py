"""``cprpn serve --processes N``: N service processes on one listening socket, kept alive.

Why processes: planning is CPU-bound Python and numba, and one process's worker threads share
one interpreter; N processes use N cores. The supervisor binds the socket once and passes it to
every replica (each runs ``cprpn serve --socket-fd FD``; the kernel hands each new connection to
one of the processes waiting in accept), restarts a replica that dies, and passes SIGINT/SIGTERM
on to all of them. Replicas share uploaded maps through the store folder (:mod:`cprpn.serve.mapdir`).
A replica follows its supervisor (:func:`follow_supervisor`): when the supervisor dies, even by
SIGKILL, every replica gets SIGTERM and stops, so none is left serving under PID 1.
Nothing here imports a server.
"""
from __future__ import annotations

import ctypes
import os
import signal
import socket
import subprocess
import sys
import threading
import time

from cprpn.serve.signals import STOP_GRACE_S, StopSignals

POLL_S = 0.2              # how often the supervisor looks at its replicas
RESTART_BACKOFF_S = 1.0   # a replica that died is restarted after this long ...
FAST_DEATHS = 5           # ... and the supervisor gives up after this many deaths in a row ...
FAST_DEATH_S = 10.0       # ... of replicas that lived less than this (a broken start-up, not a crash)
STOP_WAIT_S = STOP_GRACE_S + 10.0  # replicas still alive this long after the stop signal are killed
MAX_PROCESSES = 64        # --processes above this is refused: each replica holds a network (~0.3 GB)
PARENT_POLL_S = 0.5       # where the kernel cannot signal a replica on its parent's death: poll
_PR_SET_PDEATHSIG = 1     # prctl(2)


def replica_command(child_args: list[str], fd: int) -> list[str]:
    """The command line of one replica: this interpreter running ``cprpn serve`` on ``fd``, tied
    to this process (``--supervisor-pid``)."""
    return [sys.executable, "-m", "cprpn.cli", "serve", *child_args, "--socket-fd", str(fd),
            "--supervisor-pid", str(os.getpid())]


def follow_supervisor(pid: int) -> None:
    """Make this replica get SIGTERM (and so stop, as on any SIGTERM) when its supervisor ``pid``
    dies, however it dies: on Linux the kernel sends it (``PR_SET_PDEATHSIG``); elsewhere a
    daemon thread polls the parent every PARENT_POLL_S. A supervisor already gone: SIGTERM now."""
    def gone() -> bool:
        return os.getppid() != pid

    try:
        libc = ctypes.CDLL(None, use_errno=True)
        armed = libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0) == 0
    except (OSError, AttributeError):  # not Linux
        armed = False
    if armed:
        if gone():  # it died before the death signal was armed
            os.kill(os.getpid(), signal.SIGTERM)
        return

    def watch() -> None:
        while not gone():
            time.sleep(PARENT_POLL_S)
        os.kill(os.getpid(), signal.SIGTERM)

    threading.Thread(target=watch, name="cprpn-supervisor-watch", daemon=True).start()


def supervise(sock: socket.socket, n: int, child_args: list[str], say=print) -> int:
    """Run ``n`` replicas on ``sock`` until a stop signal; returns the exit status (128 + the
    signal, or 1 when replicas keep dying at start-up)."""
    fd = sock.fileno()
    os.set_inheritable(fd, True)
    cmd = replica_command(child_args, fd)
    procs: list[subprocess.Popen | None] = [None] * n
    born = [0.0] * n
    due = [0.0] * n          # when a dead replica may be restarted
    fast_deaths = 0
    with StopSignals() as stop:
        stop.serving()
        while stop.signum is None:
            now = time.monotonic()
            for i in range(n):
                if stop.signum is not None:  # a stop while (re)starting replicas: at once
                    break
                p = procs[i]
                if p is not None and p.poll() is not None:
                    lived = now - born[i]
                    say(f"cprpn serve: replica {i} (pid {p.pid}) exited with {p.returncode} after "
                        f"{lived:.1f} s; restarting it")
                    fast_deaths = fast_deaths + 1 if lived < FAST_DEATH_S else 0
                    procs[i], due[i] = None, now + RESTART_BACKOFF_S
                if fast_deaths >= FAST_DEATHS:
                    say(f"cprpn serve: {fast_deaths} replicas died within {FAST_DEATH_S:g} s of starting: giving up")
                    _stop_all(procs, signal.SIGTERM)
                    return 1
                if procs[i] is None and now >= due[i]:
                    procs[i] = subprocess.Popen(cmd, pass_fds=(fd,))
                    born[i] = now
            time.sleep(POLL_S)
        say(f"cprpn serve: stopping {n} replicas ({stop.name})")
        _stop_all(procs, stop.signum)
        return stop.exit_code


def _stop_all(procs: list, signum: int) -> None:
    """Pass ``signum`` to every live replica, wait for them, kill what is left after STOP_WAIT_S."""
    live = [p for p in procs if p is not None and p.poll() is None]
    for p in live:
        p.send_signal(signum)
    deadline = time.monotonic() + STOP_WAIT_S
    for p in live:
        try:
            p.wait(max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
