"""``cprpn bench --robot car|dubins``: kinematic planners on seeded (x, y, θ) queries.

Problems. Dense / sparse forests are the held-out test environments of the 2-D bench (seeds of
the ``test-dense`` / ``test-sparse`` splits, 480² at 0.05 m/px unless ``size_px``); ``large-N`` are
forests at the training scale (``keep_scale``) of side N from the large suite's seeds. The map is
not inflated (the footprint is the robot). Per environment, start and goal poses are drawn from
a generator seeded by (seed, size, KINEMATIC_SALT): pixel centres, headings uniform, kept when
the footprint grown by POSE_CLEARANCE_M is collision-free at both (a robot is not parked touching
an obstacle), both lie in one free component, and they are at least a quarter of the map side
apart.

``ros`` is every ROS map (``.yaml``) of the shared maps' ``ros/`` folder, not inflated, with
``ceil(n / maps)`` pose pairs per map by the same rule (generator seeded by the crc32 of the map's
name and KINEMATIC_SALT; at least a quarter of the free cells' bounding box apart).

Protocol: each method is built once and warmed up on the first problem (untimed); then every
problem is solved under the time limit, one process, one at a time. ``time`` is the planner's
``timings["total"]`` (end to end: the network's proposal included for the learned planner).
Every path is checked by the independent kinematic validator. The OMPL methods (``rs-*``,
``cprpn-rs-rrtstar``) run after ``hybrid-astar`` and, on a query it solved, race to
TARGET_RATIO x its length (``cost_below``) under ``sampling_limit_s`` (default 10 s): their record
holds the time to that target (None: never reached, counted at the limit in the summary) and to
the first solution. Records are appended to ``OUT/results.jsonl`` as they finish (``--resume``
skips those already there), the summary is written to ``OUT/summary.md`` and, with two or more
``large-N`` suites, the median time against map side to ``OUT/time_vs_size.png``.
"""
from __future__ import annotations

import json
import math
import statistics
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cprpn.errors import ConfigError
from cprpn.kinematics.robot import DEFAULT_FOOTPRINT_M

KINEMATIC_SALT = 20_2612        # mixed into the pose generator's seed (no other stream uses it)
POSE_CLEARANCE_M = 0.05         # start and goal footprints keep this much room from obstacles
POSE_DRAWS = 20_000             # candidate poses tried per environment before giving up
DEFAULT_METHODS = ("hybrid-astar", "cprpn-hybrid")
DEFAULT_TIME_LIMIT_S = 5.0
SAMPLING_LIMIT_S = 10.0          # the OMPL methods' limit in their race to the target
TARGET_RATIO = 1.05              # ... which is this times the hybrid-astar length of the query
REFERENCE = "hybrid-astar"


def is_sampling(method: str) -> bool:
    """The OMPL methods (Reeds–Shepp / Dubins RRT*, BIT*, masked or on CP-RPN's corridor): the
    registry's ``sampling`` capability (a name it does not know, e.g. in an old results file: no)."""
    from cprpn.planning.registry import capabilities, planner_names

    return method in planner_names() and capabilities(method).sampling


@dataclass(frozen=True)
class KinQuery:
    pid: str
    suite: str
    seed: int
    size_px: int
    density: str
    keep_scale: bool
    start: tuple[float, float, float]
    goal: tuple[float, float, float]
    map_path: str = ""          # a real map file (the ros suite); "" for a generated forest


def _grid(q: KinQuery):
    if q.map_path:
        from cprpn.maps.io import load_map

        return load_map(q.map_path)
    return _forest(q.seed, q.size_px, q.density, q.keep_scale)


def _forest(seed: int, side: int, density: str, keep_scale: bool):
    from cprpn.maps.forest import random_forest

    return random_forest(seed, density, size_px=side, keep_scale=keep_scale)


def _suite_envs(suite: str, n: int, size_px: int | None) -> list[tuple[int, int, str, bool]]:
    """(seed, size, density, keep_scale) per environment of ``suite`` (one query each)."""
    from cprpn.bench.suites import LARGE_SEED_START
    from cprpn.data.splits import get_split

    if suite in ("dense", "sparse"):
        split = get_split(f"test-{suite}")
        return [(split.start + k, size_px or 480, suite, False) for k in range(n)]
    if suite.startswith("large-"):
        try:
            side = int(suite.split("-", 1)[1])
        except ValueError:
            side = 0
        if side < 64:
            raise ConfigError(f"suite {suite!r}: large-N needs a map side N >= 64")
        return [(LARGE_SEED_START + k, side, "dense", True) for k in range(n)]
    raise ConfigError(f"kinematic bench suites are dense, sparse, ros and large-N (e.g. large-1920), got {suite!r}")


