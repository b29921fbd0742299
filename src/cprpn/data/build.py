"""Ground-truth dataset build: maps (forests or a procedural family), start/goal pairs, optimal
paths, corridors.

For each environment seed (see data.splits):
1. map: ``random_forest(seed, density, size_px, 0.05 m/px)`` (``family="forest"``, the default),
   or ``maps.families.generate(family, seed, (size_px, size_px))`` for a procedural family (the
   family is mixed into its random stream, so one seed range serves every family); inflated by
   the robot radius (``maps.grid.ROBOT_RADIUS_M``, 2 px); the inflated map is the planning map
   and the network's input.
2. pairs: start and goal uniform over free pixels (pixel centres), accepted when the goal is
   reachable from the start and at least ``min_dist_px`` away (default a quarter of the longer
   map side, 120 px at 480: MPT has no minimum and its trivial near pairs teach nothing). Pairs
   come from ``np.random.default_rng([env_seed, PAIR_SALT])``, so they are fixed by the seed.
   Reachability is pre-filtered with 4-connected component labels, which is exact for the
   8-connected no-corner-cutting rule (a diagonal step needs both orthogonal neighbours free, so
   it can always be replaced by two orthogonal steps) and for supercover any-angle segments, and
   then confirmed by both planners' ``found`` flags. After a bounded number of draws an
   environment keeps fewer pairs rather than hang (recorded in the shard statistics).
3. per pair: any-angle path by Theta* (``search.anyangle.theta_star``) and its length, the
   8-connected optimal length by A* (``search.astar.astar``), and the corridor mask
   (``encoding.corridor_mask``: free pixels within ``halfwidth_px`` of the any-angle path, the
   part connected to the path).

Shards of ``envs_per_shard`` consecutive environments are written as data.store describes; shard
K holds environments ``[K * envs_per_shard, (K + 1) * envs_per_shard)`` of the build, so
``shard=(i, n)`` builds the shards with ``K % n == i`` and n machines can share one build. A
re-run resumes: complete shards (listed in the manifest, sha256 matching) are skipped; a folder
built with other parameters is refused.

``workers > 1`` runs shards in "spawn" worker processes, which import the caller's ``__main__``
module again: a script must call :func:`build_dataset` under ``if __name__ == "__main__":``.
Without that guard each worker would run the script (and start its own workers) again, forever;
the workers detect it, exit at once, and the parent raises ConfigError saying so.
"""
from __future__ import annotations

import math
import os
import sys
import time
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from cprpn.data.encoding import CORRIDOR_HALFWIDTH_PX, corridor_mask
from cprpn.data.splits import PAIR_SALT
from cprpn.data.shards import (FORMAT_NAME, FORMAT_VERSION, EnvRecord, Sample, file_sha256,
                              manifest_lock, read_manifest, shard_name, write_manifest, write_shard)
from cprpn.errors import ConfigError, CprpnError, DatasetError
from cprpn.maps.forest import MAP_SIZE_PX, RESOLUTION_M  # 480 px at 0.05 m/px
from cprpn.maps.grid import ROBOT_RADIUS_M, OccupancyGrid
from cprpn.search.connectivity import free_components  # 4-connected labels, exact for our moves

MIN_DIST_FRACTION = 0.25  # default minimum start-goal distance, as a fraction of max(H, W)
PAIR_DRAW_ROUNDS = 50    # candidate draws per pair requested before an env settles for fewer
PAIRS_PER_ENV = 25       # start/goal pairs per environment (the paper's 2,500 envs x 25 pairs)
ENVS_PER_SHARD = 20      # environments per shard file (about 0.5 MB)
FOREST = "forest"        # the paper's forests (by density); any other family is maps.families'

Pair = tuple[tuple[float, float], tuple[float, float]]


def default_min_dist(shape: tuple[int, int]) -> float:
    """Default minimum Euclidean start-goal distance in px: a quarter of the longer side."""
    return MIN_DIST_FRACTION * max(shape)


