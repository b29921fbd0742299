"""Sampling baselines on test forests: RRT*, Informed RRT*, and both inside the ground-truth mask.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_baselines.py [--n 100] [--time-limit 10]
        [--budget 1.0] [--delta 0.05] [--workers 2] [--json out.json]

Problems: ``--n`` dense environments (seeds 200_000 + k, the test-dense split) and ``--n`` sparse
ones (300_000 + k, test-sparse), 480 x 480 px, robot radius 0.1 m; each gives its first dataset
pair (``cprpn.data.build.make_env_samples``: start/goal on free pixel centres of one component,
>= 120 px apart, seeded by the environment seed), its Theta* any-angle reference and its
ground-truth corridor (half-width 10 px), which the masked planners get as their region.

Per problem and planner (OMPL seed = environment seed) three runs:
- "first":  time to the first solution (planner only, setup excluded), limit ``--time-limit``;
- "target": time until the returned path (exact goal appended) is <= (1 + ``--delta``) x the
  reference, limit ``--time-limit``. MPT's threshold applied to OMPL's cost, which ends up to the
  2 px goal tolerance short of the goal; ours is up to 2 px stricter, so ``--delta 0`` is harder
  than MPT's protocol;
- "budget": path length / reference after ``--budget`` seconds.
Every returned path is re-checked with ``path_collision_free`` on the map (and the mask).
Timings are wall-clock on a shared machine: with ``--workers 2`` the two workers compete for the
same cores as anything else running, so read them as upper bounds.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor

os.environ.setdefault("OMP_NUM_THREADS", "1")

PLANNERS = ["rrtstar", "informed-rrtstar", "rrtstar-masked", "informed-rrtstar-masked"]
DENSITY_SEED0 = {"dense": 200_000, "sparse": 300_000}


def run_problem(task: tuple) -> list[dict]:
    """All planners and protocols on one environment; one record per (planner, protocol)."""
    import numpy as np

    from cprpn.data.build import make_env_samples
    from cprpn.planning.registry import get_planner
    from cprpn.planning.stop import protocol as make_stop
    from cprpn.search.geometry import path_collision_free

    env_seed, density, time_limit, budget, delta = task
    samples = make_env_samples(env_seed, density, pairs=1)
    if not samples:
        return [{"env_seed": env_seed, "density": density, "skipped": True}]
    s = samples[0]
    start, goal = tuple(map(float, s.start)), tuple(map(float, s.goal))
    ref, mask = float(s.length_anyangle), s.mask
    out = []
    for name in PLANNERS:
        masked = name.endswith("-masked")
        for protocol in ("first", "target", "budget"):
            planner = get_planner(name, seed=env_seed)
            stop = make_stop(protocol, time_limit_s=time_limit, budget_s=budget, reference_length=ref,
                             delta=delta)
            res = planner.plan(s.free, start, goal, region=mask, stop=stop)
            ok = res.success
            clear = bool(ok and path_collision_free(s.free, res.path)
                         and (not masked or path_collision_free(s.free & mask, res.path)))
            out.append({
                "env_seed": env_seed, "density": density, "planner": name, "protocol": protocol,
                "status": res.status, "success": ok, "collision_free": clear,
                "time_to_first_s": res.info.get("time_to_first_s"),
                "time_to_target_s": res.info.get("time_to_target_s"),
                "target_reached": res.info.get("target_reached"),
                "ratio": res.length_px / ref if ok and ref > 0 else None,
                "total_s": res.timings["total"], "iterations": res.info.get("iterations"),
                "region_px": res.region_px,
            })
    return out


def _pct(values: list[float], q: float) -> float:
    if not values:
        return math.nan
    v = sorted(values)
    return v[min(len(v) - 1, max(0, math.ceil(q / 100 * len(v)) - 1))]


def summarise(records: list[dict]) -> list[dict]:
    """Per density (and all) and planner: success rates, time medians / p90, length ratios."""
    rows = []
    for density in ("dense", "sparse", "all"):
        for name in PLANNERS:
            rec = [r for r in records if not r.get("skipped") and r["planner"] == name
                   and (density == "all" or r["density"] == density)]
            if not rec:
                continue
            first = [r for r in rec if r["protocol"] == "first"]
            target = [r for r in rec if r["protocol"] == "target"]
            budget = [r for r in rec if r["protocol"] == "budget"]
            t_first = [r["time_to_first_s"] for r in first if r["success"]]
            t_target = [r["time_to_target_s"] for r in target if r["target_reached"]]
            ratios = [r["ratio"] for r in budget if r["success"]]
            with_path = [r for r in rec if r["success"]]
            rows.append({
                "density": density, "planner": name, "problems": len(first),
                "first_ok_pct": 100 * len(t_first) / len(first),
                "first_median_ms": 1e3 * _pct(t_first, 50), "first_p90_ms": 1e3 * _pct(t_first, 90),
                "target_pct": 100 * len(t_target) / len(target),
                "target_median_s": _pct(t_target, 50), "target_p90_s": _pct(t_target, 90),
                "budget_ok_pct": 100 * len(ratios) / len(budget),
                "ratio_median": _pct(ratios, 50), "ratio_p90": _pct(ratios, 90),
                "collision_free_pct": 100 * sum(r["collision_free"] for r in with_path) / max(len(with_path), 1),
                "paths": len(with_path),
            })
    return rows


def print_table(rows: list[dict], args) -> None:
    print(f"\nOMPL baselines, 480x480 forests, {args.n} dense + {args.n} sparse problems; "
          f"limit {args.time_limit:g} s, budget {args.budget:g} s, {args.workers} worker(s)")
    print("first = time to first solution (planner only; median / p90 over solved);"
          f" target = time to <= {1 + args.delta:g} x Theta* (median / p90 over successes);"
          f" ratio = length / Theta* after {args.budget:g} s\n")
    head = (f"{'density':7} {'planner':24} {'first%':>6} {'med ms':>8} {'p90 ms':>8} {'target%':>7} "
            f"{'med s':>6} {'p90 s':>6} {'ratio med':>9} {'ratio p90':>9} {'clear%':>6}")
    print(head)
    print("-" * len(head))
    for r in rows:
        print(f"{r['density']:7} {r['planner']:24} {r['first_ok_pct']:6.1f} {r['first_median_ms']:8.1f} "
              f"{r['first_p90_ms']:8.1f} {r['target_pct']:7.1f} {r['target_median_s']:6.2f} "
              f"{r['target_p90_s']:6.2f} {r['ratio_median']:9.4f} {r['ratio_p90']:9.4f} "
              f"{r['collision_free_pct']:6.1f}")


def _worker_init() -> None:
    from cprpn.search.geometry import los

    import numpy as np

    los(np.ones((2, 2), bool), 0.0, 0.0, 1.0, 1.0)  # load the numba kernel before any timing


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=100, help="problems per density (default 100)")
    ap.add_argument("--time-limit", type=float, default=10.0, help="limit for first/target runs, s")
    ap.add_argument("--budget", type=float, default=1.0, help="budget-protocol run time, s")
    ap.add_argument("--delta", type=float, default=0.05, help="target = (1 + delta) x Theta* length")
    ap.add_argument("--workers", type=int, default=2, help="processes (default 2)")
    ap.add_argument("--json", help="also write all records and the summary to this file")
    args = ap.parse_args(argv)
    if args.n < 1 or args.workers < 1 or args.time_limit <= 0 or args.budget <= 0 or args.delta < 0:
        ap.error("--n, --workers, --time-limit and --budget must be positive, --delta >= 0")

    tasks = [(DENSITY_SEED0[d] + k, d, args.time_limit, args.budget, args.delta)
             for k in range(args.n) for d in ("dense", "sparse")]
    t0 = time.perf_counter()
    records: list[dict] = []
    with ProcessPoolExecutor(args.workers, initializer=_worker_init) as pool:
        for i, recs in enumerate(pool.map(run_problem, tasks), 1):
            records.extend(recs)
            print(f"\r{i}/{len(tasks)} problems, {time.perf_counter() - t0:.0f} s", end="",
                  file=sys.stderr, flush=True)
    print(file=sys.stderr)
    rows = summarise(records)
    print_table(rows, args)
    skipped = sum(1 for r in records if r.get("skipped"))
    print(f"\n{skipped} environment(s) without a pair skipped; wall time {time.perf_counter() - t0:.0f} s")
    if args.json:
        tmp = args.json + ".tmp"
        with open(tmp, "w") as f:
            json.dump({"args": vars(args), "summary": rows, "records": records}, f, indent=1)
        os.replace(tmp, args.json)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
