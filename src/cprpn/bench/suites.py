"""Benchmark problems: which maps, which start/goal pairs, and their exact reference lengths.

A :class:`BenchQuery` is everything a planner needs to be judged on one query, in plain JSON
(the planners' own query type is :class:`cprpn.planning.problem.Problem`, built from it per run):
where the map comes from (a forest seed or a file), how much it is inflated, start, goal, and the
references (any-angle = the length ratio's denominator; 8-connected optimum). Queries are
generated once, deterministically, and cached as ``problems.jsonl`` so that every worker, shard and
method sees exactly the same list.

The any-angle reference (:func:`cprpn.search.visibility.anyangle_reference`) is the exact optimum
(A* on the obstacle-corner visibility graph, within the ellipse Theta*'s path bounds, each
corner's edges found by a local visibility scan) unless it runs past its work budget or memory
guards; then the Lazy Theta* path, an upper bound, not the optimum (17 % longer on Moving AI's
random512-40-7, a third on 1-px mazes); ``ref_kind`` records which
(:data:`REF_EXACT` or :data:`REF_THETA`) and the report labels its ratios by it. Queries stored
before ``ref_kind`` existed used Theta* and read back as :data:`REF_THETA`.

Suites and their documented rules:

- ``dense`` / ``sparse``: held-out forest maps, environment seeds ``test-dense`` [200_000, ...)
  and ``test-sparse`` [300_000, ...) of :mod:`cprpn.data.splits` (disjoint from the training
  range [0, 100_000)). Environment ``k`` has seed ``split.start + k``; its pairs are the first
  ``pairs_per_map`` of the 25 pairs the dataset builder draws for that seed
  (:func:`cprpn.data.build.sample_pairs` with ``default_rng([seed, PAIR_SALT])``: free pixel
  centres, same component, at least a quarter of the longer map side apart), so the bench
  poses exactly the queries of a test set built with 25 pairs per environment. Robot radius
  0.1 m (2 px at 0.05 m).
- ``large``: forest maps at the training scale (``random_forest(..., keep_scale=True)``: the
  480 px obstacles and obstacle count per area, 0.05 m/px) of several sizes (default 1920, 3840
  and 7680 px; ``--sizes``), one suite ``large-SIZE`` per size, ``--large-n`` problems each
  (default :data:`LARGE_N`). Environment seeds start at :data:`LARGE_SEED_START` (in no split of
  :mod:`cprpn.data.splits`, so disjoint from training), one map per ``pairs_per_map`` problems.
  Pairs: free pixel centres drawn uniformly by coordinates (generator seeded by
  ``(env seed, size, PAIR_SALT)``), kept when both lie in one connected component at least half
  the map side apart (drawing by coordinates, not from a list of the ~40 M free cells, keeps the
  memory of a 7680 px map to its masks). The reference is any-angle only (exact where affordable,
  as above): an 8-connected A* on a 7680 px map costs ~2 GB and seconds, the pair rule already
  guarantees a path, and the 8-connected length (``grid_length``) is left empty.
- ``family-NAME`` (one per procedural family of :mod:`cprpn.maps.families`: ``family-indoor``,
  ``family-maze``, ...; ``families`` names them all): held-out generated maps of ``size_px``
  (default 480, like the forest suites' ``--size``) at 0.05 m/px, environment seeds of the
  ``test-dense`` split [200_000, ...), map ``generate(NAME, seed, (size, size))`` (through the
  dataset builder's :func:`cprpn.data.build.env_map`). The family's name is mixed into its
  random stream, so these maps share no stream with the dense forests of the same seeds, and
  a family's training data (built from the ``train`` split [0, 100_000)) never holds them.
  Pairs and references exactly as in the forest suites (the first ``pairs_per_map`` of the 25
  pairs the builder draws, A* + the any-angle reference), so the bench poses the queries of ``cprpn
  build-dataset --family NAME --split test-dense``. Robot radius 0.1 m (2 px).
- ``real`` (every map under the shared maps folder) and any ``--suite-dir`` folder: each ROS
  ``.yaml`` and Moving AI ``.map`` file, sorted by path. Per map, ``ceil(n / maps)`` seeded pairs
  (the same sampling rule, generator seeded by ``(bench seed, crc32 of the map's relative
  path)``: free pixel centres in one connected component, at least a quarter of the longer side
  of the free cells' bounding box apart; a map with too little room keeps fewer); where a ``.scen``
  file sits beside the map, also as many of its reachable rows, the centres of equal slices of its rows
  in file (bucket) order, and every unreachable row as a "no path expected" problem. ROS maps are
  inflated by 0.1 m (``0.1 / resolution`` px); Moving AI maps are not inflated (their own
  convention, which reproduces the ``.scen`` optimal lengths).
"""
from __future__ import annotations

