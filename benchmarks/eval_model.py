"""Evaluate a CP-RPN checkpoint on held-out test problems, sweeping the region threshold.

Prints, per suite and threshold: connectivity accuracy (the thresholded region ∩ free already
connects start and goal, the paper's primary metric), in-region success (rung 0), planner success
without the full-map rung (rungs 0-2: region + local repairs), overall success, mean / median
region px, corridor IoU-free recall proxy (share of the any-angle path's pixels inside the region),
path length ratio to the any-angle reference, and median inference / planner / end-to-end times.
One inference per problem; every threshold re-uses it. Every returned path is validated.
``--ranges LO:HI`` adds connecting-threshold rules (per problem, the highest cut-off in [LO, HI]
that joins start and goal; see cprpn.planning.learned); ``--thresholds`` are fixed cut-offs.

    python benchmarks/eval_model.py --weights src/cprpn/weights/cprpn_cpu.pt --n 100 \
        --suites dense sparse --thresholds 0.5 0.4 --ranges 0.3:0.9 --json out/eval.json
"""
from __future__ import annotations

import argparse
import json
import time
from dataclasses import dataclass

import numpy as np
import torch

from cprpn.bench.suites import build_problems, problem_free, problem_resolution, suite_specs
from cprpn.data.rescale import upsample_mask
from cprpn.maps.forest import RESOLUTION_M
from cprpn.metrics_seg import connectivity_ok
from cprpn.planning.learned import LearnedPlanner
from cprpn.planning.problem import Problem
from cprpn.planning.region_rule import ConnectingThreshold, FixedThreshold, apply_rule
from cprpn.planning.validate import validate_path
from cprpn.search.geometry import path_cells


@dataclass
class _ValProblem:
    suite: str
    free: np.ndarray
    start: tuple
    goal: tuple
    ref_path: list
    ref_length: float


