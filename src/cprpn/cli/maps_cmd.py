"""``cprpn generate-maps`` and ``cprpn inflate``: make forest maps, grow obstacles of a map file."""
from __future__ import annotations

import argparse
from pathlib import Path

FORMATS = ("yaml", "png", "npy")


def register(sub: argparse._SubParsersAction) -> None:
    sub.add_parser("generate-maps", help="write seeded random forest maps (the paper's dataset maps)",
                   fill=generate_arguments)
    sub.add_parser("inflate", help="grow the obstacles of a map by a robot radius and save it",
                   fill=inflate_arguments)


def generate_arguments(p: argparse.ArgumentParser) -> None:
    """Options of ``cprpn generate-maps`` (added on first use, see cprpn.cli)."""
    from cprpn.maps.forest import MAP_SIZE_PX
    from cprpn.maps.grid import DEFAULT_RESOLUTION_M, ROBOT_RADIUS_M

    p.description = (
        "Write N random forest maps (circles of 0.75 m and rotated squares of 1.5 m on a 24 m "
        f"square at {DEFAULT_RESOLUTION_M:g} m/px) for seeds S, S+1, ..., S+N-1. The same seed gives "
        "the same map on any machine. Maps are written NOT inflated; inflate for the robot radius "
        f"({ROBOT_RADIUS_M:g} m) when planning. Files are named forest_<density>_<seed:06d>.<format>.")
    p.add_argument("--out", required=True, type=Path, help="folder to write into (created)")
    p.add_argument("--n", required=True, type=int, help="number of maps")
    p.add_argument("--density", choices=["dense", "sparse"], default="dense",
                   help="dense (default): 70 circles + 30 squares, ~28%% blocked; "
                        "sparse: 25 + 10, ~11%% blocked")
    p.add_argument("--seed-offset", type=int, default=0, help="seed of the first map (default 0)")
    p.add_argument("--size", type=int, default=MAP_SIZE_PX,
                   help=f"side in pixels; obstacles scale with it (default {MAP_SIZE_PX}, the paper's maps)")
    p.add_argument("--format", choices=FORMATS, default="yaml",
                   help="yaml (default): ROS map_server YAML + PGM; png: picture only "
                        f"({DEFAULT_RESOLUTION_M:g} m/px implied); npy: boolean occupied array")
    p.set_defaults(func=generate_maps)


def inflate_arguments(q: argparse.ArgumentParser) -> None:
    """Options of ``cprpn inflate``."""
    from cprpn.maps.grid import DEFAULT_RESOLUTION_M, MAX_ROBOT_RADIUS_M
    from cprpn.maps.movingai import DEFAULT_MOVINGAI_RESOLUTION

    q.description = (
        "Load a map (ROS .yaml, .pgm/.png/.jpg/.bmp, .npy or Moving AI .map), grow every obstacle "
        "by an exact Euclidean disk of the given radius, and save the result (format from the "
        "--out extension: .yaml, .png, .pgm, .npy, .map). Unknown cells count as obstacles unless "
        "--unknown-free is given.")
    q.add_argument("--map", required=True, type=Path, help="map file to read")
    q.add_argument("--radius-m", required=True, type=float,
                   help=f"inflation radius in metres, 0..{MAX_ROBOT_RADIUS_M:g}")
    q.add_argument("--out", required=True, type=Path, help="map file to write")
    q.add_argument("--resolution", type=float,
                   help=f"metres per pixel, overriding the file's (bare images and arrays default "
                        f"to {DEFAULT_RESOLUTION_M:g}, Moving AI maps to {DEFAULT_MOVINGAI_RESOLUTION:g})")
    q.add_argument("--unknown-free", action="store_true", help="treat unknown cells as free")
    q.set_defaults(func=inflate)


def generate_maps(args: argparse.Namespace) -> int:
    from cprpn.errors import ConfigError
    from cprpn.maps.forest import random_forest
    from cprpn.maps.io import save_map

    if args.n < 1:
        raise ConfigError(f"--n must be at least 1, got {args.n}")
    if args.seed_offset < 0:
        raise ConfigError(f"--seed-offset must be >= 0, got {args.seed_offset}")
    names, blocked = [], 0.0
    for seed in range(args.seed_offset, args.seed_offset + args.n):
        grid = random_forest(seed, args.density, size_px=args.size)
        path = save_map(grid, args.out / f"forest_{args.density}_{seed:06d}.{args.format}")
        names.append(path.name)
        blocked += float(grid.occupied.mean())
    span = names[0] if len(names) == 1 else f"{names[0]} .. {names[-1]}"
    print(f"wrote {len(names)} {args.density} forest map(s), {args.size}x{args.size} px, "
          f"seeds {args.seed_offset}..{args.seed_offset + args.n - 1}, "
          f"{100 * blocked / len(names):.1f}% blocked on average, to {args.out}: {span}")
    return 0


def inflate(args: argparse.Namespace) -> int:
    from cprpn.cli import output_file
    from cprpn.maps.grid import check_robot_radius
    from cprpn.maps.io import load_map, save_map

    check_robot_radius(args.radius_m, "--radius-m")
    output_file(args.out, "--out")
    grid = load_map(args.map, unknown_occupied=not args.unknown_free, resolution=args.resolution)
    out = grid.inflate(args.radius_m)
    save_map(out, args.out)
    print(f"{args.map}: {grid.width}x{grid.height} px at {grid.resolution:g} m/px, inflated by "
          f"{args.radius_m:g} m ({args.radius_m / grid.resolution:.2f} px): blocked "
          f"{100 * grid.occupied.mean():.1f}% -> {100 * out.occupied.mean():.1f}%, wrote {args.out}")
    return 0