def sample_pairs(free: np.ndarray, rng: np.random.Generator, n: int,
                 min_dist_px: float | None = None, labels: np.ndarray | None = None) -> list[Pair]:
    """Up to ``n`` (start, goal) pairs of free pixel centres, connected, >= ``min_dist_px`` apart.

    Draws candidates in vectorised batches from ``rng`` (deterministic for a given generator
    state); gives up after ``PAIR_DRAW_ROUNDS * n`` candidates and returns what it has.
    """
    free = np.asarray(free, dtype=bool)
    if n <= 0:
        return []
    if labels is None:
        labels = free_components(free)[0]
    if min_dist_px is None:
        min_dist_px = default_min_dist(free.shape)
    rows, cols = np.nonzero(free)
    if len(rows) < 2:
        return []
    lab = labels[rows, cols]
    out: list[Pair] = []
    budget = PAIR_DRAW_ROUNDS * n
    batch = max(4 * n, 64)
    while len(out) < n and budget > 0:
        m = min(batch, budget)
        budget -= m
        idx = rng.integers(len(rows), size=(m, 2))
        a, b = idx[:, 0], idx[:, 1]
        d2 = (rows[a] - rows[b]) ** 2 + (cols[a] - cols[b]) ** 2
        ok = np.nonzero((lab[a] == lab[b]) & (d2 >= min_dist_px ** 2))[0]
        for j in ok[: n - len(out)]:
            out.append(((float(cols[a[j]]), float(rows[a[j]])), (float(cols[b[j]]), float(rows[b[j]]))))
    return out


def _check_family(family: str, density: str | None) -> str | None:
    """The density a build of ``family`` uses: the given one (default dense) for forests, None
    for the procedural families, which have no density (giving one is a ConfigError)."""
    from cprpn.maps.families import FAMILIES

    if family == FOREST:
        return "dense" if density is None else density
    if family not in FAMILIES:
        raise ConfigError(f"unknown map family {family!r}; choose from "
                          f"{', '.join([FOREST, *FAMILIES])}")
    if density is not None:
        raise ConfigError(f"density {density!r} applies to forests only, not to family {family!r}")
    return None


def env_map(env_seed: int, family: str = FOREST, density: str | None = None,
            size_px: int = MAP_SIZE_PX) -> OccupancyGrid:
    """The map (not inflated) of environment ``env_seed`` in ``family``."""
    density = _check_family(family, density)
    if family == FOREST:
        from cprpn.maps.forest import random_forest
        return random_forest(int(env_seed), density=density, size_px=size_px,
                             resolution=RESOLUTION_M)
    from cprpn.maps.families import generate
    return generate(family, int(env_seed), (size_px, size_px))


def make_env(env_seed: int, density: str | None = None, pairs: int = PAIRS_PER_ENV,
             halfwidth_px: float | None = None, size_px: int = MAP_SIZE_PX,
             min_dist_px: float | None = None, family: str = FOREST) -> tuple[EnvRecord, dict]:
    """Generate environment ``env_seed`` and its samples; also return per-env statistics
    (``halfwidth_px`` None: the corridor default, ``encoding.CORRIDOR_HALFWIDTH_PX``; ``density``
    None: dense for forests, none for the other families)."""
    from cprpn.search.anyangle import theta_star
    from cprpn.search.astar import astar
    from cprpn.search.geometry import path_collision_free, polyline_length

    grid = env_map(env_seed, family, density, size_px)
    occupied = grid.occupied
    free = grid.inflate(ROBOT_RADIUS_M).free
    labels = free_components(free)[0]
    rng = np.random.default_rng([int(env_seed), PAIR_SALT])
    stats = {"planner_failures": 0, "anyangle_longer_than_8conn": 0, "pairs_short": 0}
    samples: list[Sample] = []
    for _ in range(3):  # top up when a planner rejects a pair (should not happen)
        need = pairs - len(samples)
        if need <= 0:
            break
        for start, goal in sample_pairs(free, rng, need, min_dist_px, labels=labels):
            aa = theta_star(free, start, goal)
            g8 = astar(free, start, goal)
            if not (aa.found and g8.found):
                stats["planner_failures"] += 1
                continue
            path = np.asarray(aa.path, dtype=np.float64).reshape(-1, 2)
            if not path_collision_free(free, path):
                raise CprpnError(f"env {env_seed}: any-angle ground-truth path {start}->{goal} "
                                 "collides with the map (planner bug)")
            length_aa = float(polyline_length(path))
            length_8 = float(g8.length)
            if length_aa > length_8 + 1e-6:
                stats["anyangle_longer_than_8conn"] += 1
            samples.append(Sample(
                free=free, start=np.array(start), goal=np.array(goal), path=path,
                mask=corridor_mask(free, path, halfwidth_px), length_anyangle=length_aa,
                length_8conn=length_8, env_seed=int(env_seed)))
    stats["pairs_short"] = pairs - len(samples)
    return EnvRecord(int(env_seed), occupied, free, samples), stats


