"""Deadlines: does every registered planner return within its time limit? (issue 19)

For every planner in the registry, on dense forests of 480² and 3840² px (3840²: the 480²
forest's obstacle sizes and density, ``keep_scale``) and limits 0.005 / 0.02 / 0.1 / 1 s, it
solves each problem with ``time_limit(limit)`` and records the wall time of ``solve`` beyond the
limit (the clock starts when ``solve`` is called; the Problem is made before). Prints per planner,
size and limit the median, p95 and worst overrun (ms) against the targets p95 <= max(10 ms,
10 % of the limit) and worst <= max(30 ms, 30 %); and for the learned planners their success and
length at each limit beside their run without a limit.

Kinematic planners (``hybrid-astar``, ``cprpn-hybrid``, ``rs-*``, ``cprpn-rs-*``) plan for a
car (turning radius 0.5 m, footprint 0.5 x 0.3 m) on the kinematic bench's seeded large forests
(``cprpn.bench.kinematic``'s ``large-N`` suite: 480² and 1920² by default, ``--kinematic-sizes``),
start and goal poses at least a quarter of the side apart, maps not inflated.

Masked planners (``*-masked``) are given the ground-truth corridor (free pixels within 12 px of
the any-angle path) as their restriction; the others get no region. Each planner is warmed up on
each map first (one-time loading and JIT are not a deadline's business).

    .venv/bin/python benchmarks/bench_deadline.py [--sizes 480 3840] [--kinematic-sizes 480 1920]
        [--problems 4] [--planners astar cprpn hybrid-astar ...] [--json out/deadline.json]
"""
from __future__ import annotations

import argparse
import json
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from cprpn.data.encoding import corridor_mask  # noqa: E402
from cprpn.maps.forest import random_forest  # noqa: E402
from cprpn.planning.problem import Problem  # noqa: E402
from cprpn.planning.registry import get_planner, planner_names  # noqa: E402
from cprpn.planning.stop import time_limit  # noqa: E402
from cprpn.search.anyangle import theta_star  # noqa: E402

LIMITS = (0.005, 0.02, 0.1, 1.0)
LEARNED = ("cprpn", "cprpn-rrtstar", "unet-rrtstar", "mpt-rrtstar", "mpt-irrtstar", "mpt-rrtstar-ee",
           "mpnet", "mpnet-neural")


def problems(size: int, n: int, seed: int = 7) -> list[tuple[Problem, np.ndarray]]:
    """``n`` far-apart start/goal pairs on one dense forest of ``size`` px, with their
    ground-truth corridors (for the masked planners)."""
    grid = random_forest(seed, "dense", size_px=size, keep_scale=size != 480).inflate()
    free = grid.free
    rng = np.random.default_rng(seed)
    cells = np.argwhere(free)
    out = []
    while len(out) < n:
        a, b = cells[rng.integers(len(cells), size=2)]
        if np.hypot(*(a - b)) < 0.6 * size:
            continue
        pr = Problem(grid, (a[1], a[0]), (b[1], b[0]))
        ref = theta_star(free, pr.start, pr.goal)
        if ref.found:
            out.append((pr, corridor_mask(free, ref.path, halfwidth_px=12)))
    return out


CAR = ("car", 0.5, (0.5, 0.3))  # model, turning radius (m), footprint L x W (m)


def kinematic_problems(size: int, n: int) -> list[tuple[Problem, np.ndarray]]:
    """``n`` seeded car queries on the kinematic bench's ``large-<size>`` forests, each with the
    point robot's ground-truth corridor between its start and goal (for the masked planners)."""
    from cprpn.bench.kinematic import _grid, make_queries
    from cprpn.kinematics.robot import robot_from_options

    robot = robot_from_options(*CAR)
    out = []
    for q in make_queries(f"large-{size}", n, robot):
        grid = _grid(q)
        ref = theta_star(grid.free, q.start[:2], q.goal[:2])
        region = corridor_mask(grid.free, ref.path, halfwidth_px=12) if ref.found else np.ones(grid.free.shape, bool)
        out.append((Problem(grid, q.start, q.goal, robot=robot), region))
    return out


