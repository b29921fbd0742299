"""``cprpn demo``: plan on a generated forest (or your map) with the shipped CP-RPN model."""
from __future__ import annotations

import argparse
import time
from pathlib import Path

# Where the picture goes unless --out says otherwise: out/ holds generated files (ignored by git,
# like the bench's reports), so a demo run never litters the folder it is started from.
DEMO_OUT = Path("out") / "cprpn_demo.png"
# torch's CPU kernels (oneDNN primitives) take 3-4 calls to settle and numba loads its caches on
# the first call: the demo plans this many times before the timed run it reports.
WARMUP_RUNS = 4
# Sampled start and goal are at least this share of the mapped area's longer side apart (the
# bounding box of the largest free component, not the image: a ROS map is mostly unknown margin).
MIN_PAIR_DISTANCE = 0.25
PAIR_CANDIDATES = 8  # sampled pairs to choose from: the first whose start does not see its goal
RUNGS = {0: "inside the predicted region", 1: "after dilating the region",
         2: "after a local bridge", 3: "by the full-map fallback"}


def register(sub: argparse._SubParsersAction) -> None:
    sub.add_parser("demo", help="plan with the shipped CP-RPN model on a generated forest map (or --map)",
                   fill=add_arguments)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Options of ``cprpn demo`` (added on first use, see cprpn.cli)."""
    from cprpn.maps.forest import MAP_SIZE_PX
    from cprpn.maps.grid import MAX_ROBOT_RADIUS_M, ROBOT_RADIUS_M
    from cprpn.planning.region_rule import THRESHOLD_RANGE_TEXT

    p.description = (
        f"Generate a seeded {MAP_SIZE_PX}x{MAP_SIZE_PX} forest map (or load --map), pick a start and "
        "goal, predict the corridor with the shipped network, plan inside it, compare with the "
        "exact any-angle optimum (the visibility graph; where its budget stops it, Lazy Theta* "
        "named as an upper bound, with the optimum's bracket), and write a PNG of map, "
        "probability, predicted region, path, start and goal "
        f"(default {DEMO_OUT}). Exit status: 0 path, 1 bad input, 3 no path.")
    p.add_argument("--map", help="map file (ROS .yaml, .png/.pgm, .npy, Moving AI .map); default: a forest")
    p.add_argument("--seed", type=int, default=200_000,
                   help="forest and start/goal seed (default: the first dense test seed)")
    p.add_argument("--density", choices=["dense", "sparse"], default="dense")
    p.add_argument("--size", type=int, default=MAP_SIZE_PX,
                   help=f"forest map side in px (default {MAP_SIZE_PX}, the training size)")
    p.add_argument("--backend", default="auto",
                   help="inference backend: auto (default: the fastest measured here) or one of "
                        "cprpn.models.export.BACKENDS (an unknown name is refused with the list); "
                        "onnx needs the [onnx] extra")
    p.add_argument("--start", help="X,Y in pixels, together with --goal (default: both sampled)")
    p.add_argument("--goal", help="X,Y in pixels, together with --start (default: both sampled)")
    p.add_argument("--robot-radius-m", type=float, default=None,
                   help=f"inflation radius in metres, 0..{MAX_ROBOT_RADIUS_M:g} (default {ROBOT_RADIUS_M:g})")
    p.add_argument("--weights", help="checkpoint to use instead of the shipped weights")
    p.add_argument("--threshold", type=float, default=None,
                   help=f"fixed corridor probability cut-off in {THRESHOLD_RANGE_TEXT} (0 keeps all "
                        "free space; default: the rule tuned on validation, stored with the weights)")
    p.add_argument("--threshold-range", type=float, nargs=2, metavar=("LO", "HI"),
                   help="connecting threshold: the highest cut-off in [LO, HI] (0 < LO <= HI < 1) "
                        "that joins start and goal")
    p.add_argument("--out", type=Path, default=DEMO_OUT,
                   help=f"picture to write (default {DEMO_OUT}, folder created)")
    p.set_defaults(func=run)


def pick_pair(free, seed: int):
    """A connected (start, goal) pair of free pixel centres, seeded, at least MIN_PAIR_DISTANCE
    of the mapped area's longer side apart, preferably one whose start does not see its goal
    (that query the network answers; a straight line needs none); None when the map has none."""
    import numpy as np

    from cprpn.data.build import sample_pairs
    from cprpn.search.connectivity import free_components
    from cprpn.search.geometry import line_of_sight

    labels, n = free_components(free)
    if n == 0:
        return None
    sizes = np.bincount(labels.ravel(), minlength=n + 1)
    sizes[0] = 0
    rows, cols = np.nonzero(labels == int(sizes.argmax()))
    side = max(rows.max() - rows.min(), cols.max() - cols.min()) + 1
    pairs = sample_pairs(free, np.random.default_rng(seed), PAIR_CANDIDATES,
                         min_dist_px=MIN_PAIR_DISTANCE * side, labels=labels)
    hidden = [(s, g) for s, g in pairs if not line_of_sight(free, s, g)]
    return (hidden or pairs or [None])[0]


def found_text(result) -> str:
    """How the path was found, and what it says of the region: the ladder's rung and the
    region's size, or that the start sees the goal (no network, no region)."""
    if result.info.get("fast_path"):
        return "as a straight line (start sees goal: no network, no region needed)"
    region = "no region" if result.region_px is None else f"region {result.region_px} px"
    return f"{RUNGS.get(result.rung, f'at rung {result.rung}')}; {region}"


