"""The default planner against the two it chooses between: ``auto`` vs ``cprpn`` and ``astar``.

Per suite (dense and sparse 480² forests, dense forests of larger sides at the 480² obstacle
scale, the real maps in ../shared/maps) it poses far-apart start/goal connected pairs (the dataset's sampler),
warms every planner up on the suite's first map, and times one ``solve`` of each planner per
query, interleaved. Prints per suite the medians, ``auto``'s median ratio to the faster of the
two on the same query (the target: <= 1.2), the ratio of medians, how often ``auto`` chose A*,
and the length ratio of ``auto``'s paths to ``cprpn``'s.

    OMP_NUM_THREADS=1 python benchmarks/bench_default.py [--sizes 480 1920 3840] [--queries 8]
        [--maps ../shared/maps] [--json out/bench-default.json]
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from cprpn.data.build import sample_pairs  # noqa: E402
from cprpn.maps.forest import random_forest  # noqa: E402
from cprpn.maps.io import load_map  # noqa: E402
from cprpn.planning.problem import Problem  # noqa: E402
from cprpn.planning.registry import get_planner  # noqa: E402

PLANNERS = ("auto", "cprpn", "astar")
MAP_SUFFIXES = (".map", ".yaml")


def far_pairs(free: np.ndarray, n: int, rng: np.random.Generator,
              min_share: float = 0.4) -> list[tuple[tuple[float, float], tuple[float, float]]]:
    """Up to ``n`` connected start/goal pairs at least ``min_share`` of the map's smaller side
    apart: the dataset's pair sampler (:func:`cprpn.data.build.sample_pairs`), as (x, y) floats."""
    pairs = sample_pairs(free, rng, n, min_share * min(free.shape))
    return [(tuple(map(float, s)), tuple(map(float, g))) for s, g in pairs]


def suites(sizes: list[int], queries: int, maps: Path | None, seed: int):
    """(suite name, [(free mask, start, goal)]) for every suite."""
    rng = np.random.default_rng(seed)
    for density in ("dense", "sparse"):
        qs = []
        for k in range(queries):  # one map per query, as Table I
            free = random_forest(seed + k, density, size_px=480).inflate().free
            qs += [(free, s, g) for s, g in far_pairs(free, 1, rng)]
        yield f"forest-{density}-480", qs
    for size in sizes:
        if size == 480:
            continue
        free = random_forest(seed, "dense", size_px=size, keep_scale=True).inflate().free
        yield f"large-{size}", [(free, s, g) for s, g in far_pairs(free, queries, rng)]
    if maps is not None and maps.is_dir():
        qs = []
        for path in sorted(p for p in maps.rglob("*") if p.suffix in MAP_SUFFIXES):
            try:
                grid = load_map(path)
            except Exception:  # not a map file (a scenario's YAML, ...)
                continue
            free = grid.free if path.suffix == ".map" else grid.inflate().free
            qs += [(free, s, g) for s, g in far_pairs(free, 2, rng)]
        yield "real", qs


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="*", default=[1920, 3840])
    ap.add_argument("--queries", type=int, default=8)
    ap.add_argument("--maps", type=Path, default=Path(__file__).resolve().parents[2] / "shared" / "maps")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    planners = {name: get_planner(name) for name in PLANNERS}
    rows, report = [], {}
    for suite, qs in suites(args.sizes, args.queries, args.maps, args.seed):
        if not qs:
            continue
        free, s, g = qs[0]
        for p in planners.values():  # one-time costs (and auto's calibration) before the clock
            p.solve(Problem(free, s, g))
        times = {name: [] for name in PLANNERS}
        lengths = {name: [] for name in PLANNERS}
        chose = []
        for free, s, g in qs:
            for name, p in planners.items():
                t = time.perf_counter()
                r = p.solve(Problem(free, s, g))
                times[name].append(time.perf_counter() - t)
                lengths[name].append(r.length_px if r.success else float("nan"))
                if name == "auto":
                    chose.append(r.info.get("auto", {}).get("chose", "?"))
        best = [min(c, a) for c, a in zip(times["cprpn"], times["astar"])]
        per_query = statistics.median(t / b for t, b in zip(times["auto"], best))
        med = {name: 1e3 * statistics.median(v) for name, v in times.items()}
        of_medians = med["auto"] / min(med["cprpn"], med["astar"])
        length = statistics.median(a / c for a, c in zip(lengths["auto"], lengths["cprpn"])
                                   if np.isfinite(a) and np.isfinite(c))
        share = sum(c == "astar" for c in chose) / len(chose)
        rows.append((suite, len(qs), med["auto"], med["cprpn"], med["astar"], per_query, of_medians,
                     share, length))
        report[suite] = {"n": len(qs), "median_ms": med, "auto_vs_faster_per_query": per_query,
                         "auto_vs_faster_of_medians": of_medians, "chose_astar": share,
                         "length_auto_vs_cprpn": length, "chose": chose}
        print(f"{suite}: done ({len(qs)} queries)", flush=True)
    print("\n| suite | n | auto ms | cprpn ms | astar ms | auto / faster (per query) | "
          "auto / faster (medians) | chose astar | length auto / cprpn |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r[0]} | {r[1]} | {r[2]:.1f} | {r[3]:.1f} | {r[4]:.1f} | {r[5]:.2f} | {r[6]:.2f} | "
              f"{100 * r[7]:.0f} % | {r[8]:.3f} |")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
