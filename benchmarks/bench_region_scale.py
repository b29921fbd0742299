"""Does the region planner's cost follow the region or the map? (issue 10, "cost ∝ region").

Large maps are made at the training obstacle scale by tiling 480 x 480 dense forests (so a
3840 px map has 64x the obstacles of a 480 px one, not 8x larger obstacles), inflated by the
robot radius (2 px). Start/goal pairs are about ``--dist`` px apart (default: 3/4 of the side);
the region is the Theta* path's ground-truth corridor (halfwidth 10 px) and, for the ladder,
the same corridor cut by a 28 px gap (bench_region.py's "gap"). Prints the median planner time
(the whole RegionPlanner stage, no network; wall and thread CPU time, which a busy machine
disturbs less) per size and region kind, and the stage medians (wall).

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_region_scale.py --sizes 480,3840 --pairs 3
"""
from __future__ import annotations

import argparse
import os
import time
from collections import defaultdict

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from cprpn.data.encoding import corridor_mask  # noqa: E402
from cprpn.maps.forest import MAP_SIZE_PX, RESOLUTION_M, random_forest  # noqa: E402
from cprpn.maps.grid import ROBOT_RADIUS_M, inflate_mask  # noqa: E402
from cprpn.planning.region import RegionPlanner  # noqa: E402
from cprpn.planning.validate import validate_path  # noqa: E402
from cprpn.search.anyangle import theta_star  # noqa: E402

ROBOT_RADIUS_PX = ROBOT_RADIUS_M / RESOLUTION_M  # the dataset's inflation (2 px)


def tiled_forest(size_px: int, seed0: int) -> np.ndarray:
    """Free mask of a size_px square made of 480 px dense forests (seeds seed0, seed0 + 1, ...)."""
    k = -(-size_px // MAP_SIZE_PX)
    occ = np.block([[random_forest(seed0 + i * k + j).occupied for j in range(k)] for i in range(k)])
    return ~inflate_mask(occ[:size_px, :size_px], ROBOT_RADIUS_PX)


def far_pairs(free: np.ndarray, n: int, dist: float, rng: np.random.Generator):
    """n (start, goal, Theta* result) triples about ``dist`` px apart (within 5 %), connected."""
    cells = np.argwhere(free)
    out = []
    while len(out) < n:
        (r0, c0), (r1, c1) = cells[rng.integers(len(cells), size=2)]
        if abs(np.hypot(r1 - r0, c1 - c0) - dist) > 0.05 * dist:
            continue
        s, g = (float(c0), float(r0)), (float(c1), float(r1))
        ref = theta_star(free, s, g)
        if ref.found:
            out.append((s, g, ref))
    return out


def gap(corridor: np.ndarray, path: np.ndarray) -> np.ndarray:
    """The corridor with a 28 px disk removed halfway along the path (forces the ladder)."""
    d = np.r_[0, np.cumsum(np.hypot(*np.diff(path, axis=0).T))]
    i = int(np.searchsorted(d, d[-1] / 2))
    cx, cy = path[min(i, len(path) - 1)]
    r0, r1 = max(int(cy) - 15, 0), min(int(cy) + 16, corridor.shape[0])
    c0, c1 = max(int(cx) - 15, 0), min(int(cx) + 16, corridor.shape[1])
    yy, xx = np.ogrid[r0:r1, c0:c1]
    out = corridor.copy()
    out[r0:r1, c0:c1] &= (xx - cx) ** 2 + (yy - cy) ** 2 > 14 ** 2
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", default="480,3840", help="comma-separated map sides in px")
    ap.add_argument("--pairs", type=int, default=3, help="start/goal pairs per size")
    ap.add_argument("--repeats", type=int, default=3, help="timed runs per query")
    ap.add_argument("--dist", type=float, default=0.75, help="start-goal distance, fraction of the side")
    ap.add_argument("--seed0", type=int, default=200_000, help="first forest seed (test-dense split)")
    args = ap.parse_args()
    planner = RegionPlanner()
    print(f"{'size':>6} {'kind':>5} {'region px':>10} {'wall ms':>8} {'cpu ms':>7} {'rungs':>8}  stage medians (ms)")
    for size in (int(s) for s in args.sizes.split(",")):
        free = tiled_forest(size, args.seed0)
        rng = np.random.default_rng(size)
        cases = [(s, g, ref, corridor_mask(free, ref.path, 10.0))
                 for s, g, ref in far_pairs(free, args.pairs, args.dist * size, rng)]
        s, g, _, corr = cases[0]
        planner.plan(free, s, g, corr)  # warm-up: numba caches, allocator
        for kind in ("gt", "gap"):
            total, cpu, rungs, px, stages = [], [], [], [], defaultdict(list)
            for s, g, ref, corr in cases:
                region = corr if kind == "gt" else gap(corr, ref.path)
                for _ in range(args.repeats):
                    t0, c0 = time.perf_counter(), time.thread_time()
                    res = planner.plan(free, s, g, region)
                    total.append(time.perf_counter() - t0)
                    cpu.append(time.thread_time() - c0)
                    for k, v in res.timings.items():
                        stages[k].append(v)
                rep = validate_path(free, res.path, s, g)
                if not rep.ok:
                    print(f"  INVALID {size} {kind} {s}->{g}: {rep.reason}")
                rungs.append(res.rung)
                px.append(int(region.sum()))
            st = ", ".join(f"{k} {np.median(v) * 1e3:.2f}" for k, v in stages.items()
                           if k != "total" and np.median(v) > 5e-5)
            print(f"{size:>6} {kind:>5} {int(np.median(px)):>10} {np.median(total) * 1e3:>8.2f} "
                  f"{np.median(cpu) * 1e3:>7.2f} "
                  f"{','.join(str(r) for r in rungs):>8}  {st}", flush=True)
    print(f"load average at the end: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")


if __name__ == "__main__":
    main()
