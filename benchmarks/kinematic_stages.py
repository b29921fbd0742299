"""Where the time of a kinematic plan goes: per-stage medians of ``hybrid-astar`` (full map) and
``cprpn-hybrid`` (corridor), or of named variants of them, on the kinematic bench's queries
(issue 20's target 1), with success, rung 0 and the median length against the first variant.

Stages are the planners' own ``PlanResult.timings`` (heuristic, search per ladder rung, the
network's inference and region rule) plus the C-space view the network is shown, timed apart.
A stage that only some queries reach (a later rung, a second look) is reported with its count.
A variant is ``NAME=METHOD[:KEY=VALUE,...]``, the keys the planner's constructor arguments
(e.g. ``heuristic_weight``, ``corridor_grow``, ``max_input_side``); the first is the reference.

    python benchmarks/kinematic_stages.py --suite dense --n 20
    python benchmarks/kinematic_stages.py --suite large-1920 --n 10
    python benchmarks/kinematic_stages.py --suite dense --n 50 --variant full=hybrid-astar \\
        --variant corridor=cprpn-hybrid --variant greedy=cprpn-hybrid:heuristic_weight=1.5
"""
from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

DEFAULT_VARIANTS = ("hybrid-astar=hybrid-astar", "cprpn-hybrid=cprpn-hybrid")
COUNTS = ("rung", "expanded")  # not times


def parse_variant(spec: str) -> tuple[str, str, dict]:
    """``NAME=METHOD[:KEY=VALUE,...]`` -> (name, method, keyword arguments); values are read
    as int, then float, else kept as text."""
    name, _, rest = spec.partition("=")
    method, _, opts = rest.partition(":")
    if not name or not method:
        raise SystemExit(f"--variant {spec!r}: expected NAME=METHOD[:KEY=VALUE,...]")
    kwargs: dict = {}
    for item in filter(None, opts.split(",")):
        key, eq, value = item.partition("=")
        if not eq:
            raise SystemExit(f"--variant {spec!r}: {item!r} is not KEY=VALUE")
        for cast in (int, float, str):
            try:
                kwargs[key] = cast(value)
                break
            except ValueError:
                continue
    return name, method, kwargs


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--suite", default="dense", help="dense, sparse, ros or large-N (the kinematic bench's)")
    ap.add_argument("--n", type=int, default=20, help="queries")
    ap.add_argument("--time-limit", type=float, default=10.0, help="seconds per plan")
    ap.add_argument("--variant", action="append", default=None,
                    help="NAME=METHOD[:KEY=VALUE,...] (repeat; the first is the reference; default: "
                         "hybrid-astar and cprpn-hybrid)")
    a = ap.parse_args(argv)
    from cprpn.bench.kinematic import _grid, make_queries
    from cprpn.kinematics.robot import robot_from_options
    from cprpn.planning.problem import Problem
    from cprpn.planning.registry import get_planner
    from cprpn.planning.stop import time_limit

    robot = robot_from_options("car", 0.5, (0.5, 0.3), 0.0)  # the robot
    queries = make_queries(a.suite, a.n, robot)
    variants = [parse_variant(s) for s in (a.variant or DEFAULT_VARIANTS)]
    planners = {name: get_planner(method, **kw) for name, method, kw in variants}
    first = queries[0]
    for p in planners.values():  # compile and load outside the timings
        p.solve(Problem(_grid(first), first.start, first.goal, robot=robot), time_limit(a.time_limit))
    stages: dict[str, dict[str, list[float]]] = {name: {} for name in planners}
    lengths: dict[str, list[float]] = {name: [] for name in planners}
    for q in queries:
        problem = Problem(_grid(q), q.start, q.goal, robot=robot)
        for name, p in planners.items():
            proposer = getattr(p, "proposer", None)  # a propose-then-plan composition: time its view
            if proposer is not None:
                t = time.perf_counter()
                p.planner.proposal_view(problem, proposer.view_factor(problem))
                stages[name].setdefault("cspace view", []).append(time.perf_counter() - t)
            r = p.solve(problem, time_limit(a.time_limit))
            for k, v in r.timings.items():
                if isinstance(v, (int, float)):
                    stages[name].setdefault(k, []).append(float(v))
            stages[name].setdefault("rung", []).append(-1 if r.rung is None else r.rung)
            stages[name].setdefault("expanded", []).append(r.info.get("expanded") or 0)
            lengths[name].append(r.length_px if r.success else np.nan)
    print(f"{a.suite}: {len(queries)} queries, car R 0.5 m, footprint 0.5 x 0.3 m")
    print("| variant | stage | median | queries |")
    print("|---|---|---|---|")
    for m, d in stages.items():
        for k, v in d.items():
            med = statistics.median(v)
            shown = f"{med:.0f}" if k in COUNTS else f"{1e3 * med:.1f} ms"
            print(f"| {m} | {k} | {shown} | {len(v)} |")
    ref = variants[0][0]
    ref_len, ref_t = np.array(lengths[ref]), np.array(stages[ref]["total"])
    print(f"\nagainst {ref} on the queries it solves ({int(np.isfinite(ref_len).sum())}):")
    print("| variant | solved | rung 0 | total median ms | ratio of medians | median per-query ratio | "
          "median length ratio |")
    print("|---|---|---|---|---|---|---|")
    for name in planners:
        ln, t = np.array(lengths[name]), np.array(stages[name]["total"])
        both = np.isfinite(ln) & np.isfinite(ref_len)
        rung0 = sum(1 for r in stages[name]["rung"] if r == 0)
        lr = np.median(ln[both] / ref_len[both]) if both.any() else np.nan
        print(f"| {name} | {int(np.isfinite(ln).sum())}/{len(ln)} | {rung0} | {1e3 * np.median(t):.1f} | "
              f"{np.median(ref_t) / np.median(t):.2f}x | {np.median(ref_t[both] / t[both]):.2f}x | {lr:.3f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