import json
import math
import os
import zlib
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from cprpn.errors import ConfigError
from cprpn.fsutil import atomic_open
from cprpn.maps.families import FAMILIES
from cprpn.maps.grid import ROBOT_RADIUS_M  # the one default (0.1 m), owned by maps.grid
from cprpn.search.visibility import EXACT as REF_EXACT
from cprpn.search.visibility import REFERENCE_MAX_CORNERS
from cprpn.search.visibility import THETA as REF_THETA

FOREST_SUITES = {"dense": "test-dense", "sparse": "test-sparse"}
FAMILY_PREFIX = "family-"              # suite "family-NAME": held-out maps of family NAME
FAMILY_GROUP = "families"              # names every family suite
FAMILY_SPLIT = "test-dense"            # the family suites' environment seeds (training: "train")
FAMILY_SUITES = tuple(FAMILY_PREFIX + f for f in FAMILIES)
SUITE_NAMES = ("dense", "sparse", "real", "large", FAMILY_GROUP, *FAMILY_SUITES)
LARGE = "large"
LARGE_SIZES_PX = (1920, 3840, 7680)   # default map sides of the large suite
LARGE_QUICK_SIZES_PX = (256, 512)     # --quick
LARGE_N, LARGE_QUICK_N = 5, 1          # problems per size (--large-n)
LARGE_SEED_START = 400_000             # environment seeds of the large suite (no split holds them)
LARGE_MIN_SIDE_PX = 64
LARGE_MIN_DIST_FRAC = 0.5              # start and goal at least half the map side apart
LARGE_PAIR_DRAWS = 200_000             # candidate pairs drawn before giving up on a map
MAP_SUFFIXES = (".yaml", ".yml", ".map")
NO_PATH_EXPECTED = "no_path"
PATH_EXPECTED = "path"


@dataclass
class BenchQuery:
    """One benchmark query, as stored in problems.jsonl. Points are (x, y) pixels; lengths in
    pixels (None when unreachable)."""

    suite: str
    id: str
    source: dict                  # {"kind": "forest", "seed", "density", "size_px"},
    #                               {"kind": "family", "family", "seed", "size_px"} or {"kind": "file", "path"}
    inflation_px: float
    start: tuple[float, float]
    goal: tuple[float, float]
    expected: str = PATH_EXPECTED  # "path" or "no_path"
    ref_length: float | None = None   # any-angle reference length (see ref_kind)
    grid_length: float | None = None  # 8-connected optimum, no corner cutting
    ref_path: list | None = None      # the reference path (for the ground-truth corridor)
    meta: dict = field(default_factory=dict)
    ref_kind: str | None = None       # REF_EXACT (the optimum) or REF_THETA; None when unreachable

    @property
    def reachable(self) -> bool:
        return self.expected == PATH_EXPECTED

    @property
    def large(self) -> bool:
        """A large-suite problem: the bench stores no example region for it (a 7680 px region
        file, and a figure of it, would dwarf the whole report)."""
        return bool(self.source.get("keep_scale"))

    def to_json(self) -> str:
        d = asdict(self)
        d["start"], d["goal"] = list(self.start), list(self.goal)
        return json.dumps(d, sort_keys=True)

    @classmethod
    def from_dict(cls, d: dict) -> "BenchQuery":
        d = dict(d)
        d["start"], d["goal"] = tuple(map(float, d["start"])), tuple(map(float, d["goal"]))
        if "ref_kind" not in d:  # stored before the exact reference: it was Theta*
            d["ref_kind"] = REF_THETA if d.get("ref_length") is not None else None
        return cls(**d)


