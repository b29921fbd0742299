"""``cprpn serve --ray`` stops within 10 s of SIGTERM with a 25 s plan in flight and a keep-alive
client connected (Serve's own graceful shutdown waited for the plan, then 30 s on its controller),
and no process of its local Ray cluster outlives it. Needs the [ray] extra (required
in CI, skipped elsewhere without it)."""
import os
import signal
import threading
import time

import pytest

from .conftest import start_serve, wait_up, wall_maps

httpx2 = pytest.importorskip("httpx2")
pytest.importorskip("fastapi")
pytest.importorskip("ray.serve")

pytestmark = pytest.mark.slow



def descendants(root: int) -> set[int]:
    """Every process below ``root`` (/proc)."""
    children: dict[int, list[int]] = {}
    for name in os.listdir("/proc"):
        if name.isdigit():
            try:
                with open(f"/proc/{name}/stat") as fh:
                    ppid = int(fh.read().rsplit(")", 1)[1].split()[1])
            except (OSError, ValueError):
                continue
            children.setdefault(ppid, []).append(int(name))
    out, todo = set(), [root]
    while todo:
        for kid in children.get(todo.pop(), []):
            out.add(kid)
            todo.append(kid)
    return out


def running(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def test_ray_service_stops_within_10_s_and_leaves_no_process(tmp_path):
    proc, url, log = start_serve(tmp_path, "--ray", "--replicas", "1", "--no-store", "--workers", "1",
                                 "--maps-dir", str(wall_maps(tmp_path, 200, 200)))
    ray_pids: set[int] = set()
    try:
        wait_up(proc, url, log, 300)
        ray_pids = descendants(proc.pid)
        keep_alive = httpx2.Client(base_url=url, timeout=30)
        for _ in range(3):
            assert keep_alive.get("/healthz").status_code == 200
        long_plan = {"map_id": "movingai-wall", "start": [10, 100], "goal": [190, 100], "planner": "rrtstar",
                     "time_limit": 25.0, "robot_radius_m": 0.0, "layers": False}
        threading.Thread(target=lambda: _ignore(lambda: httpx2.post(f"{url}/v1/plan", json=long_plan, timeout=60)),
                         daemon=True).start()
        deadline = time.monotonic() + 30
        while keep_alive.get("/healthz").json()["in_progress"] == 0:  # the plan is running
            assert time.monotonic() < deadline, log.read_text()
            time.sleep(0.2)
        t0 = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        rc = proc.wait(60)
        took = time.monotonic() - t0
        keep_alive.close()
        assert rc == 143, log.read_text()
        assert took < 10, f"stopped after {took:.1f} s\n{log.read_text()}"
        deadline = time.monotonic() + 5
        while any(running(p) for p in ray_pids) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert not [p for p in ray_pids if running(p)], "Ray processes outlived the service"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(30)
        for pid in ray_pids | descendants(proc.pid):
            if running(pid):
                os.kill(pid, signal.SIGKILL)


def _ignore(call) -> None:
    try:
        call()
    except httpx2.HTTPError:  # the service stopped under it: expected
        pass
