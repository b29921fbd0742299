"""``cprpn plan``: plan one path on a map file and write it as JSON (and a picture).

The line it prints separates the solve's own time from this process's start-up: the planner is
built and solves a tiny warm-up problem first (numba kernels loaded from their cache or compiled,
weights read, the inference runtime and OMPL set up), so "time" is what the same query costs a
planner that is already running (a service, a robot) and "start-up" is what this process paid once
(imports, compiled kernels and, for the learned planners, the network).
"""
from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

from cprpn.errors import ConfigError, InvalidPointError


def register(sub: argparse._SubParsersAction) -> None:
    sub.add_parser("plan", help="plan a path from --start to --goal on a map file", fill=add_arguments)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options of ``cprpn plan`` (added when the command is used: they quote defaults from
    the planning modules, which load the numba kernels)."""
    from cprpn.kinematics.robot import DEFAULT_TURNING_RADIUS_M, MODELS
    from cprpn.maps.grid import MAX_ROBOT_RADIUS_M, ROBOT_RADIUS_M
    from cprpn.planning.region_rule import THRESHOLD_RANGE_TEXT
    from cprpn.planning.registry import planner_names
    from cprpn.planning.stop import DEFAULT_BUDGET_S, DEFAULT_DELTA, DEFAULT_TIME_LIMIT_S, PROTOCOLS

    p.description = (
        "Load a map (ROS .yaml, .png/.pgm, .npy, Moving AI .map), inflate it by the robot "
        "radius, plan with the chosen planner and print a one-line summary: the solve's time and, "
        "apart, this process's start-up (imports, compiled kernels, network); optionally write the "
        "path (pixels and metres, metrics, validation) as JSON and a PNG. Exit status: 0 path found, 1 bad input, "
        "3 no path (none exists, none inside the planner's restriction, or none found before the "
        "stop condition fired). With --costmap it plans on a Nav2 costmap's lethal and inscribed "
        "cells (cost-aware with --cost-penalty) and also prints the path's cost-weighted length "
        "and its clearance.")
    p.add_argument("--map", required=True, help="map file")
    p.add_argument("--start", required=True,
                   help="X,Y (pixels, or metres with --units m); negative values work as written; "
                        "X,Y,THETA for a car or dubins robot (THETA in radians, map frame: "
                        "counter-clockwise from +x with y up, also in pixels)")
    p.add_argument("--goal", required=True, help="X,Y or X,Y,THETA (as --start)")
    p.add_argument("--planner", choices=planner_names(), default=None,
                   help="planner name (default: cprpn when trained weights ship, else anyangle)")
    p.add_argument("--region", help="region mask for region and masked planners, same size as the "
                                    "map: .npy (bool; integers: nonzero; floats: >= 0.5) or an image "
                                    "(grey >= 128, white = region)")
    p.add_argument("--robot-radius-m", type=float, default=None,
                   help=f"inflation radius in metres, 0..{MAX_ROBOT_RADIUS_M:g} (default {ROBOT_RADIUS_M:g}; "
                        "with --robot car/dubins the map is inflated by this much beyond the footprint, "
                        "default 0)")
    k = p.add_argument_group(
        "robot model", "A car (Reeds–Shepp: forward and reverse) or dubins (forward only) robot plans "
        "poses (x, y, θ) with a kinematic planner (hybrid-astar, cprpn-hybrid); the JSON then "
        "holds poses_px / poses_m rows [x, y, θ, direction] (θ the body heading, direction +1 "
        "forward, -1 reverse).")
    k.add_argument("--robot", choices=MODELS, default="holonomic",
                   help="motion model (default holonomic: today's point robot on the inflated map)")
    k.add_argument("--turning-radius", type=float, metavar="R",
                   help=f"minimum turning radius in metres (car, dubins; default {DEFAULT_TURNING_RADIUS_M:g})")
    k.add_argument("--footprint", metavar="L,W[,OFFSET]",
                   help="oriented rectangle in metres: length along the heading, width, and how far its "
                        "centre lies ahead of the pose (default 0; e.g. a rear-axle pose has OFFSET > 0); "
                        f"without it a car/dubins robot is a disk of the robot radius (default {ROBOT_RADIUS_M:g})")
    p.add_argument("--heuristic-weight", type=float, metavar="W",
                   help="weighted search for astar, hybrid-astar and cprpn-hybrid: W >= 1 trades length for "
                        "speed (length <= W x the planner's optimum; default 1). For a car, 1.05 measured "
                        "1.4-1.65x faster for paths 0.3-0.6 %% longer (docs/kinematic.md)")
    c = p.add_argument_group(
        "costmap", "Plan on a Nav2 global costmap of the map (docs/nav2.md): its lethal (100), "
        "inscribed (99) and unknown (-1) cells are blocked, and so are the map's obstacles; the "
        "map is not inflated (the inscribed cells are the robot's radius) unless --robot-radius-m "
        "is given. The summary adds the path's cost-weighted length and its clearance (distance "
        "to the nearest lethal cell, min and median), also with --cost-penalty 0.")
    c.add_argument("--costmap", metavar="FILE",
                   help="costmap of the same size as the map: .npy of Nav2 values -1..100 (row 0 the "
                        "top, as the map), or the .yaml/.pgm of map_saver_cli --mode raw")
    c.add_argument("--cost-penalty", type=float, metavar="W",
                   help="weigh cell cost as Smac's cost_penalty: a move costs its length x (1 + W x "
                        "mean cell cost / 98); W > 0 for astar and auto (the whole map) and cprpn, "
                        "cprpn-rrtstar (inside their corridor, proposed on the blocked cells); "
                        "default 0: plan on the blocked cells alone")
    p.add_argument("--units", choices=["px", "m"], default="px",
                   help="units of --start/--goal: pixels (x = column, y = row) or map metres")
    p.add_argument("--weights", help="CP-RPN checkpoint for --planner cprpn (default: the shipped weights)")
    p.add_argument("--threshold", type=float,
                   help=f"fixed corridor probability cut-off in {THRESHOLD_RANGE_TEXT} for --planner "
                        "cprpn (0 keeps all free space)")
    p.add_argument("--threshold-range", type=float, nargs=2, metavar=("LO", "HI"),
                   help="connecting threshold for --planner cprpn: the highest cut-off in [LO, HI] "
                        "(0 < LO <= HI < 1) that joins start and goal (default: what the weights store)")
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
    s.add_argument("--delta", type=float, help="relative tolerance of --protocol target (>= 0)")
    p.add_argument("--reference", action="store_true",
                   help="compute the any-angle reference and fill metrics.ratio in the JSON: the "
                        "exact optimum (visibility graph) when the map is small enough, else Lazy "
                        "Theta* (the JSON names which); always on with --protocol target")
    p.add_argument("--smooth", action="store_true", help="smooth the path (collision-checked corner cutting)")
    p.add_argument("--out", help="write the plan as JSON here")
    p.add_argument("--png", help="write a picture of the map, the region (the predicted one for "
                                 "--planner cprpn) and the path here, titled with planner, length "
                                 "and time, cropped to the map's free part")
    p.set_defaults(func=run)


HEADING_UNITS = {"rad": 1.0, "deg": math.pi / 180}  # THETA's optional suffix; bare: radians


def parse_xy(text: str, name: str, heading: bool = False) -> tuple[float, ...]:
    """'X,Y' -> (x, y); with ``heading`` 'X,Y,THETA' -> (x, y, θ), THETA in radians or with an
    explicit unit ('90deg', '1.57rad'); ConfigError naming the option otherwise (a heading
    beyond ±2π is refused by the Problem: degrees typed as radians)."""
    want = "X,Y,THETA (three numbers; THETA in radians, or e.g. 90deg)" if heading else "X,Y (two numbers)"
    parts = text.split(",")
    scale = 1.0
    if heading and len(parts) == 3:
        unit = parts[2].strip().lower()
        for suffix, factor in HEADING_UNITS.items():
            if unit.endswith(suffix):
                parts[2], scale = unit[:-len(suffix)], factor
                break
    try:
        values = tuple(float(v) for v in parts)
    except ValueError:
        raise ConfigError(f"--{name} must be {want}, got {text!r}") from None
    if len(values) == 3:
        values = (values[0], values[1], values[2] * scale)
    if len(values) != (3 if heading else 2):
        extra = " (a heading needs --robot car or dubins)" if len(values) == 3 else ""
        raise ConfigError(f"--{name} must be {want}{extra}, got {text!r}")
    if not all(math.isfinite(v) for v in values):
        raise ConfigError(f"--{name} must be finite numbers, got {text!r}")
    return values


def parse_footprint(text: str, option: str = "--footprint") -> tuple[float, ...]:
    """(L, W) or (L, W, OFFSET) in metres from "L,W[,OFFSET]"; ConfigError naming ``option``."""
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) not in (2, 3):
        raise ConfigError(f"{option} must be L,W or L,W,OFFSET in metres, got {text!r}")
    return values


def robot_from_args(args: argparse.Namespace):
    """(robot or None, inflation radius in metres) from --robot/--turning-radius/--footprint/
    --robot-radius-m: a car or dubins robot carries its own footprint, so the map is inflated
    only by an explicit --robot-radius-m (0 accepted)."""
    from cprpn.kinematics.robot import robot_from_options
    from cprpn.maps.grid import ROBOT_RADIUS_M, check_robot_radius

    radius = None if args.robot_radius_m is None else check_robot_radius(args.robot_radius_m, "--robot-radius-m")
    footprint = None if args.footprint is None else parse_footprint(args.footprint)
    if args.robot == "holonomic":
        if args.turning_radius is not None or footprint is not None:
            raise ConfigError("--turning-radius and --footprint need --robot car or dubins")
        return None, ROBOT_RADIUS_M if radius is None else radius
    robot = robot_from_options(args.robot, args.turning_radius, footprint, ROBOT_RADIUS_M)
    return robot, 0.0 if radius is None else radius


def _seconds(value: float | None, option: str, positive: bool = True) -> float | None:
    """``value`` unless it is not a finite number > 0 (``positive``) or >= 0: ConfigError naming
    the option the user typed (the stop module's own message names its parameter)."""
    if value is not None and not (math.isfinite(value) and (value > 0 if positive else value >= 0)):
        raise ConfigError(f"{option} must be a {'positive' if positive else 'non-negative'} "
                          f"number{' of seconds' if positive else ''}, got {value:g}")
    return value


def stop_from_args(args: argparse.Namespace, name: str, reference=None):
    """The stop condition the options ask for, or None (the planner's own default)."""
    from cprpn.planning import stop as st
    from cprpn.planning.registry import capabilities

    _seconds(args.time_limit, "--time-limit")
    _seconds(args.budget, "--budget")
    _seconds(args.delta, "--delta", positive=False)
    if args.protocol is None and args.budget is None:
        if args.delta is not None:
            raise ConfigError("--delta goes with --protocol target")
        return None if args.time_limit is None else st.time_limit(args.time_limit)
    if not capabilities(name).protocols:  # the OMPL planners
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


def network_options(args: argparse.Namespace, name: str) -> dict:
    """--weights/--threshold/--threshold-range as planner keyword arguments, each checked by its
    one rule (planning.region_rule), for the learned planner only."""
    from cprpn.planning.region_rule import check_threshold, check_threshold_range
    from cprpn.planning.registry import capabilities, planners_with

    kwargs: dict = {}
    if args.weights is not None:
        kwargs["weights"] = args.weights
    if args.threshold is not None:
        kwargs["threshold"] = check_threshold(args.threshold, "--threshold")
    if args.threshold_range is not None:
        kwargs["threshold_range"] = check_threshold_range(args.threshold_range, "--threshold-range")
    if kwargs and not capabilities(name).region_rule:
        raise ConfigError(f"--weights/--threshold/--threshold-range apply to --planner "
                          f"{' or '.join(planners_with('region_rule'))} only")
    return kwargs


def weight_option(args: argparse.Namespace, name: str) -> dict:
    """--heuristic-weight as a planner keyword argument, for the planners that take one."""
    from cprpn.planning.registry import capabilities, planners_with

    w = args.heuristic_weight
    if w is None:
        return {}
    if not capabilities(name).weighted:
        raise ConfigError(f"--heuristic-weight applies to --planner {', '.join(planners_with('weighted'))} only")
    from cprpn.search.astar import check_heuristic_weight

    return {"heuristic_weight": check_heuristic_weight(w, "--heuristic-weight")}


def costmap_options(args: argparse.Namespace, name: str, kinematic: bool) -> float | None:
    """The cost penalty (0 by default) when --costmap is given, else None; ConfigError for
    --cost-penalty without --costmap, a bad penalty (the rule: search.costmap.check_cost_penalty)
    or an option that the cost-aware search would not honour."""
    w = args.cost_penalty
    if args.costmap is None:
        if w is not None:
            raise ConfigError("--cost-penalty weighs the cells of a costmap: give --costmap FILE")
        return None
    from cprpn.search.costmap import check_cost_penalty

    penalty = check_cost_penalty(0.0 if w is None else w, name, kinematic=kinematic, name="--cost-penalty")
    if penalty > 0:
        clash = [o for o, given in (("--region", args.region), ("--smooth", args.smooth),
                                    ("--heuristic-weight", args.heuristic_weight is not None))
                 if given]
        if clash:
            raise ConfigError(f"--cost-penalty plans its own cost-weighted search: "
                              f"{', '.join(clash)} would not apply")
    return penalty


def in_metres(e: InvalidPointError, given: tuple[float, float], grid) -> ConfigError:
    """An InvalidPointError about a point given in metres, said in metres (with the pixel and
    the map's extent), so the user recognises the numbers they typed."""
    (x0, y0), res = grid.origin, grid.resolution
    x1, y1 = x0 + grid.width * res, y0 + grid.height * res
    return ConfigError(f"{e.name} ({given[0]:g}, {given[1]:g}) m (pixel {e.point[0]:.1f}, "
                       f"{e.point[1]:.1f}) is {e.reason}; the map spans x {x0:g}..{x1:g} m, "
                       f"y {y0:g}..{y1:g} m")


def run(args: argparse.Namespace) -> int:
    started = getattr(args, "started", None) or time.perf_counter()  # set by cli.main
    from cprpn.cli import EXIT_NO_PATH, EXIT_OK, output_file
    from cprpn.maps.io import load_map, load_region_mask
    from cprpn.planning.api import default_planner, metre_points
    from cprpn.planning.problem import Problem
    from cprpn.planning.registry import get_planner

    out = output_file(args.out, "--out") if args.out else None
    png = output_file(args.png, "--png") if args.png else None
    robot, radius = robot_from_args(args)
    start_in = parse_xy(args.start, "start", robot is not None)
    goal_in = parse_xy(args.goal, "goal", robot is not None)
    name = args.planner or default_planner(kinematic=robot is not None)
    kwargs = {**network_options(args, name), **weight_option(args, name)}
    penalty = costmap_options(args, name, robot is not None)
    t_map = time.perf_counter()
    grid = load_map(args.map)
    costmap = None
    if penalty is not None:
        from cprpn.search.costmap import read_costmap

        costmap = read_costmap(args.costmap, grid)
        if args.robot_radius_m is None:
            radius = 0.0  # the costmap's inscribed cells already hold the robot's radius
        # a car's footprint is checked itself: the inscribed ring would inflate it twice
        grid = costmap.on_map(grid, inscribed=robot is None, costmap=str(args.costmap))
    grid = grid.inflate(radius)
    start, goal = metre_points(grid, start_in, goal_in) if args.units == "m" else (start_in, goal_in)
    try:
        problem = Problem(grid, start, goal, robot=robot)  # validates start and goal before any work
    except InvalidPointError as e:
        if args.units != "m":
            raise
        raise in_metres(e, start_in if e.name == "start" else goal_in, grid) from None
    region = load_region_mask(args.region, grid.shape) if args.region else None
    reference = None
    if args.reference or args.protocol == "target":
        from cprpn.planning.metrics import reference_length

        reference = reference_length(grid.free, problem.start, problem.goal)
    stop = stop_from_args(args, name, reference)
    map_s = time.perf_counter() - t_map  # the map's own work: not loading

    planner = get_planner(name, **kwargs)
    problem = planner.given(problem, region)  # in the field it reads; ConfigError if it takes none
    planner.warm_up(robot if problem.kinematic else None,
                    planner.region_role if region is not None else None, grid.resolution)
    if penalty:
        from cprpn.search.costmap import warm_up_cost_search

        warm_up_cost_search()
    load_s = time.perf_counter() - started - map_s  # parsing, imports, planner, warm-up
    if penalty:
        from cprpn.search.costmap import cost_aware_plan

        result = cost_aware_plan(planner, problem, costmap.cell_cost(), penalty, stop)
    else:
        result = planner.solve(problem, stop)
    shown = result.proposal if png is not None else None  # the corridor, for the picture
    if str(result.status) == "invalid_input":  # a query the planner refuses is bad input
        raise ConfigError(result.info.get("reason") or f"planner {name!r} refused this query")
    if args.smooth and result.success:
        from cprpn.planning.smooth import smooth

        raw = result.length_px
        result.path = smooth(grid.free, result.path)
        result.info["unsmoothed_length_px"] = raw
    costs = None
    if costmap is not None and result.success:
        from cprpn.search.costmap import path_report

        costs = path_report(costmap, result.path, penalty)
    if out is not None:
        on_costmap = None if costmap is None else {"file": str(args.costmap), "cost_penalty": penalty,
                                                   **(costs or {})}
        _write_report(out, grid, result, start, goal, reference, args.map, radius, load_s, robot,
                      on_costmap)
    if png is not None:
        _picture(png, grid, problem, result, region, name, shown)
    line = summary(result, grid.resolution, reference, load_s)
    print(line + cost_summary(costs) if costs is not None else line)
    return EXIT_OK if result.success else EXIT_NO_PATH


def _write_report(out: Path, grid, result, start, goal, reference, map_path, radius: float,
                  load_s: float, robot=None, costmap: dict | None = None) -> None:
    """The JSON of ``--out``: planning.api.plan_report plus the reference, the map, the radius,
    the process's start-up (``load_s``; ``timings_s`` is the solve's own) and, with --costmap,
    ``costmap`` (the file, the penalty, the path's cost-weighted length and clearance)."""
    from cprpn.fsutil import atomic_write_json
    from cprpn.planning.api import plan_report
    from cprpn.planning.base import strict_json

    report = plan_report(grid, result, start, goal, reference_length=(
        reference.length_px if reference is not None and reference.found else None), robot=robot)
    if report["metrics"] is not None and reference is not None:
        report["metrics"]["reference"] = strict_json(reference.to_dict())
    report["map"] = str(map_path)
    report["robot_radius_m"] = radius
    report["load_s"] = load_s
    if costmap is not None:
        report["costmap"] = strict_json(costmap)
    atomic_write_json(out, report)


def cost_summary(costs: dict) -> str:
    """The summary's costmap part: cost-weighted length (and the cell cost it adds) and the
    clearance, min and median, in px and m."""
    return (f"  cost-weighted length {costs['cost_length_px']:.1f} px (penalty {costs['cost_penalty']:g}, "
            f"cell cost {costs['cell_cost_px']:.1f} px)  clearance min {costs['clearance_min_px']:.1f} / "
            f"median {costs['clearance_median_px']:.1f} px ({costs['clearance_min_m']:.2f} / "
            f"{costs['clearance_median_m']:.2f} m)")


def _picture(png: Path, grid, problem, result, region, name: str, shown) -> None:
    """Map, region, path, start and goal, cropped to the map's free part and titled with
    planner, length and time; for the learned planner the region it planned in and the
    network's probability (``shown``: the result's proposal)."""
    from cprpn.viz import render

    prob = None
    if region is None and shown is not None:
        prob, region = shown.prob_on_map(), shown.region
    t = result.timings.get("total", float("nan")) * 1e3
    if result.success:
        what = f"{result.length_px:.1f} px ({result.length_px * grid.resolution:.2f} m), {t:.1f} ms"
    else:
        what = f"{result.status} after {t:.1f} ms"
    kin = problem.robot is not None
    if result.success and result.poses is not None:
        what += f", {result.info.get('cusps', 0)} cusps"
    render(png, grid.free, region=region, prob=prob,
           path=result.path if result.success else None,
           start=problem.start_pose if kin else problem.start, goal=problem.goal_pose if kin else problem.goal,
           resolution=grid.resolution, title=f"{name}: {what}", crop=True,
           poses=result.poses if result.success else None, robot=problem.robot)


def summary(result, resolution: float, reference=None, load_s: float | None = None) -> str:
    """One line: status, length in px and m, the solve's time (and apart, the process's start-up),
    rung, planner (and the ratio when known)."""
    t = result.timings.get("total", float("nan")) * 1e3
    if result.success:
        length = f"length {result.length_px:.1f} px ({result.length_px * resolution:.2f} m)"
        if reference is not None and reference.found and reference.length_px > 0:
            what = "optimum" if reference.exact else "Theta* upper bound"
            length += f", {result.length_px / reference.length_px:.3f} x {what}"
    else:
        length = f"no path ({result.info.get('reason', result.info.get('error', ''))})".replace(" ()", "")
    loading = f" (+ {load_s * 1e3:.0f} ms start-up)" if load_s is not None else ""
    rung = f"  rung {result.rung}" if result.rung is not None else ""
    return f"{result.status}  {length}  time {t:.1f} ms{loading}{rung}  planner {result.planner}"