def sample_poses(free: np.ndarray, robot, resolution: float, rng: np.random.Generator,
                 min_dist_px: float) -> tuple[tuple, tuple] | None:
    """One (start, goal) pose pair by the module's rule, or None when the map has no room."""
    from cprpn.kinematics.collision import footprint_shape_px, grown_footprint_hits
    from cprpn.search.connectivity import free_components

    labels = free_components(free)[0]
    shape = footprint_shape_px(robot.footprint, resolution)
    margin = POSE_CLEARANCE_M / resolution
    h, w = free.shape
    found: list[tuple[float, float, float]] = []
    for _ in range(POSE_DRAWS):
        r, c = int(rng.integers(0, h)), int(rng.integers(0, w))
        th = float(rng.uniform(-math.pi, math.pi))
        if not free[r, c] or grown_footprint_hits(free, shape, float(c), float(r), th, margin):
            continue
        if not found:
            found.append((float(c), float(r), th))
            continue
        s = found[0]
        if labels[int(s[1]), int(s[0])] == labels[r, c] and math.hypot(c - s[0], r - s[1]) >= min_dist_px:
            return s, (float(c), float(r), th)
    return None


def _ros_queries(n: int, robot) -> list[KinQuery]:
    """The ``ros`` suite: ceil(n / maps) seeded pose pairs on each shared ROS map."""
    import zlib

    from cprpn.bench.suites import _free_extent_quarter, default_maps_dir
    from cprpn.maps.io import load_map

    root = default_maps_dir()
    maps = sorted((root / "ros").glob("*.yaml")) if root is not None else []
    if not maps:
        raise ConfigError("suite 'ros': no ROS maps (.yaml) under the shared maps' ros/ folder "
                          "(set CPRPN_MAPS_DIR)")
    per_map = max(1, math.ceil(n / len(maps)))
    out = []
    for path in maps:
        grid = load_map(path)
        rng = np.random.default_rng([zlib.crc32(path.name.encode()), KINEMATIC_SALT])
        min_dist = _free_extent_quarter(grid.free)
        for j in range(per_map):
            pair = sample_poses(grid.free, robot, grid.resolution, rng, min_dist)
            if pair is None:
                break
            out.append(KinQuery(f"ros/{path.stem}/p{j}", "ros", j, max(grid.free.shape), "", False, *pair,
                                map_path=str(path.resolve())))
    return out


def make_queries(suite: str, n: int, robot, size_px: int | None = None) -> list[KinQuery]:
    from cprpn.maps.forest import RESOLUTION_M

    if suite == "ros":
        return _ros_queries(n, robot)
    out = []
    for seed, side, density, keep in _suite_envs(suite, n, size_px):
        grid = _forest(seed, side, density, keep)
        rng = np.random.default_rng([seed, side, KINEMATIC_SALT])
        pair = sample_poses(grid.free, robot, RESOLUTION_M, rng, side / 4)
        if pair is not None:
            out.append(KinQuery(f"{suite}/{seed}", suite, seed, side, density, keep, *pair))
    return out


def solve_one(planner, q: KinQuery, robot, time_limit_s: float, target_px: float | None = None) -> dict:
    """Solve ``q`` with ``planner`` under the time limit (and, with ``target_px``, until a path
    at most that long: the sampling race); the record of the attempt."""
    from cprpn.kinematics.validate import validate_kinematic_path
    from cprpn.planning import stop as st
    from cprpn.planning.problem import Problem
    from cprpn.planning.metrics import min_clearance

    grid = _grid(q)
    problem = Problem(grid, q.start, q.goal, robot=robot)
    stop = st.time_limit(time_limit_s)
    if target_px is not None:
        stop = st.cost_below(target_px) | stop
    result = planner.solve(problem, stop)
    rec = {"pid": q.pid, "suite": q.suite, "size_px": q.size_px, "status": str(result.status),
           "time_s": result.timings.get("total"), "inference_s": result.timings.get("inference"),
           "rung": result.rung, "region_px": result.region_px,
           "expanded": result.info.get("expanded"), "reason": result.info.get("reason")}
    if target_px is not None:
        rec.update(target_px=target_px, time_to_target_s=result.info.get("time_to_target_s"),
                   time_to_first_s=result.info.get("time_to_first_s"), limit_s=time_limit_s)
    if result.success and result.poses is not None:
        rep = validate_kinematic_path(grid.free, grid.resolution, robot, result.poses, q.start, q.goal)
        rec.update(valid=rep.ok, invalid_reason=rep.reason or None, length_px=rep.length_px, cusps=rep.cusps,
                   clearance_px=float(min_clearance(grid.free, result.poses[:, :2])))
    return rec


