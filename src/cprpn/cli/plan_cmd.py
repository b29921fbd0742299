"""``cprpn plan``: plan one path on a map file and write it as JSON (and a picture)."""
from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from cprpn.errors import ConfigError

SAMPLING_MODULE = "cprpn.planning.sampling"  # registry module of the OMPL planners


def register(sub: argparse._SubParsersAction) -> None:
    from cprpn.maps.grid import ROBOT_RADIUS_M
    from cprpn.planning.registry import planner_names
    from cprpn.planning.stop import DEFAULT_BUDGET_S, DEFAULT_DELTA, DEFAULT_TIME_LIMIT_S, PROTOCOLS

    p = sub.add_parser(
        "plan", help="plan a path from --start to --goal on a map file",
        description="Load a map (ROS .yaml, .png/.pgm, .npy, Moving AI .map), inflate it by the robot "
                    "radius, plan with the chosen planner and print a one-line summary; optionally "
                    "write the path (pixels and metres, metrics, validation) as JSON and a PNG. "
                    "Exit status: 0 path found, 1 bad input, 3 no path (none exists, or none was "
                    "found before the stop condition fired).")
    p.add_argument("--map", required=True, help="map file")
    p.add_argument("--start", required=True,
                   help="X,Y (pixels, or metres with --units m); negative values work as written")
    p.add_argument("--goal", required=True, help="X,Y (pixels, or metres with --units m)")
    p.add_argument("--planner", choices=planner_names(), default=None,
                   help="planner name (default: cprpn when trained weights ship, else anyangle)")
    p.add_argument("--region", help="region mask for region and masked planners, same size as the "
                                    "map: .npy (bool; integers: nonzero; floats: >= 0.5) or an image "
                                    "(grey >= 128, white = region)")
    p.add_argument("--robot-radius-m", type=float, default=None,
                   help=f"inflation radius in metres (default {ROBOT_RADIUS_M:g})")
    p.add_argument("--units", choices=["px", "m"], default="px",
                   help="units of --start/--goal: pixels (x = column, y = row) or map metres")
    p.add_argument("--weights", help="CP-RPN checkpoint for --planner cprpn (default: the shipped weights)")
    p.add_argument("--threshold", type=float,
                   help="fixed corridor probability cut-off in (0, 1) for --planner cprpn")
    p.add_argument("--threshold-range", type=float, nargs=2, metavar=("LO", "HI"),
                   help="connecting threshold for --planner cprpn: the highest cut-off in [LO, HI] that "
                        "joins start and goal (default: what the weights store)")
    s = p.add_argument_group(
        "stop conditions", "When the planner must return. Without any of these a sampling planner "
        f"improves its path for {DEFAULT_BUDGET_S:g} s (as OMPL's solve({DEFAULT_BUDGET_S:.1f})) and "
        "the other planners run to completion.")
    s.add_argument("--time-limit", type=float, metavar="S",
                   help="return after S seconds, any planner (no path by then: exit 3); with "
                        f"--protocol first/target their cap (default {DEFAULT_TIME_LIMIT_S:g} s)")
    s.add_argument("--protocol", choices=PROTOCOLS,
                   help="sampling planners: 'first' stops at the first solution, 'target' when the path "
                        f"is within (1 + delta) of the any-angle reference (delta {DEFAULT_DELTA:g}), "
                        f"'budget' improves for --budget seconds (default {DEFAULT_BUDGET_S:g})")
    s.add_argument("--budget", type=float, metavar="S",
                   help="sampling planners: improve the path for S seconds (the 'budget' protocol)")
    s.add_argument("--delta", type=float, help="relative tolerance of --protocol target")
    p.add_argument("--reference", action="store_true",
                   help="compute the any-angle reference and fill metrics.ratio in the JSON: the "
                        "exact optimum (visibility graph) when the map is small enough, else Lazy "
                        "Theta* (the JSON names which); always on with --protocol target")
    p.add_argument("--smooth", action="store_true", help="smooth the path (collision-checked corner cutting)")
    p.add_argument("--out", help="write the plan as JSON here")
    p.add_argument("--png", help="write a picture of the map, the region (the predicted one for "
                                 "--planner cprpn) and the path here")
    p.set_defaults(func=run)


def parse_xy(text: str, name: str) -> tuple[float, float]:
    """'X,Y' -> (x, y); ConfigError naming the option otherwise."""
    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError:
        raise ConfigError(f"--{name} must be X,Y (two numbers), got {text!r}") from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise ConfigError(f"--{name} must be two finite numbers, got {text!r}")
    return x, y


def is_sampling(name: str) -> bool:
    """True for the OMPL planners (their stop conditions are protocols), without importing OMPL."""
    from cprpn.planning.registry import PLANNERS
    return PLANNERS[name][0] == SAMPLING_MODULE


