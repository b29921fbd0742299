"""Speed of the exact planners on dense 480 x 480 random forests (DESIGN §3, §7).

Prints, per map, the median wall time and median CPU time (process_time, which excludes time
the process waits for a core on a shared machine) of A*, Lazy Theta* and a full-map distance
field, after one warm-up call; then the medians over all problems.

    .venv/bin/python benchmarks/bench_search.py [--maps 5] [--pairs 4] [--repeats 5]
"""
from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from cprpn.search import astar, distance_field, reachable, theta_star  # noqa: E402


def forest_free(seed: int) -> np.ndarray:
    """Free mask of a dense forest inflated by the robot radius (2 px)."""
    try:
        from cprpn.maps.forest import random_forest
        return random_forest(seed, density="dense").inflate().free
    except ImportError:  # generator not there: the same recipe, drawn inline
        import cv2

        from cprpn.maps.grid import inflate_mask
        rng = np.random.default_rng(seed)
        occ = np.zeros((480, 480), np.uint8)
        for cx, cy in rng.uniform(10, 470, size=(70, 2)):
            cv2.circle(occ, (int(round(cx)), int(round(cy))), 15, 1, -1)
        for cx, cy, a in zip(*rng.uniform(10, 470, size=(2, 30)), rng.uniform(0, 90, 30)):
            box = cv2.boxPoints(((cx, cy), (30, 30), a))
            cv2.fillPoly(occ, [np.round(box).astype(np.int32)], 1)
        return ~inflate_mask(occ.astype(bool), 2)


def pairs_on(free: np.ndarray, n: int, rng: np.random.Generator, dist: float = 400.0):
    """n connected start/goal pairs about ``dist`` px apart (within 5 %)."""
    cells = np.argwhere(free)
    out = []
    while len(out) < n:
        (r0, c0), (r1, c1) = cells[rng.integers(len(cells), size=2)]
        s, g = (float(c0), float(r0)), (float(c1), float(r1))
        if abs(np.hypot(r1 - r0, c1 - c0) - dist) < 0.05 * dist and reachable(free, s, g):
            out.append((s, g))
    return out


def timed(fn, repeats: int) -> tuple[float, float]:
    """Median (wall, cpu) seconds of ``repeats`` calls."""
    wall, cpu = [], []
    for _ in range(repeats):
        w0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - w0)
        cpu.append(time.process_time() - c0)
    return float(np.median(wall)), float(np.median(cpu))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--maps", type=int, default=5)
    ap.add_argument("--pairs", type=int, default=4)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()

    rng = np.random.default_rng(0)
    warm = forest_free(0)
    s, g = pairs_on(warm, 1, rng)[0]
    for fn in (astar, theta_star):
        fn(warm, s, g)  # compile or load the numba cache before timing
    distance_field(warm, s)

    rows = {"astar": [], "theta_star": [], "distance_field": []}
    print(f"{'map':>4} {'A* wall/cpu ms':>16} {'Theta* wall/cpu ms':>19} {'dist field wall/cpu ms':>23}"
          f" {'A* exp':>7} {'Th exp':>7} {'Th/A* len':>9}")
    for seed in range(1, args.maps + 1):
        free = forest_free(seed)
        per = {k: [] for k in rows}
        exp_a, exp_t, ratio = [], [], []
        for s, g in pairs_on(free, args.pairs, rng):
            per["astar"].append(timed(lambda: astar(free, s, g), args.repeats))
            per["theta_star"].append(timed(lambda: theta_star(free, s, g), args.repeats))
            per["distance_field"].append(timed(lambda: distance_field(free, s), args.repeats))
            a, t = astar(free, s, g), theta_star(free, s, g)
            exp_a.append(a.expanded)
            exp_t.append(t.expanded)
            ratio.append(t.length / a.length)
        cells = []
        for k in rows:
            rows[k].extend(per[k])
            wall, cpu = np.median(np.array(per[k]), axis=0) * 1e3
            cells.append(f"{wall:7.1f} / {cpu:6.1f}")
        print(f"{seed:>4} {cells[0]:>16} {cells[1]:>19} {cells[2]:>23} {int(np.median(exp_a)):>7}"
              f" {int(np.median(exp_t)):>7} {np.median(ratio):>9.4f}")
    print("overall medians over", sum(len(v) for v in rows.values()) // 3, "problems (ms, wall / cpu):")
    for k, v in rows.items():
        wall, cpu = np.median(np.array(v), axis=0) * 1e3
        print(f"  {k:<15} {wall:7.1f} / {cpu:6.1f}")
    print(f"load average at the end: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")


if __name__ == "__main__":
    main()
