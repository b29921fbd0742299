"""A fresh ``cprpn serve`` has paid its one-time costs (kernels compiled or loaded, the report's
and pictures' imports) before ``/healthz`` answers: its first plan costs about what later ones do."""
import signal
import statistics
import time

import pytest

from .conftest import start_serve, stop_process, wait_up, wall_maps

httpx2 = pytest.importorskip("httpx2")
pytest.importorskip("fastapi")



def test_the_first_plan_after_healthz_is_as_fast_as_the_next(tmp_path):
    proc, url, log = start_serve(tmp_path, "--no-store", "--workers", "1",
                                 "--maps-dir", str(wall_maps(tmp_path, 40, 30)))
    try:
        wait_up(proc, url, log, 120)
        body = {"map_id": "movingai-wall", "start": [3, 15], "goal": [37, 15], "planner": "astar",
                "robot_radius_m": 0.0}
        took = []
        with httpx2.Client(base_url=url, timeout=60) as c:
            for _ in range(6):
                t0 = time.perf_counter()
                r = c.post("/v1/plan", json=body)
                took.append(time.perf_counter() - t0)
                assert r.status_code == 200 and r.json()["status"] == "ok", r.text
        later = statistics.median(took[1:])
        print(f"first plan {1e3 * took[0]:.0f} ms, later median {1e3 * later:.1f} ms")
        assert took[0] <= later + 0.15, f"first {took[0]:.3f} s, later {later:.3f} s\n{log.read_text()}"
    finally:
        stop_process(proc, signal.SIGTERM, 30)