def make_env_samples(env_seed: int, density: str | None = None, pairs: int = PAIRS_PER_ENV,
                     halfwidth: float | None = None, size_px: int = MAP_SIZE_PX,
                     min_dist_px: float | None = None, family: str = FOREST) -> list[Sample]:
    """Ground-truth samples of environment ``env_seed`` (see module docstring)."""
    return make_env(env_seed, density, pairs, halfwidth, size_px, min_dist_px, family)[0].samples


# ---------------------------------------------------------------------------------- the build

@dataclass
class BuildReport:
    """Outcome of :func:`build_dataset`; rates count only shards built by this call."""

    out_dir: str
    n_envs: int
    n_shards: int          # shards this call was responsible for (``shard`` selection)
    shards_built: int
    shards_skipped: int    # already complete (resume)
    samples: int           # samples in shards built now
    seconds: float
    samples_per_s: float


def _generator_versions(family: str = FOREST) -> dict:
    import cprpn
    from cprpn.maps import forest
    versions = {"cprpn": cprpn.__version__, "numpy": np.__version__}
    versions["forest"] = int(getattr(forest, "FOREST_VERSION", 0))
    if family != FOREST:
        from cprpn.maps.families import FAMILIES_VERSION
        versions["families"] = FAMILIES_VERSION
    return versions


def _build_params(n_envs: int, pairs_per_env: int, density: str | None, seed_offset: int,
                  envs_per_shard: int, halfwidth_px: float, size_px: int,
                  min_dist_px: float | None, family: str = FOREST) -> dict:
    # A forest build has no "family" key, so folders built before the families resume as before.
    extra = {} if family == FOREST else {"family": str(family)}
    return extra | {
        "n_envs": int(n_envs), "pairs_per_env": int(pairs_per_env),
        "density": None if density is None else str(density),
        "seed_offset": int(seed_offset), "envs_per_shard": int(envs_per_shard),
        "halfwidth_px": float(halfwidth_px), "size_px": int(size_px),
        "resolution_m": RESOLUTION_M, "robot_radius_m": ROBOT_RADIUS_M,
        "min_dist_px": float(default_min_dist((size_px, size_px)) if min_dist_px is None else min_dist_px),
        "corridor": "anyangle-supercover-euclidean-connected",
        "pair_salt": PAIR_SALT,
    }


def _build_shard(out_dir: str, index: int, params: dict, versions: dict) -> dict:
    """Build and write shard ``index``; return its manifest entry (runs in a pool worker)."""
    t0 = time.perf_counter()
    first = index * params["envs_per_shard"]
    last = min(first + params["envs_per_shard"], params["n_envs"])
    seeds = [params["seed_offset"] + k for k in range(first, last)]
    envs, totals = [], {}
    for seed in seeds:
        env, st = make_env(seed, params["density"], params["pairs_per_env"], params["halfwidth_px"],
                           params["size_px"], params["min_dist_px"], params.get("family", FOREST))
        envs.append(env)
        for k, v in st.items():
            totals[k] = totals.get(k, 0) + v
    n = sum(len(e.samples) for e in envs)
    totals["seconds"] = round(time.perf_counter() - t0, 3)
    meta = {
        "format": FORMAT_NAME, "format_version": FORMAT_VERSION, "versions": versions,
        "params": params, "shard_index": index, "env_range": [first, last], "env_seeds": seeds,
        "shape": [params["size_px"], params["size_px"]], "samples": n, "stats": totals,
        "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
    }
    path = Path(out_dir) / shard_name(index)
    sha = write_shard(path, envs, meta)
    return {"index": index, "name": path.name, "sha256": sha, "samples": n,
            "env_range": [first, last], "seconds": totals["seconds"]}


