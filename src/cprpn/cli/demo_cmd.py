"""``cprpn demo``: plan on a generated forest (or your map) with the shipped CP-RPN model."""
from __future__ import annotations

import argparse
import time

import numpy as np


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "demo", help="plan with the shipped CP-RPN model on a generated forest map (or --map)",
        description="Generate a seeded 480x480 forest map (or load --map), pick a start and goal, "
                    "predict the corridor with the shipped network, plan inside it, compare with the "
                    "exact any-angle planner, and write a PNG of map, predicted region, path, start, goal.")
    p.add_argument("--map", help="map file (ROS .yaml, .png/.pgm, .npy, Moving AI .map); default: a forest")
    p.add_argument("--seed", type=int, default=200_000, help="forest seed (default: first dense test seed)")
    p.add_argument("--density", choices=["dense", "sparse"], default="dense")
    p.add_argument("--size", type=int, default=480, help="forest map side in px (default 480, the training size)")
    p.add_argument("--backend", default="auto", help="inference backend (auto, eager, inference_mode, onnx, ...)")
    p.add_argument("--start", help="X,Y in pixels (default: sampled)")
    p.add_argument("--goal", help="X,Y in pixels (default: sampled)")
    p.add_argument("--robot-radius-m", type=float, default=0.1, help="inflation radius in metres (default 0.1)")
    p.add_argument("--weights", help="checkpoint to use instead of the shipped weights")
    p.add_argument("--threshold", type=float, default=None,
                   help="fixed corridor probability threshold (default: the rule tuned on validation, stored with the weights)")
    p.add_argument("--threshold-range", type=float, nargs=2, metavar=("LO", "HI"),
                   help="connecting threshold: the highest cut-off in [LO, HI] that joins start and goal")
    p.add_argument("--out", default="cprpn_demo.png", help="PNG to write (default cprpn_demo.png)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from cprpn.cli.plan_cmd import parse_xy
    from cprpn.data.build import sample_pairs
    from cprpn.maps.forest import random_forest
    from cprpn.maps.io import load_map
    from cprpn.planning.learned import LearnedPlanner
    from cprpn.planning.validate import validate_path
    from cprpn.search.anyangle import theta_star
    from cprpn.viz import render

    grid = load_map(args.map) if args.map else random_forest(args.seed, args.density, size_px=args.size)
    free = grid.inflate(args.robot_radius_m).free
    if args.start and args.goal:
        from cprpn.planning.exact import check_query
        start, goal = check_query(free, parse_xy(args.start, "start"), parse_xy(args.goal, "goal"))
    else:
        rng = np.random.default_rng(args.seed)
        pairs = sample_pairs(free, rng, 1, min_dist_px=0.25 * max(free.shape))
        if not pairs:
            from cprpn.errors import CprpnError
            raise CprpnError("could not find a connected start/goal pair on this map; pass --start/--goal")
        start, goal = pairs[0]

    t0 = time.perf_counter()
    planner = LearnedPlanner(weights=args.weights, threshold=args.threshold,
                             threshold_range=args.threshold_range, backend=args.backend)
    load_s = time.perf_counter() - t0
    # warm-up: torch's CPU kernels (oneDNN primitives) take 3-4 calls to settle, numba loads caches
    for _ in range(4):
        planner.plan(free, start, goal)
    prob = planner.propose(free, start, goal)
    result = planner.plan(free, start, goal)
    ref = theta_star(free, start, goal)

    src = args.map or f"forest seed {args.seed} ({args.density})"
    print(f"map: {src}, {free.shape[1]}x{free.shape[0]} px; start {start}, goal {goal}")
    used = result.info["threshold"]  # the cut-off this plan used
    region = prob >= used
    rule = (f"connecting threshold {used:.3f} (range {planner.threshold_range[0]:g}-"
            f"{planner.threshold_range[1]:g})" if planner.threshold_range else f"threshold {used:g}")
    print(f"model: {planner.weights} (loaded in {load_s:.2f} s), {rule}, "
          f"backend {planner.session.backend}")
    if not result.success:
        print(f"no path: {result.status}")
        return 1
    report = validate_path(free, result.path, start, goal)
    t = result.timings
    stages = ", ".join(f"{k} {1000 * v:.1f} ms" for k, v in t.items() if k != "total")
    print(f"planned in {1000 * t['total']:.1f} ms ({stages})")
    rung = {0: "inside the predicted region", 1: "after dilating the region",
            2: "after a local bridge", 3: "by the full-map fallback"}.get(result.rung, str(result.rung))
    print(f"path: {result.length_px:.1f} px ({result.length_px * grid.resolution:.2f} m), found {rung}; "
          f"region {result.region_px} px; validator: {'ok' if report.ok else report.reason}")
    if ref.found:
        print(f"any-angle optimum: {ref.length:.1f} px -> ratio {result.length_px / ref.length:.3f}")
    render(args.out, free, prob=prob, region=region, path=result.path, start=start, goal=goal,
           title=f"CP-RPN: {result.length_px:.0f} px, {1000 * t['total']:.0f} ms, region {result.region_px} px")
    print(f"wrote {args.out}")
    return 0