def stop_from_args(args: argparse.Namespace, name: str, reference=None):
    """The stop condition the options ask for, or None (the planner's own default)."""
    from cprpn.planning import stop as st

    if args.protocol is None and args.budget is None:
        if args.delta is not None:
            raise ConfigError("--delta goes with --protocol target")
        return None if args.time_limit is None else st.time_limit(args.time_limit)
    if not is_sampling(name):
        raise ConfigError(f"--protocol/--budget apply to the sampling planners "
                          f"(rrtstar, informed-rrtstar and their -masked variants), not {name!r}")
    protocol = args.protocol or "budget"
    if protocol == "budget" and args.time_limit is not None:
        raise ConfigError("the budget protocol runs for --budget seconds; --time-limit caps "
                          "'first' and 'target'")
    if protocol != "budget" and args.budget is not None:
        raise ConfigError(f"--budget goes with --protocol budget, not {protocol!r} (use --time-limit)")
    if protocol != "target" and args.delta is not None:
        raise ConfigError("--delta goes with --protocol target")
    ref = None
    if protocol == "target":
        if reference is None or not reference.found:
            raise ConfigError("--protocol target needs a reference path, and start and goal are "
                              "not connected")
        ref = reference.length_px
    return st.protocol(protocol, time_limit_s=args.time_limit, budget_s=args.budget,
                       reference_length=ref, delta=args.delta)


def run(args: argparse.Namespace) -> int:
    from cprpn.cli import EXIT_NO_PATH, EXIT_OK, output_file
    from cprpn.fsutil import atomic_write_json
    from cprpn.maps.grid import ROBOT_RADIUS_M
    from cprpn.maps.io import load_map, load_region_mask
    from cprpn.planning.api import default_planner, plan_report
    from cprpn.planning.base import strict_json
    from cprpn.planning.metrics import reference_length
    from cprpn.planning.registry import get_planner
    from cprpn.planning.service import plan_with_proposal
    from cprpn.planning.smooth import smooth

    out = output_file(args.out, "--out") if args.out else None
    png = output_file(args.png, "--png") if args.png else None
    radius = ROBOT_RADIUS_M if args.robot_radius_m is None else args.robot_radius_m
    if not np.isfinite(radius) or radius < 0:
        raise ConfigError(f"--robot-radius-m must be >= 0, got {radius}")
    grid = load_map(args.map).inflate(radius)
    start, goal = parse_xy(args.start, "start"), parse_xy(args.goal, "goal")
    if args.units == "m":
        start, goal = (tuple(float(v) for v in grid.world_to_pixel(np.array(p))[0]) for p in (start, goal))
    region = load_region_mask(args.region, grid.shape) if args.region else None
    name = args.planner or default_planner()
    net = (("weights", args.weights), ("threshold", args.threshold),
           ("threshold_range", args.threshold_range))
    kwargs = {k: v for k, v in net if v is not None}
    if kwargs and name != "cprpn":
        raise ConfigError("--weights/--threshold/--threshold-range apply to --planner cprpn only")
    from cprpn.planning.problem import Problem
    problem = Problem(grid, start, goal, region)  # validates start and goal before any work
    reference = None
    if args.reference or args.protocol == "target":
        reference = reference_length(grid.free, problem.start, problem.goal)
    stop = stop_from_args(args, name, reference)
    planner = get_planner(name, **kwargs)
    if png is not None:  # the picture needs the corridor: keep it instead of predicting again
        result, shown = plan_with_proposal(planner, problem, stop)
    else:
        result, shown = planner.solve(problem, stop), None
    if args.smooth and result.success:
        raw = result.length_px
        result.path = smooth(grid.free, result.path)
        result.info["unsmoothed_length_px"] = raw
    report = plan_report(grid, result, start, goal, reference_length=(
        reference.length_px if reference is not None and reference.found else None))
    if report["metrics"] is not None and reference is not None:
        report["metrics"]["reference"] = strict_json(reference.to_dict())
    report["map"] = str(args.map)
    report["robot_radius_m"] = radius
    if out is not None:
        atomic_write_json(out, report)
    if png is not None:
        _picture(png, grid, problem, result, region, name, shown)
    print(summary(result, grid.resolution, reference))
    return EXIT_OK if result.success else EXIT_NO_PATH


def _picture(png: Path, grid, problem, result, region, name: str, shown) -> None:
    """Map, region, path, start and goal; for the learned planner the region it planned in and
    the network's probability (``shown``, from planning.service.plan_with_proposal)."""
    from cprpn.viz import render

    prob = None
    if region is None and shown is not None and shown.region is not None:
        prob, region = shown.probability, shown.region
    render(png, grid.free, region=region, prob=prob,
           path=result.path if result.success else None, start=problem.start, goal=problem.goal,
           resolution=grid.resolution, title=f"{name}: {result.status}")


def summary(result, resolution: float, reference=None) -> str:
    """One line: status, length in px and m, time, rung, planner (and the ratio when known)."""
    t = result.timings.get("total", float("nan")) * 1e3
    if result.success:
        length = f"length {result.length_px:.1f} px ({result.length_px * resolution:.2f} m)"
        if reference is not None and reference.found and reference.length_px > 0:
            what = "optimum" if reference.exact else "Theta*"
            length += f", {result.length_px / reference.length_px:.3f} x {what}"
    else:
        length = f"no path ({result.info.get('reason', result.info.get('error', ''))})".replace(" ()", "")
    rung = f"  rung {result.rung}" if result.rung is not None else ""
    return f"{result.status}  {length}  time {t:.1f} ms{rung}  planner {result.planner}"
