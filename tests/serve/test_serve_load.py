"""A bounded loopback load test: 8 clients x 25 plan requests against the live service.

Traffic goes to 127.0.0.1 only; the loops are bounded in count and each request in time. The
learned planner (the default) runs on a small shared map, so the test measures the service (queue,
worker pool, JSON) as much as the network. Prints p50/p99 latency; asserts no errors.
"""
import threading
import time

import numpy as np
import pytest

httpx2 = pytest.importorskip("httpx2")

from cprpn.bench.suites import default_maps_dir

pytestmark = pytest.mark.skipif(default_maps_dir() is None, reason="shared maps not found")
CLIENTS, REQUESTS = 8, 25
REQUEST_TIMEOUT_S = 60.0


def queries(n: int = 4, seed: int = 0) -> list[tuple[list[int], list[int]]]:
    """Seeded start/goal pairs on free pixels of the inflated map, at least 30 px apart."""
    from cprpn.maps.io import load_map

    free = load_map(default_maps_dir() / "ros" / "lse_arena.yaml").inflate(0.1).free
    rows, cols = np.nonzero(free)
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        a, b = rng.choice(len(rows), 2, replace=False)
        if np.hypot(cols[a] - cols[b], rows[a] - rows[b]) >= 30:
            out.append(([int(cols[a]), int(rows[a])], [int(cols[b]), int(rows[b])]))
    return out


def test_eight_clients_twenty_five_requests_each(live_server, capsys):
    pairs = queries()
    latencies: list[float] = []
    failures: list[str] = []
    lock = threading.Lock()

    def client(k: int) -> None:
        with httpx2.Client(base_url=live_server, timeout=REQUEST_TIMEOUT_S) as c:
            for i in range(REQUESTS):
                start, goal = pairs[(k + i) % len(pairs)]
                body = {"map_id": "ros-lse_arena", "start": start, "goal": goal, "layers": i % 2 == 0}
                t0 = time.perf_counter()
                try:
                    r = c.post("/v1/plan", json=body)
                    ok = r.status_code == 200 and r.json()["status"] in ("ok", "no_path")
                    why = f"{r.status_code} {r.text[:200]}"
                except httpx2.HTTPError as e:
                    ok, why = False, repr(e)
                dt = time.perf_counter() - t0
                with lock:
                    latencies.append(dt)
                    if not ok:
                        failures.append(why)

    # warm-up: one request, so the first-use costs (network on this map size) are not counted
    with httpx2.Client(base_url=live_server, timeout=REQUEST_TIMEOUT_S) as c:
        assert c.post("/v1/plan", json={"map_id": "ros-lse_arena", "start": pairs[0][0],
                                        "goal": pairs[0][1]}).status_code == 200
    t0 = time.perf_counter()
    threads = [threading.Thread(target=client, args=(k,)) for k in range(CLIENTS)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=CLIENTS * REQUESTS * REQUEST_TIMEOUT_S)
    wall = time.perf_counter() - t0
    lat = np.asarray(latencies) * 1e3
    with capsys.disabled():
        print(f"\nload test: {CLIENTS} clients x {REQUESTS} requests = {len(lat)} in {wall:.1f} s "
              f"({len(lat) / wall:.1f} req/s); latency p50 {np.percentile(lat, 50):.0f} ms, "
              f"p99 {np.percentile(lat, 99):.0f} ms, max {lat.max():.0f} ms; errors {len(failures)}")
    assert len(lat) == CLIENTS * REQUESTS
    assert not failures, failures[:3]
