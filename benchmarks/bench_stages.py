"""Where the learned planner's time goes, stage by stage, beside the exact planners.

On the same problems, in one process, interleaved so that machine-speed drift hits every row
alike: the network view, the input encoding (the hint's two distance fields live here), the
forward pass, the region rule (+ mapping back), the region planner and the whole ``solve``; and
the exact any-angle and A* searches. Prints p50 / p99 in ms and the ratios of the medians. With
``--baseline`` a second set of weights runs interleaved too (how the hint's cost was measured:
``--weights`` the hint model, ``--baseline`` run 3's 2-channel weights).

    python benchmarks/bench_stages.py --n 30                         # dense 480² forests
    python benchmarks/bench_stages.py --large-size 1920 --n 20       # a large-suite size
    python benchmarks/bench_stages.py --baseline out/v5-shipped-backup.pt --n 30
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from cprpn.bench.problem_maps import problem_free, problem_resolution
from cprpn.bench.suites import build_problems, suite_specs
from cprpn.planning.learned import LearnedPlanner, fast_path
from cprpn.planning.problem import Problem
from cprpn.planning.registry import get_planner

STAGES = ("view", "encode", "forward", "rule", "planner", "solve")


def _stages(lp: LearnedPlanner, pr: Problem) -> dict[str, float]:
    pv = lp.predictor
    t0 = time.perf_counter()
    v = pv.view(pr)
    t1 = time.perf_counter()
    x = pv.encode(v)
    t2 = time.perf_counter()
    pv.session.predict_proba(x)
    t3 = time.perf_counter()
    proposal = lp.propose(pr)  # its rule_s: the rule + mapping the region back
    t4 = time.perf_counter()
    lp.region_planner.solve(pr.with_region(proposal.region))
    t5 = time.perf_counter()
    lp.solve(pr)
    t6 = time.perf_counter()
    return dict(zip(STAGES, (t1 - t0, t2 - t1, t3 - t2, proposal.rule_s, t5 - t4, t6 - t5)))


def _exact(planner, pr: Problem) -> float:
    t = time.perf_counter()
    planner.solve(pr)
    return time.perf_counter() - t


def _ms(values: list[float]) -> str:
    v = np.sort(values)
    return f"{1000 * np.median(v):7.2f} / {1000 * v[min(len(v) - 1, int(round(0.99 * (len(v) - 1))))]:7.2f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--weights", help="CP-RPN weights (default: shipped)")
    ap.add_argument("--baseline", help="second weights, run interleaved with the first")
    ap.add_argument("--suite", default="dense", help="a bench suite (dense, sparse, family-NAME)")
    ap.add_argument("--large-size", type=int, help="use the large suite at this map side instead")
    ap.add_argument("--n", type=int, default=30)
    args = ap.parse_args()
    planners = {"shipped": LearnedPlanner(weights=args.weights)}
    if args.baseline:
        planners["baseline"] = LearnedPlanner(weights=args.baseline)
    exact = {"anyangle": get_planner("anyangle"), "astar": get_planner("astar")}
    if args.large_size:
        specs = suite_specs(["large"], 1, large_sizes=[args.large_size], large_n=args.n)
    else:
        specs = suite_specs([args.suite], args.n)
    problems = [(bp, Problem(problem_free(bp), bp.start, bp.goal, resolution=problem_resolution(bp)))
                for bp in build_problems(specs)]
    problems = [(bp, pr) for bp, pr in problems if fast_path(pr) is None]  # the network runs
    times = {k: {s: [] for s in STAGES} for k in planners}
    times.update({k: {"solve": []} for k in exact})
    for i, (_, pr) in enumerate(problems):
        names = list(planners) + list(exact)
        for name in names if i % 2 == 0 else names[::-1]:
            if name in planners:
                if i == 0:
                    _stages(planners[name], pr)  # warm-up (first inference, JIT)
                for s, t in _stages(planners[name], pr).items():
                    times[name][s].append(t)
            else:
                if i == 0:
                    _exact(exact[name], pr)
                times[name]["solve"].append(_exact(exact[name], pr))
    where = f"large {args.large_size}²" if args.large_size else args.suite
    print(f"{where}: {len(problems)} problems where the network runs, p50 / p99 in ms "
          f"(interleaved, one process, {planners['shipped'].predictor.session.threads} inference thread(s))")
    print(f"{'':9s} " + " ".join(f"{s:>17s}" for s in STAGES))
    for name, t in times.items():
        print(f"{name:9s} " + " ".join(f"{_ms(t[s]) if s in t else '':>17s}" for s in STAGES))
    med = {k: np.median(t["solve"]) for k, t in times.items()}
    for name in planners:
        print(f"{name} solve median / anyangle {med[name] / med['anyangle']:.2f}x, / astar "
              f"{med[name] / med['astar']:.2f}x")
    if args.baseline:
        a, b = (np.median([e + f for e, f in zip(times[k]["encode"], times[k]["forward"])]) for k in planners)
        print(f"encode + forward shipped / baseline: {a / b:.2f} ({1000 * (a - b):+.1f} ms)")


if __name__ == "__main__":
    main()