def run(out: Path, suites: list[str], n: int, robot, methods: list[str], time_limit_s: float, *,
        size_px: int | None = None, resume: bool = False, planner_kwargs: dict | None = None,
        verbose: bool = True, sampling_limit_s: float = SAMPLING_LIMIT_S) -> str:
    """Run every method on every suite's queries; append records; return the summary text."""
    from cprpn.fsutil import atomic_write
    from cprpn.planning.registry import get_planner

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    results = out / "results.jsonl"
    done: set[tuple[str, str]] = set()
    if resume and results.exists():
        done = {(r["method"], r["pid"]) for r in _read(results)}
    elif results.exists():
        results.unlink()
    queries = [q for s in suites for q in make_queries(s, n, robot, size_px)]
    if not queries:
        raise ConfigError("no queries: the maps left no room for the robot's poses")
    methods = sorted(methods, key=lambda m: m != REFERENCE)  # the reference first: the race's target
    for name in methods:
        planner = get_planner(name, **(planner_kwargs or {}).get(name, {}))
        solve_one(planner, queries[0], robot, time_limit_s)  # warm-up: kernels, network, tables
        ref = {r["pid"]: r for r in (_read(results) if results.exists() else [])
               if r["method"] == REFERENCE and r["status"] == "ok"}
        for q in queries:
            if (name, q.pid) in done:
                continue
            if is_sampling(name) and q.pid in ref:
                rec = {"method": name, **solve_one(planner, q, robot, sampling_limit_s,
                                                   target_px=TARGET_RATIO * ref[q.pid]["length_px"])}
            else:
                rec = {"method": name, **solve_one(planner, q, robot, time_limit_s)}
            with open(results, "a", encoding="utf-8") as fh:
                fh.write(json.dumps(rec) + "\n")
            if verbose:
                t = rec["time_s"] * 1e3 if rec["time_s"] is not None else float("nan")
                print(f"{name:14s} {q.pid:22s} {rec['status']:10s} {t:8.1f} ms  rung {rec['rung']}  "
                      f"valid {rec.get('valid')}", flush=True)
    records = _read(results)
    text = summarize(records, robot, time_limit_s)
    atomic_write(out / "summary.md", text)
    if len({r["suite"] for r in records if r["suite"].startswith("large-")}) >= 2:
        plot_time_vs_size(records, out / "time_vs_size.png")
    return text


