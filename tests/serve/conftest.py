"""HTTP service tests: in-process API tests, a live loopback server for the browser and load
tests, and schema fuzzing.

Without the [serve] (or [ray]) extra or a Chromium the tests skip; in CI (CI=true) they are required, so a
missing dependency fails the run instead of passing it silently.
"""
import os
import shutil
import socket
import threading
import time
from pathlib import Path

import pytest

SERVE_MODULES = ("fastapi", "uvicorn", "httpx2", "python_multipart", "playwright", "schemathesis",
                 "ray.serve")  # the last: the [ray] extra, for the Ray Serve deployment's test


def chromium_path() -> str | None:
    """The system Chromium (Debian's package): $CPRPN_CHROMIUM, else chromium on PATH."""
    env = os.environ.get("CPRPN_CHROMIUM")
    if env:
        return env if Path(env).is_file() else None
    return shutil.which("chromium") or shutil.which("chromium-browser")


if os.environ.get("CI", "").lower() == "true":
    import importlib

    for _name in SERVE_MODULES:
        try:
            importlib.import_module(_name)
        except ImportError as e:
            raise RuntimeError(f"CI must run the HTTP service tests, but {e.name} is missing: "
                               f"install the [serve], [ray] and [test] extras (the README's test line)"
                               ) from e
    if chromium_path() is None:
        raise RuntimeError("CI must run the browser test, but no chromium was found: "
                           "apt-get install -y chromium (the README's test line)")


@pytest.fixture(scope="session")
def chromium() -> str:
    """Path of the system Chromium; skips without one (CI errors at import instead)."""
    path = chromium_path()
    if path is None:
        pytest.skip("no chromium found (apt-get install -y chromium)")
    return path


@pytest.fixture(scope="session")
def live_server():
    """The service on 127.0.0.1 (an ephemeral port) in a background thread; yields its URL."""
    pytest.importorskip("fastapi")
    uvicorn = pytest.importorskip("uvicorn")
    from cprpn.serve import Limits, create_app

    app = create_app(Limits(request_timeout_s=60.0), warm=True)
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.bind(("127.0.0.1", 0))
    port = sock.getsockname()[1]
    server = uvicorn.Server(uvicorn.Config(app, log_level="warning", lifespan="on"))
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
    thread.start()
    deadline = time.monotonic() + 30
    while not server.started:
        assert time.monotonic() < deadline and thread.is_alive(), "the test server did not start"
        time.sleep(0.02)
    yield f"http://127.0.0.1:{port}"
    server.should_exit = True
    thread.join(timeout=10)
    sock.close()


def service_up(url: str) -> bool:
    """Whether a started ``cprpn serve`` answers ``/healthz`` at ``url`` yet."""
    import httpx2

    try:
        return httpx2.get(f"{url}/healthz", timeout=2).status_code == 200
    except httpx2.HTTPError:
        return False


def stop_process(proc, sig, timeout_s: float) -> tuple[int, float]:
    """Send ``sig`` to a started ``cprpn serve`` and wait: (exit status, seconds it took); a
    process still alive after ``timeout_s`` is killed and the test fails."""
    import subprocess

    t0 = time.monotonic()
    proc.send_signal(sig)
    try:
        return proc.wait(timeout=timeout_s), time.monotonic() - t0
    except subprocess.TimeoutExpired:
        proc.kill()
        raise


def start_serve(tmp_path: Path, *args: str, env: dict | None = None):
    """``cprpn serve --port P *args`` as a process on a free loopback port, its output in
    ``tmp_path / "serve.log"``: (process, URL, log path). The test stops it."""
    import subprocess
    import sys

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    log = tmp_path / "serve.log"
    with open(log, "w") as out:
        proc = subprocess.Popen([sys.executable, "-m", "cprpn.cli", "serve", "--port", str(port), *args],
                                stdout=out, stderr=subprocess.STDOUT, env=env)
    return proc, f"http://127.0.0.1:{port}", log


def wait_up(proc, url: str, log: Path, timeout_s: float) -> None:
    """Wait until the started service answers ``/healthz``; fails with its log if it exits or
    takes longer than ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while not service_up(url):
        assert proc.poll() is None and time.monotonic() < deadline, log.read_text()
        time.sleep(0.2)


def wall_maps(tmp_path: Path, width: int, height: int) -> Path:
    """A maps folder holding one Moving AI map ``movingai-wall``: ``width`` x ``height`` cells
    with a vertical wall down the middle, open for the top and bottom tenth (a detour)."""
    rows = ["." * width] * height
    wall = "." * (width // 2) + "@" + "." * (width - width // 2 - 1)
    rows[height // 10: height - height // 10] = [wall] * (height - 2 * (height // 10))
    folder = tmp_path / "maps"
    (folder / "movingai").mkdir(parents=True)
    (folder / "movingai" / "wall.map").write_text(
        f"type octile\nheight {height}\nwidth {width}\nmap\n" + "\n".join(rows) + "\n")
    return folder
