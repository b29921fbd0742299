"""Where the time of a kinematic plan goes: per-stage medians of ``hybrid-astar`` (full map) and
``cprpn-hybrid`` (corridor) on the kinematic bench's queries (issue 20's target 1).

Stages are the planners' own ``PlanResult.timings`` (heuristic, search per ladder rung, the
network's inference and region rule) plus the C-space view the network is shown, timed apart.
A stage that only some queries reach (a later rung, a second look) is reported with its count.

    python benchmarks/kinematic_stages.py --suite dense --n 20
    python benchmarks/kinematic_stages.py --suite large-1920 --n 10
"""
from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

METHODS = ("hybrid-astar", "cprpn-hybrid")
COUNTS = ("rung", "expanded")  # not times


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--suite", default="dense", help="dense, sparse, ros or large-N (the kinematic bench's)")
    ap.add_argument("--n", type=int, default=20, help="queries")
    ap.add_argument("--time-limit", type=float, default=10.0, help="seconds per plan")
    a = ap.parse_args(argv)
    from cprpn.bench.kinematic import _grid, make_queries
    from cprpn.kinematics.robot import robot_from_options
    from cprpn.planning.hybrid import cspace_view
    from cprpn.planning.problem import Problem
    from cprpn.planning.registry import get_planner
    from cprpn.planning.stop import time_limit

    robot = robot_from_options("car", 0.5, (0.5, 0.3), 0.0)  # the robot
    queries = make_queries(a.suite, a.n, robot)
    planners = {m: get_planner(m) for m in METHODS}
    first = queries[0]
    for p in planners.values():  # compile and load outside the timings
        p.solve(Problem(_grid(first), first.start, first.goal, robot=robot), time_limit(a.time_limit))
    stages: dict[str, dict[str, list[float]]] = {m: {} for m in METHODS}
    for q in queries:
        grid = _grid(q)
        problem = Problem(grid, q.start, q.goal, robot=robot)
        t = time.perf_counter()
        cspace_view(problem)
        stages["cprpn-hybrid"].setdefault("cspace view", []).append(time.perf_counter() - t)
        for m, p in planners.items():
            r = p.solve(problem, time_limit(a.time_limit))
            for k, v in r.timings.items():
                if isinstance(v, (int, float)):
                    stages[m].setdefault(k, []).append(float(v))
            stages[m].setdefault("rung", []).append(-1 if r.rung is None else r.rung)
            stages[m].setdefault("expanded", []).append(r.info.get("expanded") or 0)
    print(f"{a.suite}: {len(queries)} queries, car R 0.5 m, footprint 0.5 x 0.3 m")
    print("| method | stage | median | queries |")
    print("|---|---|---|---|")
    for m, d in stages.items():
        for k, v in d.items():
            med = statistics.median(v)
            shown = f"{med:.0f}" if k in COUNTS else f"{1e3 * med:.1f} ms"
            print(f"| {m} | {k} | {shown} | {len(v)} |")
    ratio = np.median(stages["hybrid-astar"]["total"]) / np.median(stages["cprpn-hybrid"]["total"])
    print(f"ratio of the median totals (full map / corridor): {ratio:.2f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
