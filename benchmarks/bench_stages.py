"""The learned planner's time budget, stage by stage, per map side, beside exact search.

For each side (dense forests at the 480² obstacle scale, inflated as the bench does) it poses
far connected start/goal pairs (the dataset's sampler) that the network must see (no straight line), and solves
each with ``cprpn``, ``auto``, ``astar`` and ``anyangle`` in turn (one process, every planner
warmed up first). The cprpn stages are the planner's own ``timings``: the proposal (``inference``:
view, hint and forward; ``threshold``: the region rule and the mask drawn back on the map) and
the region planner (``planner``); the proposal's inference is split into the view, the hint's
distance fields and the forward. ``--weights lite nano`` runs ``cprpn`` and ``auto`` once per
shipped network (or checkpoint path), side by side in the same run. With ``--car-sizes`` it adds full-map ``hybrid-astar`` and
``cprpn-hybrid`` for a car (R 0.5 m, 0.5 x 0.3 m) on the kinematic bench's forests. Prints one
table of medians (ms) and the ratios to A*.

    OMP_NUM_THREADS=1 python benchmarks/bench_stages.py [--sizes 480 1920 3840 7680] [--n 5]
        [--weights lite nano] [--backend auto|fastest] [--car-sizes 480 1920] [--json out/bench-stages.json]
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

EXACT = ("astar", "anyangle")
STAGES = ("view", "hint", "forward", "inference", "threshold", "planner")  # cprpn's own timings
LEARNED = ("cprpn", "cprpn-hybrid")  # whose stages are kept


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


def labelled(name: str, weights: str | None, backend: str) -> tuple[str, object]:
    """(column label, planner): a learned planner per weights, "cprpn:nano"."""
    if weights is None:
        return name, get_planner(name, backend=backend)
    return f"{name}:{weights}", get_planner(name, weights=weights, backend=backend)


def run(planners: dict[str, object], problems: list[Problem]) -> dict:
    """Median ms per planner (and the learned planners' stages), success counts."""
    names = tuple(planners)
    for p in planners.values():
        p.solve(problems[0])  # one-time costs before the clock
    total = {n: [] for n in names}
    learned = [n for n in names if n.split(":")[0] in LEARNED]
    stages = {f"{n}.{s}": [] for n in learned for s in STAGES}
    ok = {n: 0 for n in names}
    for i, pr in enumerate(problems):
        for n in (names if i % 2 == 0 else names[::-1]):
            t, r = timed(planners[n], pr)
            total[n].append(t)
            ok[n] += bool(r.success)
            if n in learned:
                for s in STAGES:
                    stages[f"{n}.{s}"].append(r.timings.get(s, 0.0))
    med = {n: 1e3 * statistics.median(v) for n, v in total.items()}
    med.update({k: 1e3 * statistics.median(v) for k, v in stages.items()})
    return {"median_ms": med, "ok": ok, "n": len(problems)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="*", default=[480, 1920, 3840, 7680])
    ap.add_argument("--car-sizes", type=int, nargs="*", default=[])
    ap.add_argument("--n", type=int, default=5)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--weights", nargs="*", default=[None], metavar="NAME|CKPT",
                    help="networks to compare (shipped names or checkpoint paths; default: the "
                         "default network)")
    ap.add_argument("--backend", default="auto",
                    help="the learned planners' inference backend (e.g. fastest: per view shape "
                         "the faster of channels_last and ONNX Runtime, measured at warm-up)")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    report = {}
    print("| side | weights | view | hint | forward | proposal: inference | threshold | "
          "region planner | cprpn total | auto | astar | anyangle | cprpn / astar | auto / astar |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for size in args.sizes:
        problems = point_problems(size, args.n, args.seed)
        if not problems:
            continue
        planners = dict(labelled(n, w, args.backend) for w in args.weights for n in ("cprpn", "auto"))
        planners.update((n, get_planner(n)) for n in EXACT)
        res = run(planners, problems)
        m = res["median_ms"]
        report[f"point-{size}"] = res
        for w in args.weights:
            c, a = (n if w is None else f"{n}:{w}" for n in ("cprpn", "auto"))
            st = " | ".join(f"{m[f'{c}.{s}']:.1f}" for s in STAGES)
            print(f"| {size}² ({res['n']}) | {w or 'default'} | {st} | {m[c]:.1f} | {m[a]:.1f} | "
                  f"{m['astar']:.1f} | {m['anyangle']:.1f} | {m[c] / m['astar']:.2f} | "
                  f"{m[a] / m['astar']:.2f} |", flush=True)
    if args.car_sizes:
        print("\n| side (car) | weights | hybrid-astar | cprpn-hybrid | proposal (view + hint + "
              "forward) | cprpn-hybrid / hybrid-astar | success |")
        print("|---|---|---|---|---|---|---|")
    for size in args.car_sizes:
        planners = dict(labelled("cprpn-hybrid", w, args.backend) for w in args.weights)
        planners["hybrid-astar"] = get_planner("hybrid-astar")
        res = run(planners, car_problems(size, args.n))
        m = res["median_ms"]
        report[f"car-{size}"] = res
        for w in args.weights:
            c = "cprpn-hybrid" if w is None else f"cprpn-hybrid:{w}"
            print(f"| {size}² ({res['n']}) | {w or 'default'} | {m['hybrid-astar']:.1f} | {m[c]:.1f} | "
                  f"{m[f'{c}.inference']:.1f} | {m[c] / m['hybrid-astar']:.2f} | "
                  f"{res['ok']['hybrid-astar']}/{res['ok'][c]} |", flush=True)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
