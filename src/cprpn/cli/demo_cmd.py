"""``cprpn demo``: plan on a generated forest (or your map) with the shipped CP-RPN model."""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

# Where the picture goes unless --out says otherwise: out/ holds generated files (ignored by git,
# like the bench's reports), so a demo run never litters the folder it is started from.
DEMO_OUT = Path("out") / "cprpn_demo.png"
# torch's CPU kernels (oneDNN primitives) take 3-4 calls to settle and numba loads its caches on
# the first call: the demo plans this many times before the timed run it reports.
WARMUP_RUNS = 4


def register(sub: argparse._SubParsersAction) -> None:
    from cprpn.maps.forest import MAP_SIZE_PX
    from cprpn.maps.grid import ROBOT_RADIUS_M

    p = sub.add_parser(
        "demo", help="plan with the shipped CP-RPN model on a generated forest map (or --map)",
        description="Generate a seeded 480x480 forest map (or load --map), pick a start and goal, "
                    "predict the corridor with the shipped network, plan inside it, compare with the "
                    "exact any-angle optimum (the visibility graph; Lazy Theta*, named so, on maps "
                    "too large for it), and write a PNG of map, probability, predicted region, path, "
                    f"start and goal (default {DEMO_OUT}).")
    p.add_argument("--map", help="map file (ROS .yaml, .png/.pgm, .npy, Moving AI .map); default: a forest")
    p.add_argument("--seed", type=int, default=200_000, help="forest seed (default: first dense test seed)")
    p.add_argument("--density", choices=["dense", "sparse"], default="dense")
    p.add_argument("--size", type=int, default=MAP_SIZE_PX,
                   help=f"forest map side in px (default {MAP_SIZE_PX}, the training size)")
    p.add_argument("--backend", default="auto", help="inference backend (auto, eager, inference_mode, onnx, ...)")
    p.add_argument("--start", help="X,Y in pixels, together with --goal (default: both sampled)")
    p.add_argument("--goal", help="X,Y in pixels, together with --start (default: both sampled)")
    p.add_argument("--robot-radius-m", type=float, default=None,
                   help=f"inflation radius in metres (default {ROBOT_RADIUS_M:g})")
    p.add_argument("--weights", help="checkpoint to use instead of the shipped weights")
    p.add_argument("--threshold", type=float, default=None,
                   help="fixed corridor probability threshold (default: the rule tuned on validation, stored with the weights)")
    p.add_argument("--threshold-range", type=float, nargs=2, metavar=("LO", "HI"),
                   help="connecting threshold: the highest cut-off in [LO, HI] that joins start and goal")
    p.add_argument("--out", type=Path, default=DEMO_OUT,
                   help=f"picture to write (default {DEMO_OUT}, folder created)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from cprpn.cli import EXIT_NO_PATH, output_file
    from cprpn.cli.plan_cmd import parse_xy
    from cprpn.data.build import sample_pairs
    from cprpn.errors import ConfigError
    from cprpn.maps.forest import random_forest
    from cprpn.maps.io import load_map
    from cprpn.planning.learned import LearnedPlanner
    from cprpn.planning.metrics import reference_length
    from cprpn.planning.problem import Problem
    from cprpn.planning.validate import validate_path
    from cprpn.viz import render

    if (args.start is None) != (args.goal is None):
        given, missing = ("--start", "--goal") if args.start is not None else ("--goal", "--start")
        raise ConfigError(f"{given} needs {missing} too: give both, or neither to sample a pair")
    if args.robot_radius_m is not None and not (np.isfinite(args.robot_radius_m)
                                                and args.robot_radius_m >= 0):
        raise ConfigError(f"--robot-radius-m must be >= 0, got {args.robot_radius_m}")
    output_file(args.out, "--out")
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
    problem = Problem(free, start, goal)
    for _ in range(WARMUP_RUNS):
        planner.solve(problem)
    proposal = planner.propose(problem)  # untimed, for the picture (the plan proposes its own)
    result = planner.solve(problem)
    prob = proposal.prob_on_map()
    ref = reference_length(free, start, goal)

    src = args.map or f"forest seed {args.seed} ({args.density})"
    print(f"map: {src}, {free.shape[1]}x{free.shape[0]} px; start {start}, goal {goal}")
    region = proposal.region
    used = result.info.get("threshold", proposal.cutoff)  # the cut-off this plan used
    print(f"model: {planner.predictor.weights} (loaded in {load_s:.2f} s), {planner.rule.describe()} "
          f"-> cut-off {used:.3f}, backend {planner.predictor.session.backend}")
    if not result.success:
        print(f"no path: {result.status}")
        return EXIT_NO_PATH
    report = validate_path(free, result.path, start, goal)
    t = result.timings
    stages = ", ".join(f"{k} {1000 * v:.1f} ms" for k, v in t.items() if k != "total")
    print(f"planned in {1000 * t['total']:.1f} ms ({stages})")
    rung = {0: "inside the predicted region", 1: "after dilating the region",
            2: "after a local bridge", 3: "by the full-map fallback"}.get(result.rung, str(result.rung))
    print(f"path: {result.length_px:.1f} px ({result.length_px * grid.resolution:.2f} m), found {rung}; "
          f"region {result.region_px} px; validator: {'ok' if report.ok else report.reason}")
    if ref.found and ref.length_px > 0:
        print(f"{ref.label}: {ref.length_px:.3f} px -> ratio {result.length_px / ref.length_px:.3f}")
    render(args.out, free, prob=prob, region=region, path=result.path, start=start, goal=goal,
           resolution=grid.resolution,
           title=f"CP-RPN: {result.length_px:.0f} px, {1000 * t['total']:.0f} ms, region {result.region_px} px")
    print(f"wrote {args.out}")
    return 0
