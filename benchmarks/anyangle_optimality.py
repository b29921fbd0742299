"""How far Lazy Theta* is from the exact any-angle optimum, and what the exact reference costs.

The exact optimum is A* on the reduced visibility graph over convex obstacle corners (with
pixels as closed squares and the supercover rule no collision-free path is shorter, to within
1e-6 px per bend). Two ways to get it:

- whole map (``cprpn.search.anyangle``): build the graph of every corner once, then Dijkstra per
  query; pays off over many queries of one map, O(corners^2) to build;
- per query (``cprpn.search.visibility.anyangle_reference``, the bench's and demo's reference):
  Theta* first, then A* over the corners inside the ellipse its length bounds, each expanded
  corner's edges found by shadow casting what it sees inside its own ellipse; past
  ``REFERENCE_MAX_WORK`` (or the memory guards) it keeps Theta*, says so, and gives the lower
  bound the search proved.

``--timings`` (default): build + solve times of both on a 64 px and a 480 px dense forest,
Moving AI maps (``--movingai NAME ...`` under the shared maps' movingai-dev/, validation maps
only) and any ``--map FILE`` (e.g. a held-out maze512-1-0.map), with the Theta* / optimum ratio.
``--stored DIR ...``: for every stored bench problem (``DIR/problems.jsonl``, e.g. docs/bench*),
which reference it now gets and the Theta* gap (maps larger than ``--max-side`` are skipped and
counted).

    .venv/bin/python benchmarks/anyangle_optimality.py [--pairs 5] [--movingai AR0603SR ...] [--map F]
    .venv/bin/python benchmarks/anyangle_optimality.py --stored docs/bench docs/bench-real ...
"""
from __future__ import annotations

import argparse
import json
import os
import time
from collections import defaultdict
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from cprpn.bench import suites as S  # noqa: E402
from cprpn.maps.forest import random_forest  # noqa: E402
from cprpn.maps.io import load_map  # noqa: E402
from cprpn.planning.validate import validate_path  # noqa: E402
from cprpn.search import reachable, theta_star  # noqa: E402
from cprpn.search.anyangle import corner_graph, visibility_graph_shortest  # noqa: E402
from cprpn.search.visibility import anyangle_reference, ellipse_corners  # noqa: E402

MOVINGAI = ("AR0603SR", "maze512-8-0", "random512-40-7")


def _timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0


def _pairs(free: np.ndarray, rng, n: int) -> list:
    cells = np.argwhere(free)
    out = []
    while len(out) < n:
        (r0, c0), (r1, c1) = cells[rng.integers(len(cells), size=2)]
        s, g = (float(c0), float(r0)), (float(c1), float(r1))
        if np.hypot(r1 - r0, c1 - c0) >= max(free.shape) / 4 and reachable(free, s, g):
            out.append((s, g))
    return out


def timings(pairs: int, movingai: list[str], files: list[str], whole_max_corners: int) -> None:
    maps = [("forest 64 px dense", random_forest(200_000, "dense", size_px=64).inflate().free),
            ("forest 480 px dense", random_forest(200_000, "dense").inflate().free)]
    root = S.default_maps_dir()
    for name in movingai:
        maps.append((f"{name} (Moving AI)", load_map(Path(root) / "movingai-dev" / f"{name}.map").free))
    for f in files:
        maps.append((Path(f).name, load_map(f).free))
    warm = np.ones((8, 8), bool)
    warm[3, 3] = False
    anyangle_reference(warm, (0, 0), (7, 7)), visibility_graph_shortest(warm, (0, 0), (7, 7))
    print(f"{'map':<28} {'corners':>7} {'graph s':>8} {'query ms':>9} | {'per-query ms':>12} "
          f"{'(max)':>8} {'ellipse':>7} {'exact':>5} | {'theta* ms':>9} {'theta*/opt':>10} {'(max)':>7}")
    rng = np.random.default_rng(0)
    for name, free in maps:
        m = len(ellipse_corners(free, (0.0, 0.0), (1.0, 1.0), np.inf)[0])
        graph, t_graph = _timed(lambda: corner_graph(free)) if m <= whole_max_corners else (None, None)
        rows = []
        for s, g in _pairs(free, rng, pairs):
            ref, t_ref = _timed(lambda: anyangle_reference(free, s, g))
            assert validate_path(free, ref.result.path, s, g).ok
            assert ref.lower_bound <= ref.length + 1e-9
            _, t_theta = _timed(lambda: theta_star(free, s, g))
            t_q = None
            if graph is not None:
                opt, t_q = _timed(lambda: visibility_graph_shortest(free, s, g, graph=graph))
                assert not ref.exact or abs(opt.length - ref.length) < 1e-6
            rows.append((t_ref, ref.corners, ref.exact, t_theta, ref.theta_length / ref.length, t_q))
        a = np.array([[r[0], r[1], r[2], r[3], r[4]] for r in rows], dtype=float)
        q = [r[5] for r in rows if r[5] is not None]
        whole = (f"{t_graph:8.2f} {np.median(q) * 1e3:9.1f}" if graph is not None
                 else f"{'(> ' + str(whole_max_corners) + ')':>18}")
        gap = a[a[:, 2] == 1, 4]  # Theta* over the optimum, where the optimum is known
        print(f"{name:<28} {m:>7} {whole} | {np.median(a[:, 0]) * 1e3:12.1f} {a[:, 0].max() * 1e3:8.1f} "
              f"{int(np.median(a[:, 1])):>7} {int(a[:, 2].sum())}/{len(a)} | {np.median(a[:, 3]) * 1e3:9.1f} "
              f"{np.median(gap) if len(gap) else np.nan:10.4f} {gap.max() if len(gap) else np.nan:7.4f}",
              flush=True)
    print("graph s / query ms: whole-map graph build and one query on it; per-query: "
          "anyangle_reference (Theta* + bounded A* with shadow-cast edges), median and max; ellipse: "
          "median corners inside the bound; exact: queries answered with the optimum (the rest are "
          "Theta*, an upper bound, not the optimum); theta*/opt over the exact queries.")