def _worker_init() -> None:
    import cv2
    cv2.setNumThreads(1)


def _run_shard(task: tuple) -> dict:
    return _build_shard(*task)


_UNGUARDED_MESSAGE = (
    "build_dataset(workers > 1) was called from a script without an 'if __name__ == \"__main__\":' "
    "guard: each worker process imports the script again and would build again, forever. Put "
    "the call under that guard, or use workers=1")


def _main_is_script() -> bool:
    """True when ``__main__`` is a file that worker processes would import again."""
    main = sys.modules.get("__main__")
    return getattr(main, "__file__", None) is not None


def _refuse_unguarded_reimport() -> None:
    """In a spawn worker that is importing the parent's ``__main__`` (an unguarded script calling
    build_dataset again), exit quietly; the parent sees the worker die and explains."""
    import multiprocessing as mp

    # ``_inheriting`` is what multiprocessing itself checks ("An attempt has been made to start a
    # new process before the current process has finished its bootstrapping phase"): True while
    # a spawn/forkserver child is still unpickling its parent's state, __main__ included.
    if getattr(mp.current_process(), "_inheriting", False):
        raise SystemExit(1)


def _parse_shard(shard) -> tuple[int, int]:
    try:
        i, n = (int(v) for v in shard)
    except (TypeError, ValueError):
        raise ConfigError(f"shard must be (i, n) integers, got {shard!r}") from None
    if n < 1 or not 0 <= i < n:
        raise ConfigError(f"shard i/n needs 0 <= i < n, got {i}/{n}")
    return i, n


def _open_manifest(out: Path, params: dict, versions: dict) -> dict:
    with manifest_lock(out):
        man = read_manifest(out)
        if man is None:
            if any(out.glob("shard-*.npz")):
                raise DatasetError(f"{out}: holds shard files but no manifest; use an empty folder")
            man = {"format": FORMAT_NAME, "format_version": FORMAT_VERSION, "params": params,
                   "versions": versions, "shards": {},
                   "created": datetime.now(timezone.utc).isoformat(timespec="seconds")}
            write_manifest(out, man)
        elif man["params"] != params:
            diff = sorted(k for k in set(params) | set(man["params"])
                          if params.get(k) != man["params"].get(k))
            detail = ", ".join(f"{k}: folder {man['params'].get(k)!r} vs requested {params.get(k)!r}"
                               for k in diff)
            raise DatasetError(f"{out}: was built with different parameters ({detail}); "
                               "use another folder or the same parameters")
    return man


def _record_shard(out: Path, entry: dict) -> None:
    with manifest_lock(out):
        man = read_manifest(out)
        man["shards"][entry["name"]] = {k: entry[k] for k in ("sha256", "samples", "env_range")}
        write_manifest(out, man)


def _is_complete(out: Path, man: dict, index: int) -> bool:
    entry = man["shards"].get(shard_name(index))
    p = out / shard_name(index)
    return entry is not None and p.is_file() and file_sha256(p) == entry["sha256"]