@dataclass(frozen=True)
class SuiteSpec:
    """How to build one suite; the whole spec is stored in bench.json so a resume can check it."""

    name: str
    kind: str                  # "forest", "large" (forest at the training scale), "family" or "dir"
    n: int
    seed: int = 0
    density: str | None = None  # forest and large only
    size_px: int = 480          # forest, large and family only
    pairs_per_map: int = 1      # forest, large and family only
    directory: str | None = None  # dir only
    max_side_px: int | None = None  # dir only: skip maps larger than this (quick mode)
    family: str | None = None   # family only: the maps.families name

    def to_dict(self) -> dict:
        d = asdict(self)
        if d["family"] is None:  # the other suites' specs stay as before (old folders resume)
            del d["family"]
        return d


def default_maps_dir() -> Path | None:
    """The shared real maps: $CPRPN_MAPS_DIR, else ``../shared/maps`` beside the repository,
    else the workspace's ``/work/shared/maps``."""
    env = os.environ.get("CPRPN_MAPS_DIR")
    if env:
        return Path(env)
    repo = Path(__file__).resolve().parents[3]
    for cand in (repo.parent / "shared" / "maps", repo / "maps", Path("/work/shared/maps")):
        if cand.is_dir():
            return cand
    return None


def suite_specs(names: list[str], n: int, *, quick: bool = False, seed: int = 0,
                size_px: int | None = None, pairs_per_map: int = 1,
                maps_dir: str | Path | None = None,
                suite_dirs: list[str | Path] = (), large_sizes: list[int] | None = None,
                large_n: int | None = None) -> list[SuiteSpec]:
    """Turn suite names (+ user folders) into specs; quick mode uses small forests and small maps.

    ``large`` becomes one spec per size of ``large_sizes`` (None: LARGE_SIZES_PX, quick
    LARGE_QUICK_SIZES_PX) with ``large_n`` problems each (None: LARGE_N, quick LARGE_QUICK_N).
    """
    if n < 1:
        raise ConfigError(f"--n must be at least 1, got {n}")
    size = int(size_px) if size_px else (128 if quick else 480)
    max_side = 200 if quick else None
    specs: list[SuiteSpec] = []
    for name in names:
        if name in FOREST_SUITES:
            specs.append(SuiteSpec(name, "forest", n, seed, density=name, size_px=size,
                                   pairs_per_map=max(1, int(pairs_per_map))))
        elif name == "real":
            d = Path(maps_dir) if maps_dir else default_maps_dir()
            if d is None or not d.is_dir():
                raise ConfigError("the 'real' suite needs the real maps folder: pass --maps-dir DIR "
                                  "or set CPRPN_MAPS_DIR")
            specs.append(SuiteSpec("real", "dir", n, seed, directory=str(d.resolve()), max_side_px=max_side))
        elif name == LARGE:
            specs += _large_specs(large_sizes, large_n, quick, seed, pairs_per_map)
        elif name == FAMILY_GROUP or name in FAMILY_SUITES:
            for suite in FAMILY_SUITES if name == FAMILY_GROUP else (name,):
                if not any(s.name == suite for s in specs):  # "families family-maze": once
                    specs.append(_family_spec(suite, n, seed, size, pairs_per_map))
        else:
            raise ConfigError(f"unknown suite {name!r}; choose from {', '.join(SUITE_NAMES)} "
                              "or add a folder with --suite-dir")
    for d in suite_dirs:
        p = Path(d)
        if not p.is_dir():
            raise ConfigError(f"--suite-dir {d}: not a folder")
        name = p.resolve().name or "maps"
        if any(s.name == name for s in specs):
            name = f"{name}-{len(specs)}"
        specs.append(SuiteSpec(name, "dir", n, seed, directory=str(p.resolve()), max_side_px=max_side))
    return specs


def _family_spec(suite: str, n: int, seed: int, size_px: int, pairs_per_map: int) -> SuiteSpec:
    from cprpn.maps.families import MIN_SIDE_PX

    if size_px < MIN_SIDE_PX:
        raise ConfigError(f"--size must be at least {MIN_SIDE_PX} px for the family suites, "
                          f"got {size_px}")
    return SuiteSpec(suite, "family", n, seed, size_px=size_px,
                     pairs_per_map=max(1, int(pairs_per_map)),
                     family=suite.removeprefix(FAMILY_PREFIX))


