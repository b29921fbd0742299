"""Speed and quality of the region planner on 480 x 480 dense forests with ground-truth corridors.

For each map (test-dense seeds) and start/goal pair (the dataset's sampling rule) the reference is
Theta* on the full map and the region is its corridor (halfwidth 10 px, ∩ free), as the dataset
builds it. The corridor is then perturbed the ways a network's proposal can be wrong, and the
planner is timed on every variant after a warm-up. Every returned path goes through the
independent validator. Prints per-stage medians, length ratios to Theta*, rung distributions.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_region.py --maps 20 --pairs 5
"""
from __future__ import annotations

import argparse
import os
import time
from collections import Counter, defaultdict

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from cprpn.data.build import sample_pairs  # noqa: E402
from cprpn.data.encoding import CORRIDOR_HALFWIDTH_PX, corridor_mask  # noqa: E402
from cprpn.maps.forest import random_forest  # noqa: E402
from cprpn.planning.region import RegionPlanner  # noqa: E402
from cprpn.planning.validate import validate_path  # noqa: E402
from cprpn.search.anyangle import theta_star  # noqa: E402

STAGES = ("components", "hookup", "skeleton", "graph", "search", "refine", "shortcut", "check",
          "dilate", "bridge", "reachable", "ladder", "total")
KINDS = ("gt", "dropout", "holes", "spurs", "blobs", "thin_gap", "gap", "empty", "none")


def _disk(shape, centre, radius):
    yy, xx = np.ogrid[: shape[0], : shape[1]]
    return (xx - centre[0]) ** 2 + (yy - centre[1]) ** 2 <= radius ** 2


def _along(path: np.ndarray, frac: float) -> tuple[np.ndarray, np.ndarray]:
    """Point at ``frac`` of the polyline's length and the unit direction there."""
    d = np.r_[0, np.cumsum(np.hypot(*np.diff(path, axis=0).T))]
    t = frac * d[-1]
    i = min(int(np.searchsorted(d, t, side="right")) - 1, len(path) - 2)
    seg = path[i + 1] - path[i]
    u = (t - d[i]) / max(d[i + 1] - d[i], 1e-12)
    return path[i] + u * seg, seg / max(np.hypot(*seg), 1e-12)