def reference_text(length_px: float, ref) -> str:
    """The demo's reference line for a path of ``length_px`` against ``ref`` (a
    :class:`cprpn.search.visibility.AnyAngleReference`): a ratio to the optimum only when the
    reference is the optimum; against a Theta* upper bound, the ratio to that bound and the range
    the ratio to the optimum lies in (bounded by the proved lower bound)."""
    if ref.exact:
        return f"{ref.label}: {ref.length:.3f} px -> ratio {length_px / ref.length:.3f}"
    top = f"{length_px / ref.lower_bound:.3f}" if ref.lower_bound > 0 else "inf"
    return (f"{ref.label}: path / upper bound {length_px / ref.length:.3f}; ratio to the optimum "
            f"in [{length_px / ref.length:.3f}, {top}]")


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from cprpn.cli import EXIT_NO_PATH, check_backend, output_file
    from cprpn.cli.plan_cmd import network_options, parse_xy
    from cprpn.errors import ConfigError, CprpnError
    from cprpn.maps.forest import random_forest
    from cprpn.maps.grid import check_robot_radius
    from cprpn.maps.io import load_map
    from cprpn.planning.problem import Problem
    from cprpn.planning.registry import get_planner
    from cprpn.planning.validate import validate_path
    from cprpn.search.visibility import anyangle_reference
    from cprpn.viz import render

    if (args.start is None) != (args.goal is None):
        given, missing = ("--start", "--goal") if args.start is not None else ("--goal", "--start")
        raise ConfigError(f"{given} needs {missing} too: give both, or neither to sample a pair")
    radius = None if args.robot_radius_m is None else \
        check_robot_radius(args.robot_radius_m, "--robot-radius-m")
    net = network_options(args, "cprpn")
    check_backend(args.backend)
    output_file(args.out, "--out")
    grid = load_map(args.map) if args.map else random_forest(args.seed, args.density, size_px=args.size)
    free = grid.inflate(radius).free
    if args.start and args.goal:
        start, goal = parse_xy(args.start, "start"), parse_xy(args.goal, "goal")
    else:
        pair = pick_pair(free, args.seed)
        if pair is None:
            raise CprpnError("could not find a connected start/goal pair on this map; pass --start/--goal")
        start, goal = pair
    problem = Problem(free, start, goal)  # InvalidPointError names a bad --start/--goal

    t0 = time.perf_counter()
    planner = get_planner("cprpn", backend=args.backend, **net)
    load_s = time.perf_counter() - t0
    for _ in range(WARMUP_RUNS):
        planner.solve(problem)
    result = planner.solve(problem)
    shown = result.proposal
    ref = anyangle_reference(free, problem.start, problem.goal)

    src = args.map or f"forest seed {args.seed} ({args.density})"
    print(f"map: {src}, {free.shape[1]}x{free.shape[0]} px; start {problem.start}, goal {problem.goal}")
    used = result.info.get("threshold")  # the cut-off this plan used (none on the fast path)
    cut = f" -> cut-off {used:.3f}" if used is not None else ""
    print(f"model: {planner.predictor.weights} (loaded in {load_s:.2f} s), {planner.rule.describe()}"
          f"{cut}, backend {planner.predictor.session.backend}")
    if not result.success:
        print(f"no path: {result.status}")
        return EXIT_NO_PATH
    report = validate_path(free, result.path, problem.start, problem.goal)
    t = result.timings
    stages = ", ".join(f"{k} {1000 * v:.1f} ms" for k, v in t.items() if k != "total")
    print(f"planned in {1000 * t['total']:.1f} ms" + (f" ({stages})" if stages else ""))
    print(f"path: {result.length_px:.1f} px ({result.length_px * grid.resolution:.2f} m), found "
          f"{found_text(result)}; validator: {'ok' if report.ok else report.reason}")
    if ref.result.found and ref.length > 0:
        print(reference_text(result.length_px, ref))
    region = shown.region if shown is not None else None
    prob = shown.prob_on_map() if shown is not None else None
    what = f"region {result.region_px} px" if region is not None else "start sees goal"
    render(args.out, free, prob=prob, region=region, path=result.path, start=problem.start,
           goal=problem.goal, resolution=grid.resolution, crop=args.map is not None,
           title=f"CP-RPN: {result.length_px:.0f} px, {1000 * t['total']:.0f} ms, {what}")
    print(f"wrote {args.out}")
    return 0
