"""``cprpn serve --processes N``: replicas never outlive their supervisor (a SIGKILLed supervisor's
replicas are gone within seconds, none left under PID 1), a stop signal while replicas are being
started stops at once, and N is bounded."""
import os
import signal
import socket
import subprocess
import sys
import time

import pytest

from .conftest import service_up, start_serve

httpx2 = pytest.importorskip("httpx2")
pytest.importorskip("fastapi")


def _alive(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie, dead but not yet reaped by its new parent, does not)."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] != "Z"
    except (FileNotFoundError, ProcessLookupError):
        return False


def _kill(pids) -> None:
    for pid in pids:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


def test_replicas_exit_when_the_supervisor_is_sigkilled(tmp_path):
    proc, url, log = start_serve(tmp_path, "--no-maps", "--no-store", "--workers", "1", "--processes", "2")
    pids: set[int] = set()
    try:
        deadline = time.monotonic() + 120
        while len(pids) < 2:
            assert proc.poll() is None and time.monotonic() < deadline, log.read_text()
            if service_up(url):
                with httpx2.Client(timeout=5) as c:  # a fresh connection: any replica may take it
                    pids.add(c.get(f"{url}/healthz").json()["pid"])
            else:
                time.sleep(0.2)
        proc.kill()  # SIGKILL: the supervisor passes nothing on
        proc.wait(10)
        deadline = time.monotonic() + 5
        while any(_alive(p) for p in pids) and time.monotonic() < deadline:
            time.sleep(0.1)
        left = [p for p in pids if _alive(p)]
        assert not left, f"replicas {left} outlived their supervisor\n{log.read_text()}"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
        _kill(p for p in pids if _alive(p))


def test_a_stop_signal_while_replicas_start_stops_at_once(monkeypatch):
    """SIGTERM arriving while the supervisor starts its replicas: no further replica is started,
    those started are stopped, exit 143."""
    from cprpn.serve import supervisor

    started: list[subprocess.Popen] = []
    real_popen = subprocess.Popen

    def popen(cmd, **kw):
        p = real_popen([sys.executable, "-c", "import time; time.sleep(60)"])
        started.append(p)
        if len(started) == 3:
            os.kill(os.getpid(), signal.SIGTERM)  # handled by the supervisor's StopSignals
        return p

    monkeypatch.setattr(supervisor.subprocess, "Popen", popen)
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        try:
            t0 = time.monotonic()
            assert supervisor.supervise(sock, 40, [], say=lambda text: None) == 143
            assert time.monotonic() - t0 < 10
        finally:
            _kill(p.pid for p in started if p.poll() is None)
    assert len(started) == 3
    assert all(p.poll() is not None for p in started)


def test_processes_is_bounded_and_more_than_the_cores_is_warned_about(capsys):
    from cprpn.cli import main
    from cprpn.cli.serve_cmd import check_processes
    from cprpn.serve.limits import default_workers
    from cprpn.serve.supervisor import MAX_PROCESSES

    for n in (0, MAX_PROCESSES + 1, 1000):
        assert main(["serve", "--no-maps", "--no-store", "--processes", str(n)]) == 1
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and f"--processes must be in 1..{MAX_PROCESSES}, got {n}" in err[0], err
    check_processes(default_workers())
    assert capsys.readouterr().err == ""
    check_processes(default_workers() + 1)
    err = capsys.readouterr().err
    assert "warning" in err and f"--processes {default_workers() + 1}" in err and "cores" in err
