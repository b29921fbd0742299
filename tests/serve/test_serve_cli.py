"""``cprpn serve`` and ``cprpn ros`` as commands: bad options are one line and exit 1; the server
starts on loopback, answers, and stops cleanly on Ctrl-C."""
import os
import signal
import socket
import subprocess
import sys
import time

import pytest

from cprpn.cli import main

httpx2 = pytest.importorskip("httpx2")
pytest.importorskip("fastapi")


@pytest.mark.parametrize("argv, words", [
    (["serve", "--port", "0"], "--port"),
    (["serve", "--workers", "0", "--no-maps"], "workers"),
    (["ros", "--planner", "nope"], "unknown planner"),
    (["ros", "--robot-radius=-1"], "--robot-radius"),
])
def test_bad_options_are_one_line_and_exit_1(argv, words, capsys):
    assert main(argv) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and words in err[0] and "Traceback" not in err[0]


def test_cprpn_serve_starts_answers_and_stops(tmp_path):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    log = tmp_path / "serve.log"
    with open(log, "w") as out:
        proc = subprocess.Popen([sys.executable, "-m", "cprpn.cli", "serve", "--port", str(port),
                                 "--no-maps", "--workers", "1"], stdout=out,
                                stderr=subprocess.STDOUT, env=os.environ.copy())
    try:
        deadline = time.monotonic() + 90
        while True:
            assert proc.poll() is None, log.read_text()
            try:
                r = httpx2.get(f"http://127.0.0.1:{port}/healthz", timeout=2)
                break
            except httpx2.HTTPError:
                assert time.monotonic() < deadline, log.read_text()
                time.sleep(0.2)
        assert r.status_code == 200 and r.json()["workers"] == 1 and r.json()["maps"] == 0
        assert httpx2.get(f"http://127.0.0.1:{port}/", timeout=5).status_code == 200
    finally:
        proc.send_signal(signal.SIGINT)
        rc = proc.wait(timeout=30)
    assert rc == 0, log.read_text()
    assert f"http://127.0.0.1:{port}/" in log.read_text()
