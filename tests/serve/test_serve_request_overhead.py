"""What the service adds to a plan stays a few milliseconds on a 1000 x 1000 map: nothing on the
request path reads the whole map per request (the clearance metric's obstacle index is built once
per map) or walks the report twice. Measured as CPU time (the machine may be busy), the planner's
own ``timings_s.total`` subtracted; ``benchmarks/http_overhead.py`` measures the round trip."""
import io
import statistics
import time

import numpy as np
import pytest

pytest.importorskip("fastapi")
pytest.importorskip("httpx2")

from fastapi.testclient import TestClient

from cprpn.serve import Limits, create_app

SIDE = 1000
OVERHEAD_CPU_S = 0.030  # a regression guard (~4 ms quiet, 12 ms seen in a loaded full run, ~45 ms before): the 3 ms target is benchmarks/http_overhead.py's


def _occupancy() -> np.ndarray:
    """Scattered obstacles away from the query's straight path: a cheap plan, so the service's
    own costs are what is measured, and 40,000 obstacle pixels for the clearance metric."""
    occ = np.zeros((SIDE, SIDE), dtype=bool)
    occ[600:, 600:] = np.random.default_rng(0).random((SIDE - 600, SIDE - 600)) < 0.25
    return occ


def test_service_cpu_beyond_the_planner_is_a_few_ms_on_a_1000px_map():
    with TestClient(create_app(Limits(workers=1), maps_dir=None, warm=True)) as c:
        buf = io.BytesIO()
        np.save(buf, _occupancy())
        r = c.post("/v1/maps", files=[("files", ("walls.npy", buf.getvalue()))])
        assert r.status_code == 201, r.text
        body = {"map_id": r.json()["id"], "start": [20, 30], "goal": [700, 420], "planner": "astar",
                "robot_radius_m": 0.0, "layers": False}
        extra = []
        for i in range(25):
            t0 = time.process_time()
            r = c.post("/v1/plan", json=body)
            cpu = time.process_time() - t0
            assert r.status_code == 200 and r.json()["status"] == "ok", r.text
            if i >= 3:  # the map's first requests inflate it and index its obstacles
                extra.append(cpu - r.json()["timings_s"]["total"])
    median = statistics.median(extra)
    print(f"service CPU beyond the planner: median {1e3 * median:.1f} ms "
          f"({len(r.json()['path_px'])} path points)")
    assert median <= OVERHEAD_CPU_S
