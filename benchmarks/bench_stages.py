"""The learned planner's time budget, stage by stage, per map side, beside exact search.

For each side (dense forests at the 480² obstacle scale, inflated as the bench does) it poses
far connected start/goal pairs (the dataset's sampler) that the network must see (no straight line), and solves
each with ``cprpn``, ``auto``, ``astar`` and ``anyangle`` in turn (one process, every planner
warmed up first). The cprpn stages are the planner's own ``timings``: the proposal (``inference``:
view, hint and forward; ``threshold``: the region rule and the mask drawn back on the map) and
the region planner (``planner``). With ``--car-sizes`` it adds full-map ``hybrid-astar`` and
``cprpn-hybrid`` for a car (R 0.5 m, 0.5 x 0.3 m) on the kinematic bench's forests. Prints one
table of medians (ms) and the ratios to A*.

    OMP_NUM_THREADS=1 python benchmarks/bench_stages.py [--sizes 480 1920 3840 7680] [--n 5]
        [--car-sizes 480 1920] [--json out/bench-stages.json]
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from cprpn.maps.forest import random_forest  # noqa: E402
from cprpn.planning.compose import fast_path  # noqa: E402
from cprpn.planning.problem import Problem  # noqa: E402
from cprpn.planning.registry import get_planner  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_default import far_pairs  # noqa: E402

POINT = ("cprpn", "auto", "astar", "anyangle")
CAR = ("hybrid-astar", "cprpn-hybrid")
STAGES = ("inference", "threshold", "planner")  # cprpn's own timings


def point_problems(size: int, n: int, seed: int) -> list[Problem]:
    free = random_forest(seed, "dense", size_px=size, keep_scale=size != 480).inflate().free
    rng = np.random.default_rng(seed)
    out = [Problem(free, s, g) for s, g in far_pairs(free, 3 * n, rng, min_share=0.5)]
    return [p for p in out if fast_path(p) is None][:n]


def car_problems(size: int, n: int) -> list[Problem]:
    from cprpn.bench.kinematic import _grid, make_queries
    from cprpn.kinematics.robot import robot_from_options

    robot = robot_from_options("car", 0.5, (0.5, 0.3))
    return [Problem(_grid(q), q.start, q.goal, robot=robot) for q in make_queries(f"large-{size}", n, robot)]


def timed(planner, problem: Problem):
    t = time.perf_counter()
    r = planner.solve(problem)
    return time.perf_counter() - t, r


def run(names: tuple[str, ...], problems: list[Problem]) -> dict:
    """Median ms per planner (and cprpn's stages), success counts."""
    planners = {n: get_planner(n) for n in names}
    for p in planners.values():
        p.solve(problems[0])  # one-time costs before the clock
    total = {n: [] for n in names}
    stages = {s: [] for s in STAGES}
    ok = {n: 0 for n in names}
    for i, pr in enumerate(problems):
        for n in (names if i % 2 == 0 else names[::-1]):
            t, r = timed(planners[n], pr)
            total[n].append(t)
            ok[n] += bool(r.success)
            if n == "cprpn":
                for s in STAGES:
                    stages[s].append(r.timings.get(s, 0.0))
    med = {n: 1e3 * statistics.median(v) for n, v in total.items()}
    if "cprpn" in names:
        med.update({f"cprpn.{s}": 1e3 * statistics.median(v) for s, v in stages.items()})
    return {"median_ms": med, "ok": ok, "n": len(problems)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="*", default=[480, 1920, 3840, 7680])
    ap.add_argument("--car-sizes", type=int, nargs="*", default=[])
    ap.add_argument("--n", type=int, default=5)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    report = {}
    print("| side | n | proposal: inference | threshold | region planner | cprpn total | auto | "
          "astar | anyangle | cprpn / astar | auto / astar |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for size in args.sizes:
        problems = point_problems(size, args.n, args.seed)
        if not problems:
            continue
        res = run(POINT, problems)
        m = res["median_ms"]
        report[f"point-{size}"] = res
        print(f"| {size}² | {res['n']} | {m['cprpn.inference']:.1f} | {m['cprpn.threshold']:.1f} | "
              f"{m['cprpn.planner']:.1f} | {m['cprpn']:.1f} | {m['auto']:.1f} | {m['astar']:.1f} | "
              f"{m['anyangle']:.1f} | {m['cprpn'] / m['astar']:.2f} | {m['auto'] / m['astar']:.2f} |",
              flush=True)
    if args.car_sizes:
        print("\n| side (car) | n | hybrid-astar | cprpn-hybrid | cprpn-hybrid / hybrid-astar | success |")
        print("|---|---|---|---|---|---|")
    for size in args.car_sizes:
        res = run(CAR, car_problems(size, args.n))
        m = res["median_ms"]
        report[f"car-{size}"] = res
        print(f"| {size}² | {res['n']} | {m['hybrid-astar']:.1f} | {m['cprpn-hybrid']:.1f} | "
              f"{m['cprpn-hybrid'] / m['hybrid-astar']:.2f} | "
              f"{res['ok']['hybrid-astar']}/{res['ok']['cprpn-hybrid']} |", flush=True)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
