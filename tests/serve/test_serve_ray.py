"""``cprpn serve --ray`` (issue 22, item 4): the service as a Ray Serve deployment on a local
cluster. Two replicas answer on one port (``/healthz`` names the pid), share uploads and deletes
through the store, plan validated paths, batch concurrent forwards through Ray Serve's batching;
every socket the cluster listens on is on loopback; SIGTERM stops it all (exit 143).
Needs the [ray] extra (required in CI, skipped elsewhere without it)."""
import concurrent.futures
import io
import os
import signal
import time

import numpy as np
import pytest
from PIL import Image

from .conftest import start_serve, stop_process, wait_up

httpx2 = pytest.importorskip("httpx2")
pytest.importorskip("fastapi")
pytest.importorskip("ray.serve")

pytestmark = pytest.mark.slow


def listening() -> dict[tuple[str, int], str]:
    """(address, port) -> socket inode of every TCP socket listening on this machine (/proc)."""
    out = {}
    for name in ("tcp", "tcp6"):
        try:
            with open(f"/proc/net/{name}") as fh:
                lines = fh.read().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            fields = line.split()
            if fields[3] != "0A":  # LISTEN
                continue
            addr, port = fields[1].split(":")
            out[(addr, int(port, 16))] = fields[9]
    return out


def owners(inodes: set[str], pids) -> dict[str, int]:
    """inode -> the pid among ``pids`` that holds that socket."""
    found = {}
    for pid in pids:
        fd_dir = f"/proc/{pid}/fd"
        for fd in os.listdir(fd_dir):
            try:
                link = os.readlink(f"{fd_dir}/{fd}")
            except OSError:
                continue
            if link.startswith("socket:[") and link[8:-1] in inodes:
                found[link[8:-1]] = pid
    return found


LOOPBACK = {"0100007F", "00000000000000000000000001000000", "0000000000000000FFFF00000100007F"}


def _png(a: np.ndarray) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(a).save(buf, format="PNG")
    return buf.getvalue()


@pytest.mark.skipif(not os.path.exists("/proc/net/tcp"), reason="reads listening sockets from /proc")
def test_ray_deployment_serves_replicas_on_loopback_and_stops(tmp_path):
    before = listening()
    proc, url, log = start_serve(tmp_path, "--ray", "--no-maps", "--replicas", "2", "--replica-cpus", "0.5",
                                 "--workers", "4", "--batch-window", "300", "--max-batch", "4",
                                 env={**os.environ, "CPRPN_STORE": str(tmp_path / "store")})
    try:
        wait_up(proc, url, log, 240)
        # two replicas behind the one port
        pids = set()
        for _ in range(60):
            with httpx2.Client(timeout=10) as c:
                pids.add(c.get(f"{url}/healthz").json()["pid"])
            if len(pids) == 2:
                break
        assert len(pids) == 2 and proc.pid not in pids
        # every socket the cluster listens on is on loopback, but for one per replica: Ray
        # Serve's inter-deployment gRPC server, bound to [::] by Ray itself (token-authenticated)
        now = listening()
        opened = {a: now[a] for a in set(now) - set(before)}
        assert opened, "the cluster opened no socket?"
        exposed = {inode: a for a, inode in opened.items() if a[0] not in LOOPBACK}
        held = owners(set(exposed), pids)
        assert set(held) == set(exposed), \
            f"listening beyond loopback, not a replica's: {[a for i, a in exposed.items() if i not in held]}"
        assert sorted(held.values()) == sorted(pids), held  # one each
        # an upload through one replica is served, and deleted, through every one
        free = np.full((40, 60), 254, np.uint8)
        free[5:35, 28:32] = 0  # a wall with gaps at the top and bottom
        mid = httpx2.post(f"{url}/v1/maps", files=[("files", ("m.png", _png(free)))], timeout=60).json()["id"]
        for _ in range(10):
            with httpx2.Client(timeout=10) as c:
                assert c.get(f"{url}/v1/maps/{mid}").status_code == 200
        # concurrent learned plans: valid paths, and Ray Serve batched forwards in a replica
        from cprpn.planning.validate import validate_path

        body = {"map_id": mid, "start": [5, 20], "goal": [55, 20], "planner": "cprpn", "robot_radius_m": 0.0,
                "layers": False}
        with concurrent.futures.ThreadPoolExecutor(6) as ex:
            answers = list(ex.map(lambda _: httpx2.post(f"{url}/v1/plan", json=body, timeout=120), range(6)))
        assert [r.status_code for r in answers] == [200] * 6, [r.text for r in answers]
        reports = [r.json() for r in answers]
        for rep in reports:
            assert rep["status"] == "ok"
            assert validate_path(free > 127, np.asarray(rep["path_px"], float), (5, 20), (55, 20)).ok
        sizes = [rep["info"]["batch"]["size"] for rep in reports if "batch" in rep.get("info", {})]
        assert sizes and max(sizes) >= 2, sizes  # 6 requests on 2 replicas: some share a forward
        assert httpx2.delete(f"{url}/v1/maps/{mid}", timeout=30).status_code == 204
        for _ in range(10):
            with httpx2.Client(timeout=10) as c:
                assert c.get(f"{url}/v1/maps/{mid}").status_code == 404
    finally:
        rc, _ = stop_process(proc, signal.SIGTERM, 120)
    assert rc == 143, log.read_text()
    assert "stopped (SIGTERM)" in log.read_text()
    deadline = time.monotonic() + 30  # the local cluster's processes are gone with it
    while set(listening()) - set(before) and time.monotonic() < deadline:
        time.sleep(0.5)
    assert not set(listening()) - set(before), set(listening()) - set(before)