def stored(dirs: list[str], max_side: int) -> None:
    by_suite: dict[str, dict] = defaultdict(lambda: {"n": 0, "exact": 0, "gaps": [], "t": [], "skipped": 0})
    for d in dirs:
        for p in S.read_problems(Path(d) / "problems.jsonl"):
            if not p.reachable:
                continue
            key = f"{Path(d).name}: {p.suite}"
            row = by_suite[key]
            row["n"] += 1
            free = S.problem_free(p)
            if max(free.shape) > max_side:
                row["skipped"] += 1
                continue
            ref, t = _timed(lambda: anyangle_reference(free, p.start, p.goal))
            row["t"].append(t)
            if ref.exact:
                row["exact"] += 1
                row["gaps"].append(p.ref_length / ref.length if p.ref_kind == S.REF_THETA
                                   else ref.theta_length / ref.length)
            if t > 1.0 or not ref.exact:  # the slow ones and the fallbacks, by name
                print(f"  {p.id}: {ref.label} ({ref.corners} corners, {t * 1e3:.0f} ms)", flush=True)
    print(f"\n{'stored suite':<36} {'reachable':>9} {'exact':>6} {'theta*/opt median':>17} "
          f"{'max':>7} {'ref ms median':>13} {'max':>8}")
    tot_n = tot_e = 0
    all_gaps: list[float] = []
    for key, r in by_suite.items():
        g, t = r["gaps"], [v * 1e3 for v in r["t"]]
        tot_n, tot_e = tot_n + r["n"], tot_e + r["exact"]
        all_gaps += r["gaps"]
        note = f" ({r['skipped']} larger than --max-side: not checked)" if r["skipped"] else ""
        print(f"{key:<36} {r['n']:>9} {r['exact']:>6} {_med(g):17.4f} {_max(g):7.4f} "
              f"{_med(t):13.1f} {_max(t):8.1f}{note}")
    print(f"{'all':<36} {tot_n:>9} {tot_e:>6} {_med(all_gaps):17.4f} {_max(all_gaps):7.4f}")


def _med(v: list[float]) -> float:
    return float(np.median(v)) if len(v) else float("nan")


def _max(v: list[float]) -> float:
    return float(np.max(v)) if len(v) else float("nan")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", type=int, default=5, help="queries per map (--timings)")
    ap.add_argument("--movingai", nargs="*", default=list(MOVINGAI), metavar="NAME")
    ap.add_argument("--map", action="append", default=[], metavar="FILE",
                    help="another map file to time (repeatable)")
    ap.add_argument("--whole-max-corners", type=int, default=20_000,
                    help="skip the whole-map graph above this many corners (random512-40-7: 28 s)")
    ap.add_argument("--stored", nargs="+", default=None, metavar="DIR")
    ap.add_argument("--max-side", type=int, default=5000,
                    help="--stored: skip (and count) larger maps")
    args = ap.parse_args()
    if args.stored:
        stored(args.stored, args.max_side)
    else:
        timings(args.pairs, args.movingai, args.map, args.whole_max_corners)


if __name__ == "__main__":
    main()