def build_dataset(out_dir: str | os.PathLike, n_envs: int, pairs_per_env: int | None = None,
                  density: str | None = None, seed_offset: int = 0, workers: int = 1,
                  shard: tuple[int, int] = (0, 1), envs_per_shard: int | None = None,
                  halfwidth_px: float | None = None, size_px: int | None = None,
                  progress: bool = True, min_dist_px: float | None = None,
                  family: str = FOREST) -> BuildReport:
    """Build (or resume) the dataset in ``out_dir``; see the module docstring.

    None means the default: ``PAIRS_PER_ENV`` pairs, ``ENVS_PER_SHARD`` environments per shard,
    the corridor half-width ``encoding.CORRIDOR_HALFWIDTH_PX``, the forest size ``MAP_SIZE_PX``,
    dense forests. ``family`` is "forest" (by ``density``) or a ``maps.families`` family.
    """
    density = _check_family(family, density)
    pairs_per_env = PAIRS_PER_ENV if pairs_per_env is None else pairs_per_env
    envs_per_shard = ENVS_PER_SHARD if envs_per_shard is None else envs_per_shard
    halfwidth_px = CORRIDOR_HALFWIDTH_PX if halfwidth_px is None else halfwidth_px
    size_px = MAP_SIZE_PX if size_px is None else size_px
    if isinstance(workers, int) and workers > 1:
        _refuse_unguarded_reimport()
    for name, v, lo in (("n_envs", n_envs, 1), ("pairs_per_env", pairs_per_env, 1),
                        ("envs_per_shard", envs_per_shard, 1), ("workers", workers, 1),
                        ("size_px", size_px, 8), ("seed_offset", seed_offset, 0)):
        if int(v) != v or v < lo:
            raise ConfigError(f"{name} must be an integer >= {lo}, got {v!r}")
    if not (math.isfinite(halfwidth_px) and halfwidth_px >= 0):
        raise ConfigError(f"halfwidth must be >= 0 px, got {halfwidth_px!r}")
    if family != FOREST:
        from cprpn.maps.families import MIN_SIDE_PX
        if size_px < MIN_SIDE_PX:
            raise ConfigError(f"size_px must be >= {MIN_SIDE_PX} for family {family!r}, "
                              f"got {size_px!r}")
    i, n = _parse_shard(shard)
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"{out}: exists and is not a folder; the dataset goes into a folder")
    params = _build_params(n_envs, pairs_per_env, density, seed_offset, envs_per_shard,
                           halfwidth_px, size_px, min_dist_px, family)
    versions = _generator_versions(family)
    out.mkdir(parents=True, exist_ok=True)
    man = _open_manifest(out, params, versions)

    n_shards = math.ceil(n_envs / envs_per_shard)
    mine = [k for k in range(n_shards) if k % n == i]
    todo = [k for k in mine if not _is_complete(out, man, k)]
    for k in todo:  # left by an interrupted run
        (out / (shard_name(k) + ".tmp")).unlink(missing_ok=True)
    env_count = {k: min((k + 1) * envs_per_shard, n_envs) - k * envs_per_shard for k in todo}

    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=sum(env_count.values()), unit="env", desc=f"build {out.name}",
                   dynamic_ncols=True)
    t0 = time.perf_counter()
    samples = 0
    tasks = [(str(out), k, params, versions) for k in todo]
    try:
        if workers == 1 or len(tasks) <= 1:
            results = map(_run_shard, tasks)
            pool = None
        else:
            import multiprocessing as mp
            from concurrent.futures import ProcessPoolExecutor, as_completed

            # an executor, not mp.Pool: a worker that dies (e.g. in an unguarded script, see
            # the module docstring) breaks it with an error instead of being restarted forever
            pool = ProcessPoolExecutor(min(workers, len(tasks)), mp_context=mp.get_context("spawn"),
                                       initializer=_worker_init)
            results = (f.result() for f in as_completed([pool.submit(_run_shard, t) for t in tasks]))
        try:
            for entry in results:
                _record_shard(out, entry)
                samples += entry["samples"]
                if bar is not None:
                    bar.update(env_count[entry["index"]])
                    bar.set_postfix(samples=samples)
        except BrokenProcessPool:
            raise ConfigError(_UNGUARDED_MESSAGE if _main_is_script() else
                              "a dataset worker process died (out of memory?); rerun to resume, "
                              "or use workers=1") from None
        finally:
            if pool is not None:
                pool.shutdown(wait=True, cancel_futures=True)
    finally:
        if bar is not None:
            bar.close()
    seconds = time.perf_counter() - t0
    return BuildReport(str(out), int(n_envs), len(mine), len(todo), len(mine) - len(todo), samples,
                       seconds, samples / seconds if seconds > 0 else 0.0)


def dataset_summary(root: str | os.PathLike) -> dict:
    """Parameters, shard count and sample count of a dataset folder (from its manifest)."""
    man = read_manifest(root)
    if man is None:
        raise DatasetError(f"{root}: no manifest")
    return {"params": man["params"], "shards": len(man["shards"]),
            "samples": sum(int(e["samples"]) for e in man["shards"].values()),
            "expected_shards": math.ceil(man["params"]["n_envs"] / man["params"]["envs_per_shard"])}


__all__ = ["BuildReport", "build_dataset", "env_map", "make_env", "make_env_samples",
           "sample_pairs", "default_min_dist", "dataset_summary"]