def _large_specs(sizes: list[int] | None, n: int | None, quick: bool, seed: int,
                 pairs_per_map: int) -> list[SuiteSpec]:
    sizes = list(sizes) if sizes else list(LARGE_QUICK_SIZES_PX if quick else LARGE_SIZES_PX)
    n = n if n is not None else (LARGE_QUICK_N if quick else LARGE_N)
    if n < 1:
        raise ConfigError(f"--large-n must be at least 1, got {n}")
    bad = [v for v in sizes if isinstance(v, bool) or not isinstance(v, int) or v < LARGE_MIN_SIDE_PX]
    if bad:
        raise ConfigError(f"--sizes must be integers of at least {LARGE_MIN_SIDE_PX} px, got {bad[0]!r}")
    if len(set(sizes)) != len(sizes):
        raise ConfigError("a size is listed twice in --sizes")
    return [SuiteSpec(f"{LARGE}-{v}", "large", n, seed, density="dense", size_px=int(v),
                      pairs_per_map=max(1, int(pairs_per_map))) for v in sizes]


# --------------------------------------------------------------------------------------------
# maps


# the maps problems are posed on, cached: cprpn.bench.problem_maps (re-exported here)
from cprpn.bench.problem_maps import (FREE_CACHE_BYTES, FREE_CACHE_ENTRIES, _FREE, _forest_grid,  # noqa: E402,F401
                                      _free_cached, problem_free, problem_resolution)


# --------------------------------------------------------------------------------------------
# references


def _references(free: np.ndarray, start, goal, *, grid: bool = True) -> dict:
    """The reference fields of one query: ``expected``, ``ref_length``, ``ref_kind``,
    ``grid_length`` (8-connected A*; None without ``grid``) and ``ref_path``."""
    from cprpn.search.astar import astar
    from cprpn.search.visibility import anyangle_reference

    none = {"expected": NO_PATH_EXPECTED, "ref_length": None, "ref_kind": None,
            "grid_length": None, "ref_path": None}
    glen = None
    if grid:
        res = astar(free, start, goal)
        if not res.found:
            return none
        glen = float(res.length)
    ref = anyangle_reference(free, start, goal, max_corners=REFERENCE_MAX_CORNERS)
    if not ref.result.found:
        if grid:  # cannot happen when A* found one; keep the problem honest anyway
            raise ConfigError(f"any-angle search found no path where A* did: {start} -> {goal}")
        return none
    # 7 decimals: an exact path's bends sit 1e-6 px off obstacle corners (4 would put them on)
    return {"expected": PATH_EXPECTED, "ref_length": ref.length, "ref_kind": ref.kind,
            "grid_length": glen, "ref_path": np.asarray(ref.result.path, dtype=float).round(7).tolist()}


def _anyangle_reference(free: np.ndarray, start, goal) -> dict:
    """The large suite's reference: any-angle only (see the module docstring)."""
    return _references(free, start, goal, grid=False)


def _problem(suite, pid, source, inflation_px, free, start, goal, meta,
             references=_references) -> BenchQuery:
    s = (float(start[0]), float(start[1]))
    g = (float(goal[0]), float(goal[1]))
    return BenchQuery(suite, pid, source, float(inflation_px), s, g, meta=meta,
                      **references(free, s, g))


def _pairs(free: np.ndarray, rng: np.random.Generator, n: int, draw: int | None = None,
           min_dist_px: float | None = None) -> list:
    """The first ``n`` of the ``draw`` (default n) pairs the dataset builder's rule gives."""
    from cprpn.data.build import sample_pairs

    out = sample_pairs(free, rng, max(n, draw or n), min_dist_px)[:n]
    return [(tuple(map(float, s)), tuple(map(float, g))) for s, g in out]