def overrun_stats(over_s: list[float], limit: float) -> dict:
    o = np.asarray(over_s) * 1e3
    p95_ok = np.percentile(o, 95) <= max(10.0, 100 * limit)
    worst_ok = o.max() <= max(30.0, 300 * limit)
    return {"median_ms": float(np.median(o)), "p95_ms": float(np.percentile(o, 95)),
            "worst_ms": float(o.max()), "ok": bool(p95_ok and worst_ok)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", type=int, nargs="*", default=[480, 3840])
    ap.add_argument("--kinematic-sizes", type=int, nargs="*", default=[480, 1920])
    ap.add_argument("--problems", type=int, default=4)
    ap.add_argument("--planners", nargs="+", default=planner_names())
    ap.add_argument("--limits", type=float, nargs="+", default=list(LIMITS))
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    rows, quality = [], []
    planners = {name: get_planner(name) for name in args.planners}
    runs = [(size, False) for size in args.sizes] + [(size, True) for size in args.kinematic_sizes]
    for size, kinematic in runs:
        chosen = {n: p for n, p in planners.items() if bool(getattr(p, "kinematic", False)) == kinematic}
        if not chosen:
            continue
        probs = kinematic_problems(size, args.problems) if kinematic else problems(size, args.problems)
        for name, planner in chosen.items():
            posed = [pr.with_region(gt, "restriction") if planner.region_role == "restriction" else pr
                     for pr, gt in probs]
            planner.solve(posed[0], time_limit(5.0))  # warm-up: loading, JIT, first forward
            if name in LEARNED:
                free_runs = [planner.solve(p) for p in posed]
            for limit in args.limits:
                over, results = [], []
                for p in posed:
                    t0 = time.perf_counter()
                    r = planner.solve(p, time_limit(limit))
                    over.append(max(0.0, time.perf_counter() - t0 - limit))
                    results.append(r)
                st = overrun_stats(over, limit)
                statuses = sorted({str(r.status) for r in results})
                rows.append({"planner": name, "size": size, "limit_s": limit, **st, "statuses": statuses})
                print(f"{name:24s} {size:5d}² limit {limit:6.3f}s  overrun median {st['median_ms']:6.1f}  "
                      f"p95 {st['p95_ms']:6.1f}  worst {st['worst_ms']:6.1f} ms  {'ok' if st['ok'] else 'MISSED'}"
                      f"  {','.join(statuses)}", flush=True)
                if name in LEARNED:
                    ok = [r.success for r in results]
                    ratio = [r.length_px / f.length_px for r, f in zip(results, free_runs) if r.success and f.success]
                    quality.append({"planner": name, "size": size, "limit_s": limit,
                                    "success": float(np.mean(ok)),
                                    "unlimited_success": float(np.mean([f.success for f in free_runs])),
                                    "length_vs_unlimited": float(np.median(ratio)) if ratio else None,
                                    "no_network": sum("proposal" in r.info for r in results),
                                    "deadline_view": sum(bool(r.info.get("deadline_view")) for r in results)})
    print("\nlearned planners: success at each limit vs without a limit (length: median ratio to the "
          "unlimited run; no_network: problems planned without the network; deadline_view: coarser view)")
    for q in quality:
        lr = "-" if q["length_vs_unlimited"] is None else f"{q['length_vs_unlimited']:.3f}"
        print(f"{q['planner']:24s} {q['size']:5d}² limit {q['limit_s']:6.3f}s  success {100 * q['success']:5.1f} % "
              f"(unlimited {100 * q['unlimited_success']:5.1f} %)  length x{lr}  no_network {q['no_network']}  "
              f"deadline_view {q['deadline_view']}")
    missed = [r for r in rows if not r["ok"]]
    print(f"\n{len(rows) - len(missed)}/{len(rows)} (planner, size, limit) cells within the overrun targets")
    for r in missed:
        print(f"  MISSED {r['planner']} {r['size']}² {r['limit_s']}s: p95 {r['p95_ms']:.1f} worst {r['worst_ms']:.1f} ms")
    if args.json:
        os.makedirs(os.path.dirname(args.json) or ".", exist_ok=True)
        with open(args.json, "w") as fh:
            json.dump({"overrun": rows, "learned": quality}, fh, indent=1)


if __name__ == "__main__":
    main()
