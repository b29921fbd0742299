"""What the corridor hint costs per query: the shipped (hint) weights against run 3's 2-channel
weights, interleaved on the same problems in one process so machine-speed drift hits both alike.

Prints medians of the network view, the input encoding (the hint's two distance fields live
here), the forward pass and the whole proposal (rule included), and the ratio.

    python benchmarks/bench_hint_cost.py --baseline out/v3-shipped-backup.pt --n 30
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from cprpn.bench.problem_maps import problem_free, problem_resolution
from cprpn.bench.suites import build_problems, suite_specs
from cprpn.planning.learned import LearnedPlanner
from cprpn.planning.problem import Problem


def _stages(lp: LearnedPlanner, pr: Problem) -> dict[str, float]:
    pv = lp.predictor
    t0 = time.perf_counter()
    v = pv.view(pr)
    t1 = time.perf_counter()
    x = pv.encode(v)
    t2 = time.perf_counter()
    pv.session.predict_proba(x)
    t3 = time.perf_counter()
    lp.propose(pr)
    t4 = time.perf_counter()
    return {"view": t1 - t0, "encode": t2 - t1, "forward": t3 - t2, "propose": t4 - t3}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--weights", help="hint weights (default: shipped)")
    ap.add_argument("--baseline", required=True, help="2-channel weights to compare with")
    ap.add_argument("--suite", default="dense")
    ap.add_argument("--n", type=int, default=30)
    args = ap.parse_args()
    planners = {"shipped": LearnedPlanner(weights=args.weights), "baseline": LearnedPlanner(weights=args.baseline)}
    problems = build_problems(suite_specs([args.suite], args.n))
    times = {k: {s: [] for s in ("view", "encode", "forward", "propose")} for k in planners}
    for i, bp in enumerate(problems):
        pr = Problem(problem_free(bp), bp.start, bp.goal, resolution=problem_resolution(bp))
        order = list(planners) if i % 2 == 0 else list(planners)[::-1]
        for name in order:
            _stages(planners[name], pr)  # warm this shape
            for s, t in _stages(planners[name], pr).items():
                times[name][s].append(t)
    print(f"{args.suite}, {len(problems)} problems, medians in ms (interleaved, 1 inference thread)")
    print("weights    view  encode  forward  propose")
    for name, t in times.items():
        print(f"{name:9s} " + "  ".join(f"{1000 * np.median(t[s]):6.1f}" for s in ("view", "encode", "forward", "propose")))
    a, b = np.median(times["shipped"]["propose"]), np.median(times["baseline"]["propose"])
    print(f"proposal ratio shipped / baseline: {a / b:.2f} (+{1000 * (a - b):.1f} ms)")


if __name__ == "__main__":
    main()