def _split_problems(spec: SuiteSpec, split_name: str, source_of,
                    meta: dict | None = None) -> list[BenchQuery]:
    """The forest and family suites' shared rule: environment ``k`` is seed ``split.start + k``
    and its pairs are the first ``pairs_per_map`` of the builder's draw; ``source_of(seed,
    split)`` returns the environment's map source and inflation (px)."""
    from cprpn.data.build import PAIRS_PER_ENV
    from cprpn.data.splits import PAIR_SALT, check_split_capacity, get_split

    split = get_split(split_name)
    n_maps = math.ceil(spec.n / spec.pairs_per_map)
    check_split_capacity(split.name, n_maps)
    problems: list[BenchQuery] = []
    for k in range(n_maps):
        seed = split.start + k
        source, inflation_px = source_of(seed, split)
        free = _free_cached(json.dumps(source, sort_keys=True), float(inflation_px))
        rng = np.random.default_rng([seed, PAIR_SALT])
        want = min(spec.pairs_per_map, spec.n - len(problems))
        for j, (s, g) in enumerate(_pairs(free, rng, want, PAIRS_PER_ENV)):  # the builder's draw
            problems.append(_problem(spec.name, f"{spec.name}/{seed}/{j}", source, inflation_px,
                                     free, s, g, {"env_seed": seed, "pair": j, "split": split.name,
                                                  **(meta or {})}))
    return problems


def _forest_problems(spec: SuiteSpec) -> list[BenchQuery]:
    def source_of(seed: int, split):
        grid = _forest_grid(seed, split.density, spec.size_px)
        return ({"kind": "forest", "seed": seed, "density": split.density, "size_px": spec.size_px},
                ROBOT_RADIUS_M / grid.resolution)

    return _split_problems(spec, FOREST_SUITES[spec.density], source_of)


def _family_problems(spec: SuiteSpec) -> list[BenchQuery]:
    from cprpn.maps.forest import RESOLUTION_M

    def source_of(seed: int, split):  # every family draws at the forests' 0.05 m/px
        return ({"kind": "family", "family": spec.family, "seed": seed, "size_px": spec.size_px},
                ROBOT_RADIUS_M / RESOLUTION_M)

    return _split_problems(spec, FAMILY_SPLIT, source_of, {"family": spec.family})


def _large_pairs(free: np.ndarray, rng: np.random.Generator, n: int, min_dist_px: float) -> list:
    """Up to ``n`` pairs of free pixel centres in one component, ``min_dist_px`` apart, drawn by
    coordinates (a batch of candidates at a time, so the result depends only on the generator)."""
    from cprpn.search.connectivity import free_components

    labels = free_components(free)[0]
    h, w = free.shape
    out: list = []
    drawn = 0
    while len(out) < n and drawn < LARGE_PAIR_DRAWS:
        m = 4 * max(n, 16)
        drawn += m
        r = rng.integers(0, h, size=(m, 2))
        c = rng.integers(0, w, size=(m, 2))
        la, lb = labels[r[:, 0], c[:, 0]], labels[r[:, 1], c[:, 1]]
        d2 = (r[:, 0] - r[:, 1]) ** 2 + (c[:, 0] - c[:, 1]) ** 2
        for j in np.nonzero((la > 0) & (la == lb) & (d2 >= min_dist_px ** 2))[0][: n - len(out)]:
            out.append(((float(c[j, 0]), float(r[j, 0])), (float(c[j, 1]), float(r[j, 1]))))
    return out


def _large_problems(spec: SuiteSpec) -> list[BenchQuery]:
    from cprpn.data.splits import PAIR_SALT, split_of_seed
    from cprpn.maps.forest import RESOLUTION_M

    inflation_px = ROBOT_RADIUS_M / RESOLUTION_M
    problems: list[BenchQuery] = []
    for k in range(math.ceil(spec.n / spec.pairs_per_map)):
        seed = LARGE_SEED_START + k
        if split_of_seed(seed) is not None:  # never a training (or other split's) environment
            raise ConfigError(f"large suite: seed {seed} lies in split {split_of_seed(seed)!r}; "
                              "ask for fewer maps")
        source = {"kind": "forest", "seed": seed, "density": spec.density, "size_px": spec.size_px,
                  "keep_scale": True}
        free = _free_cached(json.dumps(source, sort_keys=True), float(inflation_px))
        rng = np.random.default_rng([seed, spec.size_px, PAIR_SALT])
        want = min(spec.pairs_per_map, spec.n - len(problems))
        for j, (s, g) in enumerate(_large_pairs(free, rng, want, LARGE_MIN_DIST_FRAC * spec.size_px)):
            problems.append(_problem(spec.name, f"{spec.name}/{seed}/{j}", source, inflation_px, free,
                                     s, g, {"env_seed": seed, "pair": j, "size_px": spec.size_px,
                                            "rule": "large"}, references=_anyangle_reference))
    return problems


