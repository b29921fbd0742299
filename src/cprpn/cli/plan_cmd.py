"""``cprpn plan``: plan one path on a map file and write it as JSON (and a picture)."""
from __future__ import annotations

import argparse
import json
import os
import tempfile
from pathlib import Path

import numpy as np

from cprpn.errors import ConfigError, MapFormatError


def register(sub: argparse._SubParsersAction) -> None:
    from cprpn.planning.registry import planner_names

    p = sub.add_parser(
        "plan", help="plan a path from --start to --goal on a map file",
        description="Load a map (ROS .yaml, .png/.pgm, .npy, Moving AI .map), inflate it by the robot "
                    "radius, plan with the chosen planner and print a one-line summary; optionally "
                    "write the path (pixels and metres, metrics, validation) as JSON and a PNG. "
                    "Exit status: 0 path found, 1 bad input, 3 no path.")
    p.add_argument("--map", required=True, help="map file")
    p.add_argument("--start", required=True,
                   help="X,Y (pixels, or metres with --units m); write --start=-1.5,2 for negatives")
    p.add_argument("--goal", required=True, help="X,Y (pixels, or metres with --units m)")
    p.add_argument("--planner", choices=planner_names(), default=None,
                   help="planner name (default: cprpn when trained weights ship, else anyangle)")
    p.add_argument("--region", help="region mask for region planners (.npy: bool/nonzero, float "
                                    "> 0.5; .png: grey > 127), same size as the map")
    p.add_argument("--robot-radius-m", type=float, default=0.1, help="inflation radius in metres (default 0.1)")
    p.add_argument("--units", choices=["px", "m"], default="px",
                   help="units of --start/--goal: pixels (x = column, y = row) or map metres")
    p.add_argument("--weights", help="CP-RPN checkpoint for --planner cprpn (default: the shipped weights)")
    p.add_argument("--threshold", type=float, help="fixed corridor probability threshold for --planner cprpn")
    p.add_argument("--threshold-range", type=float, nargs=2, metavar=("LO", "HI"),
                   help="connecting threshold for --planner cprpn: the highest cut-off in [LO, HI] that "
                        "joins start and goal (default: what the weights store)")
    p.add_argument("--smooth", action="store_true", help="smooth the path (collision-checked corner cutting)")
    p.add_argument("--out", help="write the plan as JSON here")
    p.add_argument("--png", help="write a picture of map, region and path here")
    p.set_defaults(func=run)


def parse_xy(text: str, name: str) -> tuple[float, float]:
    """'X,Y' -> (x, y); ConfigError naming the option otherwise."""
    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError:
        raise ConfigError(f"--{name} must be X,Y (two numbers), got {text!r}") from None
    return x, y


def load_region(path: str, shape: tuple[int, int]) -> np.ndarray:
    """Region mask from .npy (bool / nonzero; floats are probabilities cut at 0.5) or an image
    (grey > 127); must match the map's (H, W)."""
    p = Path(path)
    if not p.is_file():
        raise MapFormatError(f"region file {p} does not exist")
    try:
        if p.suffix.lower() == ".npy":
            a = np.load(p, allow_pickle=False)
            mask = a > 0.5 if np.issubdtype(a.dtype, np.floating) else a.astype(bool)
        else:
            from PIL import Image
            with Image.open(p) as im:
                mask = np.asarray(im.convert("L")) > 127
    except (OSError, ValueError) as e:
        raise MapFormatError(f"cannot read region file {p}: {e}") from None
    if mask.shape != tuple(shape):
        raise MapFormatError(f"region {p} has shape {mask.shape}, the map is {tuple(shape)}")
    return mask


def run(args: argparse.Namespace) -> int:
    from cprpn.maps.io import load_map
    from cprpn.planning.api import default_planner, plan, plan_report
    from cprpn.planning.smooth import smooth

    if not np.isfinite(args.robot_radius_m) or args.robot_radius_m < 0:
        raise ConfigError(f"--robot-radius-m must be >= 0, got {args.robot_radius_m}")
    grid = load_map(args.map).inflate(args.robot_radius_m)
    start, goal = parse_xy(args.start, "start"), parse_xy(args.goal, "goal")
    if args.units == "m":
        start, goal = (tuple(float(v) for v in grid.world_to_pixel(np.array(p))[0]) for p in (start, goal))
    region = load_region(args.region, grid.shape) if args.region else None
    name = args.planner or default_planner()
    net = (("weights", args.weights), ("threshold", args.threshold),
           ("threshold_range", args.threshold_range))
    kwargs = {k: v for k, v in net if v is not None}
    if kwargs and name != "cprpn":
        raise ConfigError("--weights/--threshold/--threshold-range apply to --planner cprpn only")
    result = plan(grid, start, goal, planner=name, region=region, **kwargs)
    if args.smooth and result.success:
        raw = result.length_px
        result.path = smooth(grid.free, result.path)
        result.info["unsmoothed_length_px"] = raw
    report = plan_report(grid, result, start, goal)
    report["map"] = str(args.map)
    report["robot_radius_m"] = args.robot_radius_m
    if args.out:
        _write_json(Path(args.out), report)
    if args.png:
        from cprpn.viz import render
        render(args.png, grid.free, region=region, path=result.path if result.success else None,
               start=start, goal=goal, title=f"{name}: {result.status}")
    print(summary(result, grid.resolution))
    return 0 if result.success else 3


def summary(result, resolution: float) -> str:
    """One line: status, length in px and m, time, rung, planner."""
    t = result.timings.get("total", float("nan")) * 1e3
    if result.success:
        length = f"length {result.length_px:.1f} px ({result.length_px * resolution:.2f} m)"
    else:
        length = f"no path ({result.info.get('reason', result.info.get('error', ''))})".replace(" ()", "")
    rung = f"  rung {result.rung}" if result.rung is not None else ""
    return f"{result.status}  {length}  time {t:.1f} ms{rung}  planner {result.planner}"


def _write_json(path: Path, obj: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as f:
            json.dump(_finite(obj), f, indent=1)
            f.write("\n")
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _finite(obj):
    """Strict JSON: non-finite floats become null."""
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_finite(v) for v in obj]
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    return obj

