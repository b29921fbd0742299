"""What ``cprpn serve`` adds to a plan: HTTP round trip against the planner's own time.

One ``cprpn serve --processes 1 --workers 1`` on loopback, one client sending requests one after
another (keep-alive), each a seeded connected query on a shared map; per map it prints the
medians of the round trip and of the answer's ``timings_s.total`` (the planner's own clock) and
the overhead between them (median and p90 of round trip - total, per request). The first line is
the first plan request a fresh server answers after ``/healthz`` says it is up, against the later
ones: what a service that warms up before reporting ready saves its first client.

    python benchmarks/http_overhead.py --planner astar --requests 100 \\
        --maps movingai-dev-Paris_1_256 movingai-dev-TheFrozenSea

Maps are service ids (``GET /v1/maps``); the defaults are a 256² and a 1024² Moving AI game/city map.
"""
from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import httpx2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from fleet_load import Config, Service, plan_body, queries, shared_free  # noqa: E402

DEFAULT_MAPS = ("movingai-dev-Paris_1_256", "movingai-dev-TheFrozenSea")


def timed_plans(c: httpx2.Client, bodies: list[dict]) -> tuple[list[float], list[float]]:
    """(round trips, planner totals) in seconds of ``bodies`` sent one after another."""
    rtt, total = [], []
    for body in bodies:
        t0 = time.perf_counter()
        r = c.post("/v1/plan", json=body)
        dt = time.perf_counter() - t0
        r.raise_for_status()
        report = r.json()
        assert report["status"] == "ok", report
        rtt.append(dt)
        total.append(report["timings_s"]["total"])
    return rtt, total


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--maps", nargs="+", default=list(DEFAULT_MAPS), help="shared map ids")
    ap.add_argument("--planner", default="astar")
    ap.add_argument("--requests", type=int, default=100, help="timed requests per map (bounded: <= 2000)")
    ap.add_argument("--queries", type=int, default=20, help="distinct seeded queries per map, cycled")
    a = ap.parse_args(argv)
    if not 1 <= a.requests <= 2000:
        ap.error("--requests must be in 1..2000")
    qs = {m: queries(a.queries, map_id=m) for m in a.maps}
    with tempfile.TemporaryDirectory(prefix="cprpn-overhead-store-") as store:
        svc = Service(Config("1x1"), Path(store))
        try:
            up_s = svc.wait_up()
            with httpx2.Client(base_url=svc.url, timeout=60) as c:
                first_map = a.maps[0]
                first_rtt, _ = timed_plans(c, [plan_body(*qs[first_map][0], first_map, a.planner)])
                later, _ = timed_plans(c, [plan_body(*qs[first_map][0], first_map, a.planner)] * 5)
                print(f"first plan request after /healthz was up ({up_s:.1f} s after start): "
                      f"{1e3 * first_rtt[0]:.0f} ms; the same request again: {1e3 * statistics.median(later):.1f} ms "
                      f"(median of 5)\n")
                print("| map | size | planner | requests | round trip p50 ms | planner total p50 ms | "
                      "overhead p50 ms | overhead p90 ms |")
                print("|---|---|---|---|---|---|---|---|")
                for m in a.maps:
                    h, w = shared_free(m).shape
                    bodies = [plan_body(*qs[m][i % len(qs[m])], m, a.planner) for i in range(a.requests)]
                    timed_plans(c, bodies[:3])  # this map's inflation and first touch
                    rtt, total = timed_plans(c, bodies)
                    over = np.subtract(rtt, total)
                    print(f"| {m} | {w}x{h} | {a.planner} | {len(rtt)} | {1e3 * statistics.median(rtt):.1f} | "
                          f"{1e3 * statistics.median(total):.1f} | {1e3 * float(np.median(over)):.1f} | "
                          f"{1e3 * float(np.quantile(over, 0.9)):.1f} |", flush=True)
        finally:
            svc.stop()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