def _free_extent_quarter(free: np.ndarray) -> float:
    """A quarter of the longer side of the free cells' bounding box (real maps often hold a small
    mapped area inside a large unknown border, where a quarter of the map side cannot fit)."""
    rows, cols = np.nonzero(free)
    if len(rows) == 0:
        return 0.0
    return 0.25 * max(rows.max() - rows.min() + 1, cols.max() - cols.min() + 1)


def discover_maps(directory: str | Path, max_side_px: int | None = None) -> list[Path]:
    """Map files (ROS .yaml, Moving AI .map) under ``directory``, sorted; optionally small ones only."""
    root = Path(directory)
    files = sorted(p for p in root.rglob("*") if p.is_file() and p.suffix.lower() in MAP_SUFFIXES)
    if max_side_px is None:
        return files
    from cprpn.maps.io import load_map

    return [p for p in files if max(load_map(p).shape) <= max_side_px]


def _dir_problems(spec: SuiteSpec) -> list[BenchQuery]:
    from cprpn.maps.io import load_map, load_scen

    root = Path(spec.directory)
    files = discover_maps(root, spec.max_side_px)
    if not files:
        raise ConfigError(f"suite {spec.name!r}: no .yaml or .map files under {root}"
                          + (f" at most {spec.max_side_px} px on a side" if spec.max_side_px else ""))
    per_map = max(1, math.ceil(spec.n / len(files)))
    problems: list[BenchQuery] = []
    for path in files:
        rel = path.relative_to(root).as_posix()
        stem = rel.rsplit(".", 1)[0]
        grid = load_map(path)
        movingai = path.suffix.lower() == ".map"
        inflation_px = 0.0 if movingai else ROBOT_RADIUS_M / grid.resolution
        source = {"kind": "file", "path": str(path.resolve())}
        free = _free_cached(json.dumps(source, sort_keys=True), float(inflation_px))
        base = {"map": rel, "resolution_m": grid.resolution}
        rng = np.random.default_rng([spec.seed, zlib.crc32(rel.encode())])
        for j, (s, g) in enumerate(_pairs(free, rng, per_map, min_dist_px=_free_extent_quarter(free))):
            problems.append(_problem(spec.name, f"{spec.name}/{stem}/p{j}", source, inflation_px,
                                     free, s, g, {**base, "rule": "seeded"}))
        scen = path.with_name(path.name + ".scen")
        if scen.is_file():
            rows = list(load_scen(scen))
            reach = [i for i, r in enumerate(rows) if r.reachable]
            unreach = [i for i, r in enumerate(rows) if not r.reachable]
            k = min(per_map, len(reach))  # the centres of k equal slices of the file's rows
            take = sorted(set(((np.arange(k) + 0.5) * len(reach) / k).astype(int)))
            for i in [reach[t] for t in take] + unreach:
                r = rows[i]
                p = _problem(spec.name, f"{spec.name}/{stem}/scen{i}", source, inflation_px, free,
                             r.start, r.goal, {**base, "rule": "scen", "scen_row": i,
                                               "scen_length": None if not r.reachable else float(r.optimal_length)})
                if p.reachable != bool(r.reachable):
                    raise ConfigError(f"{scen}: row {i} says reachable={r.reachable} but A* disagrees")
                problems.append(p)
    return problems


def build_problems(specs: list[SuiteSpec]) -> list[BenchQuery]:
    """Every problem of every suite, in a fixed order (deterministic for a given spec list)."""
    out: list[BenchQuery] = []
    for spec in specs:
        build = {"forest": _forest_problems, "large": _large_problems,
                 "family": _family_problems}.get(spec.kind, _dir_problems)
        out.extend(build(spec))
    ids = [p.id for p in out]
    if len(set(ids)) != len(ids):
        raise ConfigError("two suites produced the same problem id; rename one --suite-dir folder")
    return out


def write_problems(path: Path, problems: list[BenchQuery]) -> None:
    """Write problems.jsonl atomically."""
    with atomic_open(path, "w") as f:
        for p in problems:
            f.write(p.to_json() + "\n")


def read_problems(path: Path) -> list[BenchQuery]:
    with open(path) as f:
        return [BenchQuery.from_dict(json.loads(line)) for line in f if line.strip()]