def val_problems(root: str, n: int) -> list[_ValProblem]:
    """The first n samples of a dataset folder as problems (map, start, goal, any-angle path)."""
    from cprpn.data.store import CorridorDataset
    ds = CorridorDataset(root)
    out = []
    for i in range(min(n, len(ds))):
        s = ds.get_sample(i, augmented=False)
        out.append(_ValProblem("val", s.free, tuple(map(float, s.start)), tuple(map(float, s.goal)),
                               np.asarray(s.path).tolist(), float(s.length_anyangle)))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--weights", default=None, help="checkpoint (default: shipped weights)")
    ap.add_argument("--n", type=int, default=100, help="problems per suite (one pair per env)")
    ap.add_argument("--suites", nargs="+", default=["dense", "sparse"])
    ap.add_argument("--val-data", help="instead of the test suites, evaluate on the first --n samples of "
                                       "this dataset folder (validation seeds: use it to choose the threshold)")
    ap.add_argument("--thresholds", nargs="*", type=float, default=[0.5, 0.4, 0.3, 0.2])
    ap.add_argument("--ranges", nargs="*", default=[], metavar="LO:HI",
                    help="connecting-threshold rules to evaluate too")
    ap.add_argument("--backend", default="auto")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--json", help="write all numbers here")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    rules = [(f"{t:g}", FixedThreshold(t)) for t in args.thresholds]  # (label, region rule)
    for r in args.ranges:
        lo, hi = (float(v) for v in r.split(":"))
        rules.append((f"{lo:g}-{hi:g}", ConnectingThreshold(lo, hi)))
    if not rules:
        ap.error("give at least one --thresholds value or --ranges rule")

    planner = LearnedPlanner(weights=args.weights, backend=args.backend)
    if args.val_data:
        problems = val_problems(args.val_data, args.n)
        args.suites = ["val"]
    else:
        problems = build_problems(suite_specs(args.suites, args.n))
    out: dict = {"weights": str(planner.predictor.weights), "backend": planner.predictor.session.backend,
                 "n": args.n, "suites": {}}
    warm = problems[0]
    for _ in range(3):  # warm-up: allocator, ONNX session, numba caches
        planner.plan(warm.free if hasattr(warm, "free") else problem_free(warm), warm.start, warm.goal)
    for suite in args.suites:
        rows = {label: [] for label, _ in rules}
        for pb in [p for p in problems if p.suite == suite]:
            free = pb.free if hasattr(pb, "free") else problem_free(pb)
            res_m = RESOLUTION_M if isinstance(pb, _ValProblem) else problem_resolution(pb)
            query = Problem(free, pb.start, pb.goal, resolution=res_m)
            t0 = time.perf_counter()
            prob, view = planner.predictor.predict(query)  # on the network's view of the map
            t_inf = time.perf_counter() - t0
            cells = path_cells(np.asarray(pb.ref_path)) if pb.ref_path is not None else None
            for label, rule in rules:
                t1 = time.perf_counter()
                low, used = apply_rule(rule, view.free, prob, view.start, view.goal, view.strict)
                region = upsample_mask(low, free.shape)  # as LearnedPlanner.propose does
                res = planner.planner.solve(query.with_region(region))  # the region planner
                t_plan = time.perf_counter() - t1
                ok = res.success and validate_path(free, res.path, pb.start, pb.goal).ok
                recall = float(region[cells[:, 0], cells[:, 1]].mean()) if cells is not None else float("nan")
                rows[label].append({
                    "conn": connectivity_ok(region, free, pb.start, pb.goal), "threshold": used,
                    "rung": res.rung if res.success else None, "valid": ok,
                    "region_px": int((region & free).sum()), "recall": recall,
                    "ratio": res.length_px / pb.ref_length if ok and pb.ref_length else float("nan"),
                    "inference_s": t_inf, "planner_s": t_plan, "e2e_s": t_inf + t_plan})
        out["suites"][suite] = {}
        print(f"\n{suite}: {len(rows[rules[0][0]])} problems, backend {planner.predictor.session.backend}")
        print("rule      thr(med) conn%  rung0%  no-full-map%  overall%  region(mean/med)  path-recall  ratio(med)  "
              "inf/plan/e2e med (ms)")
        for label, rule in rules:
            r = rows[label]
            a = lambda k: np.array([x[k] for x in r], dtype=float)  # noqa: E731
            rung = [x["rung"] for x in r]
            s = {
                "connectivity_pct": 100 * a("conn").mean(),
                "in_region_pct": 100 * np.mean([g == 0 for g in rung]),
                "no_full_map_pct": 100 * np.mean([g is not None and g <= 2 for g in rung]),
                "overall_pct": 100 * a("valid").mean(),
                "region_mean_px": a("region_px").mean(), "region_median_px": float(np.median(a("region_px"))),
                "path_recall": float(np.nanmean(a("recall"))),
                "ratio_median": float(np.nanmedian(a("ratio"))), "ratio_mean": float(np.nanmean(a("ratio"))),
                "inference_median_ms": 1e3 * float(np.median(a("inference_s"))),
                "planner_median_ms": 1e3 * float(np.median(a("planner_s"))),
                "e2e_median_ms": 1e3 * float(np.median(a("e2e_s"))),
                "rungs": {str(k): int(sum(g == k for g in rung)) for k in (0, 1, 2, 3, None)},
                "threshold_median": float(np.median(a("threshold"))),
                "rule": rule.to_dict(),  # what ship_weights.py stores in the checkpoint
            }
            out["suites"][suite][label] = s
            print(f"{label:<9} {s['threshold_median']:8.3f} {s['connectivity_pct']:5.1f}  "
                  f"{s['in_region_pct']:6.1f}  {s['no_full_map_pct']:12.1f}  "
                  f"{s['overall_pct']:8.1f}  {s['region_mean_px']:7.0f}/{s['region_median_px']:<7.0f}  "
                  f"{s['path_recall']:11.3f}  {s['ratio_median']:10.4f}  "
                  f"{s['inference_median_ms']:.0f}/{s['planner_median_ms']:.1f}/{s['e2e_median_ms']:.0f}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()