def _read(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def _median(v: list[float]) -> float:
    return statistics.median(v) if v else float("nan")


def summarize(records: list[dict], robot, time_limit_s: float) -> str:
    """Markdown: per suite and method success, time, length, cusps, clearance, validator; and the
    issue-20 comparison of each method with full-map ``hybrid-astar`` on the queries it solved."""
    lines = [f"robot: {json.dumps(robot.to_dict())}, time limit {time_limit_s:g} s", ""]
    for suite in sorted({r["suite"] for r in records}):
        rs = [r for r in records if r["suite"] == suite]
        lines += [f"### {suite} ({len({r['pid'] for r in rs})} queries)", "",
                  "| method | success | time median (ms) | time p90 (ms) | length median (px) | cusps median | "
                  "min clearance median (px) | rung 0 | validator |", "|---|---|---|---|---|---|---|---|---|"]
        by = {}
        for r in rs:
            by.setdefault(r["method"], {})[r["pid"]] = r
        for m, recs in by.items():
            ok = [r for r in recs.values() if r["status"] == "ok"]
            ts = sorted(r["time_s"] * 1e3 for r in ok)
            p90 = ts[min(len(ts) - 1, int(math.ceil(0.9 * len(ts))) - 1)] if ts else float("nan")
            rung0 = sum(1 for r in ok if r["rung"] in (0, None))
            lines.append(f"| {m} | {len(ok)}/{len(recs)} | {_median(ts):.1f} | {p90:.1f} | "
                         f"{_median([r['length_px'] for r in ok]):.1f} | {_median([r['cusps'] for r in ok]):.0f} | "
                         f"{_median([r['clearance_px'] for r in ok]):.2f} | {rung0}/{len(ok)} | "
                         f"{sum(1 for r in ok if r.get('valid'))}/{len(ok)} |")
        base = by.get(REFERENCE)
        if base:
            solved = {p for p, r in base.items() if r["status"] == "ok"}
            lines += ["", f"against full-map hybrid-astar on the {len(solved)} queries it solved:", "",
                      "| method | solved | speed-up (median time ratio) | speed-up (ratio of medians) | "
                      "length ratio median |", "|---|---|---|---|---|"]
            for m, recs in by.items():
                if recs is base:  # the reference itself
                    continue
                both = [p for p in solved if recs.get(p, {}).get("status") == "ok"]
                ratios = [base[p]["time_s"] / recs[p]["time_s"] for p in both]
                rom = _median([base[p]["time_s"] for p in both]) / _median([recs[p]["time_s"] for p in both]) \
                    if both else float("nan")
                lr = [recs[p]["length_px"] / base[p]["length_px"] for p in both]
                lines.append(f"| {m} | {len(both)}/{len(solved)} | {_median(ratios):.2f}x | {rom:.2f}x | "
                             f"{_median(lr):.3f} |")
        race = {m: recs for m, recs in by.items() if is_sampling(m)}
        if race:
            lines += ["", f"OMPL race to {TARGET_RATIO:g} x the hybrid-astar length (never reached: counted at "
                          "the limit):", "", "| method | reached | time to target median (s) | "
                          "time to first median (s) | against rs-rrtstar (ratio of medians) |", "|---|---|---|---|---|"]
            medians = {m: _median([_race_time(r) for r in recs.values() if "target_px" in r])
                       for m, recs in race.items()}
            for m, recs in race.items():
                raced = [r for r in recs.values() if "target_px" in r]
                reached = sum(1 for r in raced if r.get("time_to_target_s") is not None)
                base = medians.get("rs-rrtstar", float("nan"))
                lines.append(f"| {m} | {reached}/{len(raced)} | {medians[m]:.2f} | "
                             f"{_median([r['time_to_first_s'] for r in raced if r.get('time_to_first_s') is not None]):.2f}"
                             f" | {base / medians[m] if medians[m] > 0 else float('nan'):.2f}x |")
        lines.append("")
    return "\n".join(lines) + "\n"


def _race_time(r: dict) -> float:
    """Seconds a sampling record took to reach its target (its limit when it never did)."""
    t = r.get("time_to_target_s")
    return float(t) if t is not None and r["status"] == "ok" else float(r["limit_s"])


def plot_time_vs_size(records: list[dict], path: Path) -> Path:
    """Median planning time (solved queries) against map side, one line per method, for the
    ``large-N`` suites of ``records`` (log-log): full map against corridor as maps grow."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from cprpn.fsutil import atomic_path

    large = [r for r in records if r["suite"].startswith("large-") and r["status"] == "ok"]
    fig, ax = plt.subplots(figsize=(5.5, 3.8))
    for m in sorted({r["method"] for r in large}):
        sides = sorted({r["size_px"] for r in large if r["method"] == m})
        ax.plot(sides, [1e3 * _median([r["time_s"] for r in large if r["method"] == m and r["size_px"] == n])
                        for n in sides], marker="o", label=m)
    ax.set_xscale("log")
    ax.set_yscale("log")
    sides = sorted({r["size_px"] for r in large})
    ax.set_xticks(sides, [f"{n}²" for n in sides])
    ax.minorticks_off()
    ax.set_xlabel("map side (px, 0.05 m/px)")
    ax.set_ylabel("median time to a path (ms)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=120)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> int:
    """``python -m cprpn.bench.kinematic`` (the same options as ``cprpn bench --robot``)."""
    import argparse

    from cprpn.kinematics.robot import robot_from_options

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robot", choices=["car", "dubins"], default="car")
    ap.add_argument("--turning-radius", type=float, default=None)
    ap.add_argument("--footprint", type=float, nargs="+", default=list(DEFAULT_FOOTPRINT_M))
    ap.add_argument("--suite", nargs="+", default=["dense"])
    ap.add_argument("--n", type=int, default=50)
    ap.add_argument("--size", type=int, default=None)
    ap.add_argument("--methods", nargs="+", default=list(DEFAULT_METHODS))
    ap.add_argument("--time-limit", type=float, default=DEFAULT_TIME_LIMIT_S)
    ap.add_argument("--sampling-limit", type=float, default=SAMPLING_LIMIT_S)
    ap.add_argument("--heuristic-weight", type=float, default=None)
    ap.add_argument("--out", default="out/bench-kinematic")
    ap.add_argument("--resume", action="store_true")
    ap.add_argument("-q", "--quiet", action="store_true")
    a = ap.parse_args(argv)
    robot = robot_from_options(a.robot, a.turning_radius, tuple(a.footprint))
    kw = {} if a.heuristic_weight is None else {m: {"heuristic_weight": a.heuristic_weight} for m in a.methods}
    t0 = time.perf_counter()
    print(run(Path(a.out), a.suite, a.n, robot, a.methods, a.time_limit, size_px=a.size, resume=a.resume,
              planner_kwargs=kw, verbose=not a.quiet, sampling_limit_s=a.sampling_limit))
    print(f"bench took {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
