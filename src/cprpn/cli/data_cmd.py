"""``cprpn build-dataset`` and ``cprpn show``: thin wrappers over cprpn.data and cprpn.viz."""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from cprpn.errors import ConfigError, CprpnError, DatasetError


def _shard_arg(text: str) -> tuple[int, int]:
    try:
        i, n = (int(v) for v in text.split("/"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected i/n (e.g. 0/4), got {text!r}") from None
    if n < 1 or not 0 <= i < n:
        raise argparse.ArgumentTypeError(f"need 0 <= i < n, got {text!r}")
    return i, n


def register(subparsers) -> None:
    subparsers.add_parser("build-dataset", help="build (or resume) the ground-truth corridor dataset",
                          fill=build_arguments)
    subparsers.add_parser("show", help="draw a dataset sample or a map (with path/region) to a picture",
                          fill=show_arguments)


def build_arguments(b: argparse.ArgumentParser) -> None:
    """Options of ``cprpn build-dataset`` (added on first use: the defaults they quote live in
    cprpn.data, which loads the numba kernels)."""
    from cprpn.data.build import ENVS_PER_SHARD, FOREST, PAIRS_PER_ENV
    from cprpn.data.encoding import CORRIDOR_HALFWIDTH_PX
    from cprpn.maps.families import FAMILIES
    from cprpn.maps.forest import MAP_SIZE_PX

    b.description = ("Generate maps (the paper's forests or a procedural family), start/goal "
                     "pairs, any-angle optimal paths and corridor masks into sharded .npz files. "
                     "Re-running the same command resumes.")
    b.add_argument("--out", required=True, type=Path, help="dataset folder")
    b.add_argument("--n-envs", required=True, type=int, help="number of environments")
    b.add_argument("--pairs", type=int, default=None,
                   help=f"start/goal pairs per environment ({PAIRS_PER_ENV})")
    b.add_argument("--family", choices=(FOREST, *FAMILIES), default=FOREST,
                   help=f"map family ({FOREST}: the paper's forests, by --density)")
    b.add_argument("--density", choices=("dense", "sparse"), default=None,
                   help="forest density (forests only; default: the split's, else dense)")
    seeds = b.add_mutually_exclusive_group()
    seeds.add_argument("--split", choices=("train", "val", "test-dense", "test-sparse"),
                       help="take environment seeds from this split's range")
    seeds.add_argument("--seed-offset", type=int, help="first environment seed (default 0)")
    b.add_argument("--workers", type=int, default=1, help="parallel processes (1)")
    b.add_argument("--shard", type=_shard_arg, default=(0, 1), metavar="I/N",
                   help="build only the shards with index %% N == I (spread one build over N machines)")
    b.add_argument("--envs-per-shard", type=int, default=None,
                   help=f"environments per shard file ({ENVS_PER_SHARD})")
    b.add_argument("--halfwidth", type=float, default=None,
                   help=f"corridor half-width in px ({CORRIDOR_HALFWIDTH_PX:g})")
    b.add_argument("--size", type=int, default=None, help=f"map side in px ({MAP_SIZE_PX})")
    b.add_argument("--no-progress", action="store_true", help="no progress bar")
    b.set_defaults(func=_build)


def show_arguments(s: argparse.ArgumentParser) -> None:
    """Options of ``cprpn show``."""
    s.description = ("Draw sample INDEX of a dataset folder (map, start, goal, path, corridor), "
                     "or a map file with an optional path and region.")
    s.add_argument("dataset", nargs="?", type=Path, help="dataset folder")
    s.add_argument("--index", type=int, default=0, help="sample index in the dataset (0)")
    s.add_argument("--map", type=Path, help="map file (any format cprpn loads) instead of a dataset")
    s.add_argument("--path", type=Path, help="path JSON: [[x, y], ...] or {\"path_px\": [...]} "
                                             "(what `cprpn plan` writes)")
    s.add_argument("--region", type=Path, help="region mask, same size as the map: .npy (bool; "
                                               "integers: nonzero; floats: >= 0.5) or an image "
                                               "(grey >= 128, white = region)")
    s.add_argument("--out", required=True, type=Path, help="picture to write (.png, .svg, .pdf)")
    s.add_argument("--title", help="title text")
    s.set_defaults(func=_show)


def _build(args) -> int:
    from cprpn.data.build import FOREST, build_dataset
    from cprpn.data.splits import check_split_capacity, get_split

    density = args.density
    if args.split:
        split = get_split(args.split)
        check_split_capacity(split.name, args.n_envs)
        offset = split.start
        if args.family == FOREST:  # a split's density is its forests'; families have none
            density = density or split.density
    else:
        offset = 0 if args.seed_offset is None else args.seed_offset
    rep = build_dataset(args.out, args.n_envs, pairs_per_env=args.pairs, family=args.family,
                        density=density, seed_offset=offset, workers=args.workers, shard=args.shard,
                        envs_per_shard=args.envs_per_shard, halfwidth_px=args.halfwidth,
                        size_px=args.size, progress=not args.no_progress)
    print(f"{rep.out_dir}: built {rep.shards_built} shard(s), skipped {rep.shards_skipped} complete; "
          f"{rep.samples} samples in {rep.seconds:.1f} s = {rep.samples_per_s:.1f} samples/s")
    return 0


def _load_path_json(p: Path):
    """(N, 2) float array of the path in a path JSON (a list, or what ``cprpn plan`` writes)."""
    import numpy as np

    try:
        data = json.loads(p.read_text())
    except (OSError, ValueError) as e:
        raise CprpnError(f"{p}: cannot read path JSON ({e})") from None
    if isinstance(data, dict):
        for key in ("path_px", "path"):
            if key in data:
                data = data[key]
                break
        else:
            raise CprpnError(f"{p}: JSON object has no 'path_px' or 'path' list")
    try:
        arr = np.asarray(data, dtype=float)
    except (TypeError, ValueError):
        raise CprpnError(f"{p}: path must be a list of [x, y] pairs") from None
    if arr.size and (arr.ndim != 2 or arr.shape[1] != 2):
        raise CprpnError(f"{p}: path must be a list of [x, y] pairs, got shape {arr.shape}")
    return arr.reshape(-1, 2)


def _show(args) -> int:
    from cprpn.cli import output_file
    from cprpn.viz import render

    output_file(args.out, "--out")
    if args.map is not None:
        if args.dataset is not None:
            raise ConfigError("give either a dataset folder or --map, not both")
        from cprpn.maps.io import load_map, load_region_mask
        grid = load_map(args.map)
        path = _load_path_json(args.path) if args.path else None
        region = load_region_mask(args.region, grid.shape) if args.region else None
        start = goal = None
        if path is not None and len(path):
            start, goal = path[0], path[-1]
        out = render(args.out, grid.free, region=region, path=path, start=start, goal=goal,
                     resolution=grid.resolution, title=args.title or args.map.name)
    else:
        if args.dataset is None:
            raise ConfigError("give a dataset folder or --map FILE")
        if args.path or args.region:
            raise ConfigError("--path and --region go with --map")
        from cprpn.data.store import CorridorDataset
        ds = CorridorDataset(args.dataset)
        if not 0 <= args.index < len(ds):
            raise DatasetError(f"{args.dataset}: index {args.index} out of range (0..{len(ds) - 1})")
        s = ds.get_sample(args.index)
        title = args.title or (f"env {s.env_seed}, sample {args.index}: any-angle "
                               f"{s.length_anyangle:.1f} px, 8-conn {s.length_8conn:.1f} px, "
                               f"corridor {int(s.mask.sum())} px")
        out = render(args.out, s.free, region=s.mask, path=s.path, start=s.start, goal=s.goal,
                     resolution=ds.params[0].get("resolution_m") if ds.params else None, title=title)
    print(out)
    return 0