def perturb(kind: str, corridor: np.ndarray, path: np.ndarray, rng: np.random.Generator):
    """A corrupted copy of the corridor (None for "none": plan on the whole map)."""
    shape = corridor.shape
    if kind == "gt":
        return corridor
    if kind == "none":
        return None
    if kind == "empty":
        return np.zeros(shape, dtype=bool)
    if kind == "dropout":  # salt noise: 10 % of the corridor pixels missing
        return corridor & (rng.random(shape) >= 0.10)
    if kind == "holes":  # 3 disks of radius 3-6 px punched into the corridor
        out = corridor.copy()
        for _ in range(3):
            p, _ = _along(path, rng.uniform(0.15, 0.85))
            out &= ~_disk(shape, p + rng.normal(0, 3, 2), rng.uniform(3, 6))
        return out
    if kind == "spurs":  # 4 thin straight dead ends of 40 px
        out = corridor.copy()
        for _ in range(4):
            p, _ = _along(path, rng.uniform(0.1, 0.9))
            a = rng.uniform(0, 2 * np.pi)
            pts = np.round(p + np.linspace(0, 40, 120)[:, None] * [np.cos(a), np.sin(a)]).astype(int)
            ok = (pts >= 0).all(axis=1) & (pts[:, 0] < shape[1]) & (pts[:, 1] < shape[0])
            out[pts[ok, 1], pts[ok, 0]] = True
        return out
    if kind == "blobs":  # 4 extra disconnected disks of radius 15 px
        out = corridor.copy()
        for _ in range(4):
            out |= _disk(shape, rng.uniform(0, shape[1], 2), 15)
        return out
    if kind in ("thin_gap", "gap"):  # cut across the corridor (2 px band / 28 px disk)
        p, u = _along(path, rng.uniform(0.3, 0.7))
        if kind == "gap":
            return corridor & ~_disk(shape, p, 14)
        yy, xx = np.mgrid[: shape[0], : shape[1]]
        along = (xx - p[0]) * u[0] + (yy - p[1]) * u[1]
        across = (xx - p[0]) * -u[1] + (yy - p[1]) * u[0]
        return corridor & ~((np.abs(along) <= 1.0) & (np.abs(across) <= 40))
    raise ValueError(kind)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--maps", type=int, default=20)
    ap.add_argument("--pairs", type=int, default=5)
    ap.add_argument("--seed0", type=int, default=200_000, help="first map seed (test-dense split)")
    ap.add_argument("--density", choices=["dense", "sparse"], default="dense")
    ap.add_argument("--halfwidth", type=float, default=CORRIDOR_HALFWIDTH_PX)
    ap.add_argument("--repeats", type=int, default=3, help="timed runs per query")
    ap.add_argument("--skeleton", default="thin")
    ap.add_argument("--kinds", default=",".join(KINDS))
    args = ap.parse_args()
    kinds = args.kinds.split(",")
    planner = RegionPlanner(skeleton=args.skeleton)

    cases = []
    t0 = time.perf_counter()
    for m in range(args.maps):
        seed = args.seed0 + m
        free = random_forest(seed, args.density).inflate().free
        for s, g in sample_pairs(free, np.random.default_rng(seed), args.pairs):
            ref = theta_star(free, s, g)
            cases.append((seed, free, s, g, ref, corridor_mask(free, ref.path, args.halfwidth)))
    print(f"{len(cases)} queries on {args.maps} maps (480x480 {args.density}, robot 0.1 m), built in "
          f"{time.perf_counter() - t0:.1f} s; mean GT corridor {np.mean([c[5].sum() for c in cases]):.0f} px")

    _, free, s, g, _, corr = cases[0]
    for _ in range(3):  # warm-up: numba caches, allocator
        planner.plan(free, s, g, corr)
        planner.plan(free, s, g, np.zeros_like(corr))

    invalid = 0
    for kind in kinds:
        stage = defaultdict(list)
        rungs, ratios, region_px = Counter(), [], []
        rung_time = defaultdict(list)
        cpu = []
        for i, (seed, free, s, g, ref, corr) in enumerate(cases):
            region = perturb(kind, corr, ref.path, np.random.default_rng((seed, i)))
            for _ in range(args.repeats):
                c0 = time.thread_time()
                res = planner.plan(free, s, g, region)
                cpu.append(time.thread_time() - c0)
                for k in STAGES:
                    stage[k].append(res.timings.get(k, 0.0))
                rung_time[res.rung].append(res.timings["total"])
            rep = validate_path(free, res.path, s, g)
            if not rep.ok:
                invalid += 1
                print(f"  INVALID {kind} seed {seed} {s}->{g}: {rep.reason}")
            rungs[res.rung] += 1
            ratios.append(res.length_px / ref.length)
            region_px.append(res.region_px)
        r = np.array(ratios)
        tot = np.array(stage["total"]) * 1e3
        print(f"\n[{kind}] region {np.median(region_px):.0f} px median; total median {np.median(tot):.2f} ms "
              f"wall ({np.median(cpu) * 1e3:.2f} ms CPU), p90 {np.percentile(tot, 90):.2f} ms; rungs "
              + ", ".join(f"{k}: {v}" for k, v in sorted(rungs.items(), key=lambda kv: (kv[0] is None, kv[0]))))
        print(f"  length / Theta*: median {np.median(r):.4f}, mean {r.mean():.4f}, max {r.max():.4f}, "
              f"min {r.min():.4f}")
        print("  stage medians (ms): " + ", ".join(
            f"{k} {np.median(stage[k]) * 1e3:.2f}" for k in STAGES if np.any(np.array(stage[k]) > 0)))
        by_rung = sorted(rung_time.items(), key=lambda kv: (kv[0] is None, kv[0]))
        print("  total median by rung (ms): " + ", ".join(f"{k}: {np.median(v) * 1e3:.2f}" for k, v in by_rung))
    print(f"\ninvalid paths: {invalid}")


if __name__ == "__main__":
    main()
