"""``cprpn serve --processes 2`` (issue 22, item 2): two replicas answer on one port (``/healthz``
names the pid), share uploads through the store, a replica killed with SIGKILL is restarted, and
SIGTERM stops the supervisor and every replica (exit 143)."""
import io
import os
import signal
import time

import numpy as np
import pytest

from .conftest import start_serve, stop_process, wait_up
from PIL import Image

httpx2 = pytest.importorskip("httpx2")
pytest.importorskip("fastapi")


def _pids(url: str, tries: int = 60) -> set[int]:
    """Replica pids seen over ``tries`` fresh connections."""
    seen = set()
    for _ in range(tries):
        with httpx2.Client(timeout=5) as c:  # a new connection each time: any replica may take it
            seen.add(c.get(f"{url}/healthz").json()["pid"])
        if len(seen) >= 2:
            break
    return seen


def _wait(cond, timeout_s: float, what: str, log) -> None:
    deadline = time.monotonic() + timeout_s
    while not cond():
        assert time.monotonic() < deadline, f"{what}\n{log.read_text()}"
        time.sleep(0.2)


def test_two_replicas_share_the_port_and_the_store_and_are_kept_alive(tmp_path):
    proc, url, log = start_serve(tmp_path, "--no-maps", "--workers", "1", "--processes", "2",
                                 env={**os.environ, "CPRPN_STORE": str(tmp_path / "store")})
    try:
        wait_up(proc, url, log, 120)
        pids = set()
        _wait(lambda: len(pids.update(_pids(url)) or pids) >= 2, 120, "one replica only", log)
        assert proc.pid not in pids
        # an upload through one replica is served by both
        img = np.full((30, 40), 254, np.uint8)
        buf = io.BytesIO()
        Image.fromarray(img).save(buf, format="PNG")
        mid = httpx2.post(f"{url}/v1/maps", files=[("files", ("m.png", buf.getvalue()))], timeout=30).json()["id"]
        for _ in range(20):
            with httpx2.Client(timeout=5) as c:
                assert c.get(f"{url}/v1/maps/{mid}").status_code == 200
        # SIGKILL one replica: the supervisor starts another, and the service keeps answering
        victim = next(iter(pids))
        os.kill(victim, signal.SIGKILL)
        fresh = set()
        _wait(lambda: len(fresh.update(_pids(url)) or fresh - pids) >= 1, 120, "no replacement replica", log)
        assert victim not in _pids(url, 20)
        assert "restarting it" in log.read_text()
    finally:
        rc, took = stop_process(proc, signal.SIGTERM, 60)
    text = log.read_text()
    assert rc == 143, text
    assert took < 20, text
    assert "Traceback" not in text and "stopping 2 replicas" in text
    for pid in pids | fresh:
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)
