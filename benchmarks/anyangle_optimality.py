"""How far Lazy Theta* and the grid optimum are from the exact any-angle optimum.

The exact optimum is the reduced visibility graph over convex obstacle corners
(cprpn.search.anyangle.visibility_graph_shortest): with pixels as closed squares and the
supercover rule, no collision-free path is shorter (to within 1e-6 px per bend). Problems are
random connected start/goal pairs at least --min-dist px apart on dense 480 x 480 forests
inflated by the robot radius. Prints the ratio to the optimum (median / mean / max) of:
Theta* with and without its final shortcut pass, the 8-connected A* optimum, and the A* path
after the same greedy shortcut.

    .venv/bin/python benchmarks/anyangle_optimality.py [--maps 6] [--pairs 5] [--min-dist 200]
"""
from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from bench_search import forest_free  # noqa: E402
from cprpn.search import astar, path_collision_free, polyline_length, reachable, theta_star  # noqa: E402
from cprpn.search.anyangle import _shortcut, corner_graph, visibility_graph_shortest  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--maps", type=int, default=6)
    ap.add_argument("--pairs", type=int, default=5)
    ap.add_argument("--min-dist", type=float, default=200.0)
    args = ap.parse_args()

    rng = np.random.default_rng(1)
    ratios = {"theta_star": [], "theta_star (no shortcut)": [], "astar (grid optimum)": [],
              "astar + shortcut": []}
    t_graph, t_query, t_theta = [], [], []
    for seed in range(100, 100 + args.maps):
        free = forest_free(seed)
        t0 = time.perf_counter()
        graph = corner_graph(free)
        t_graph.append(time.perf_counter() - t0)
        cells = np.argwhere(free)
        done = 0
        while done < args.pairs:
            (r0, c0), (r1, c1) = cells[rng.integers(len(cells), size=2)]
            s, g = (float(c0), float(r0)), (float(c1), float(r1))
            if np.hypot(r1 - r0, c1 - c0) < args.min_dist or not reachable(free, s, g):
                continue
            done += 1
            t0 = time.perf_counter()
            opt = visibility_graph_shortest(free, s, g, graph=graph)
            t_query.append(time.perf_counter() - t0)
            assert opt.found and path_collision_free(free, opt.path)
            t0 = time.perf_counter()
            th = theta_star(free, s, g)
            t_theta.append(time.perf_counter() - t0)
            raw = theta_star(free, s, g, shortcut=False)
            grid = astar(free, s, g)
            pulled = _shortcut(free, grid.path)
            ratios["theta_star"].append(th.length / opt.length)
            ratios["theta_star (no shortcut)"].append(raw.length / opt.length)
            ratios["astar (grid optimum)"].append(grid.length / opt.length)
            ratios["astar + shortcut"].append(polyline_length(pulled) / opt.length)
        print(f"map {seed}: {len(graph.corners)} corners, {graph.edges.nnz // 2} edges, "
              f"graph {t_graph[-1]:.2f} s", flush=True)
    n = len(ratios["theta_star"])
    print(f"\nratio to the exact any-angle optimum over {n} problems "
          f"(start-goal >= {args.min_dist:g} px):")
    print(f"  {'method':<26} {'median':>8} {'mean':>8} {'max':>8} {'min':>8}")
    for k, v in ratios.items():
        a = np.array(v)
        print(f"  {k:<26} {np.median(a):8.4f} {a.mean():8.4f} {a.max():8.4f} {a.min():8.4f}")
    print(f"median times: corner graph {np.median(t_graph):.2f} s per map, "
          f"optimum query {np.median(t_query) * 1e3:.1f} ms, theta_star {np.median(t_theta) * 1e3:.1f} ms")


if __name__ == "__main__":
    main()
