"""Dataset build throughput: samples/s with 1 and 2 workers, projected paper-sized build time.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_dataset.py [--envs 20] [--pairs 25]

Builds ``--envs`` environments of 480 x 480 px into a temporary folder once per worker count
(one shard per environment so two workers can share the work), and prints samples/s and the
projected wall time of the paper-sized build (2,500 environments x 25 pairs). It also prints
the median per-stage cost of one environment (map, inflation + labels, Theta*, A*, corridor).
Target on the 2-core machine: <= 45 min for the full build, i.e. >= 23 samples/s.
"""
from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")


def stage_costs(seeds: list[int], pairs: int, size: int) -> dict[str, float]:
    import numpy as np

    from cprpn.data.build import ROBOT_RADIUS_M, sample_pairs
    from cprpn.data.encoding import corridor_mask
    from cprpn.data.splits import PAIR_SALT
    from cprpn.maps.forest import random_forest
    from cprpn.search.anyangle import theta_star
    from cprpn.search.astar import astar
    from cprpn.search.connectivity import free_components

    t: dict[str, list[float]] = {k: [] for k in ("map", "inflate+labels", "theta_star", "astar", "corridor")}
    for seed in seeds:
        a = time.perf_counter()
        grid = random_forest(seed, size_px=size)
        b = time.perf_counter()
        free = grid.inflate(ROBOT_RADIUS_M).free
        labels = free_components(free)[0]
        c = time.perf_counter()
        t["map"].append(b - a)
        t["inflate+labels"].append(c - b)
        for s, g in sample_pairs(free, np.random.default_rng([seed, PAIR_SALT]), pairs, labels=labels):
            a = time.perf_counter()
            path = theta_star(free, s, g).path
            b = time.perf_counter()
            astar(free, s, g)
            c = time.perf_counter()
            corridor_mask(free, path, 10.0)
            d = time.perf_counter()
            t["theta_star"].append(b - a)
            t["astar"].append(c - b)
            t["corridor"].append(d - c)
    return {k: statistics.median(v) for k, v in t.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--envs", type=int, default=20)
    ap.add_argument("--pairs", type=int, default=25)
    ap.add_argument("--size", type=int, default=480)
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    args = ap.parse_args()

    from cprpn.data.build import build_dataset

    stage_costs([10_000], 2, args.size)  # warm the numba caches
    costs = stage_costs(list(range(10_001, 10_005)), args.pairs, args.size)
    print("median cost per stage (ms): " + ", ".join(f"{k} {v * 1e3:.1f}" for k, v in costs.items()))
    per_sample = costs["theta_star"] + costs["astar"] + costs["corridor"]
    print(f"  per sample {per_sample * 1e3:.1f} ms + per env {1e3 * (costs['map'] + costs['inflate+labels']):.1f} ms")
    full = 2500 * 25
    for w in args.workers:
        with tempfile.TemporaryDirectory() as d:
            rep = build_dataset(d, args.envs, pairs_per_env=args.pairs, workers=w, envs_per_shard=1,
                                size_px=args.size, progress=False, seed_offset=20_000)
        print(f"workers={w}: {rep.samples} samples in {rep.seconds:.1f} s = {rep.samples_per_s:.1f} samples/s"
              f" -> 2,500 x 25 = {full} samples in {full / rep.samples_per_s / 60:.1f} min")


if __name__ == "__main__":
    main()
