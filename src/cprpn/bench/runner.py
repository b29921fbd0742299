"""Run methods on suites: same problems for all, parallel, shardable, resumable, mergeable.

Out-folder layout (everything needed to recompute any reported number)::

    OUT/bench.json          the problem spec, the runs made in this folder, skipped methods
    OUT/problems.jsonl      the problems, one JSON object a line (see suites.Problem)
    OUT/results/*.jsonl     one line per (method, problem) attempt, appended as it finishes
    OUT/regions/M/P.npz     region + path of the example problems (for the examples figure)
    OUT/report/             README.md, tables, figures, merged results (see report.py)

Protocol: each worker builds a method's planner once (the model loads once) and warms it up with
untimed solves of its first problem (``warmup``, at least ``spec.warmup_runs``, more while still
getting faster; methods with ``warmup="shape"`` also on each new map shape, since a network
backend may compile per input shape); then it times every problem. Finished (method, problem)
pairs found in ``results/`` are skipped, so an interrupted run continues with ``--resume``.
Shard ``i/n`` takes problems ``k`` with ``k % n == i`` of the common list; ``merge`` joins shard
folders.

Memory: ``mem_peak_mb`` is the peak resident-set growth during one solve, measured by resetting
the kernel's high-water mark (``/proc/self/clear_refs`` = 5) before the call and reading
``VmHWM - VmRSS(before)`` after it; it covers numpy, numba, OMPL and torch alike. Where that
interface is missing it falls back to the growth of ``getrusage(RUSAGE_SELF).ru_maxrss`` since the
method was built (a per-method, monotone figure); ``mem_mode`` in each record says which.
``mem_build_mb`` is the resident growth from building the planner (model weights etc.).
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import platform
import re
import shutil
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field, replace
from multiprocessing import get_context
from pathlib import Path

import numpy as np

from cprpn.bench import suites as S
from cprpn.bench.methods import (BuiltMethod, MethodSpec, MethodUnavailable, ablation_method,
                                 get_method, method_names, quick_method_names)
from cprpn.errors import ConfigError

BENCH_VERSION = 1
QUICK_N, FULL_N = 2, 100
QUICK_TIME_LIMIT_S, FULL_TIME_LIMIT_S = 0.5, 90.0


@dataclass
class BenchConfig:
    """Every option of one ``cprpn bench`` run; None means "the mode's default"."""

    out: Path
    suites: list[str] | None = None  # None: dense, sparse and (when its maps are found) real
    suite_dirs: list[str] = field(default_factory=list)
    maps_dir: str | None = None
    methods: list[str] | None = None
    n: int | None = None
    quick: bool = False
    workers: int = 1
    shard: tuple[int, int] = (0, 1)
    resume: bool = False
    fresh: bool = False
    time_limit_s: float | None = None
    weights: str | None = None
    backend: str | None = None
    ablations: dict[str, str] = field(default_factory=dict)
    ablation_base: str = "cprpn"
    seed: int = 0
    size_px: int | None = None
    pairs_per_map: int = 1
    warmup: int = 1
    halfwidth_px: float = 10.0
    n_examples: int = 2
    report: bool = True
    verbose: bool = True

    def resolved(self) -> "BenchConfig":
        c = BenchConfig(**{k: getattr(self, k) for k in self.__dataclass_fields__})
        c.out = Path(c.out)
        c.n = c.n if c.n is not None else (QUICK_N if c.quick else FULL_N)
        c.time_limit_s = c.time_limit_s if c.time_limit_s is not None else (
            QUICK_TIME_LIMIT_S if c.quick else FULL_TIME_LIMIT_S)
        if c.methods is None:
            c.methods = quick_method_names() if c.quick else method_names()
        if not (0 <= c.shard[0] < c.shard[1]):
            raise ConfigError(f"--shard must be i/n with 0 <= i < n, got {c.shard[0]}/{c.shard[1]}")
        if c.workers < 1:
            raise ConfigError(f"--workers must be at least 1, got {c.workers}")
        if not (math.isfinite(c.time_limit_s) and c.time_limit_s > 0):
            raise ConfigError(f"--time-limit must be a positive number of seconds, got {c.time_limit_s}")
        if c.warmup < 0:
            raise ConfigError(f"--warmup must be >= 0, got {c.warmup}")
        if c.resume and c.fresh:
            raise ConfigError("--resume and --fresh contradict each other")
        return c


def parse_shard(text: str) -> tuple[int, int]:
    """'i/n' -> (i, n)."""
    m = re.fullmatch(r"\s*(\d+)\s*/\s*(\d+)\s*", str(text))
    if not m or not (0 <= int(m.group(1)) < int(m.group(2))):
        raise ConfigError(f"--shard must look like i/n with 0 <= i < n, got {text!r}")
    return int(m.group(1)), int(m.group(2))


# --------------------------------------------------------------------------------------------
# files


def _write_json(path: Path, obj) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(obj, indent=1, sort_keys=True, default=str) + "\n")
    os.replace(tmp, path)


def read_bench_json(out: Path) -> dict | None:
    p = Path(out) / "bench.json"
    return json.loads(p.read_text()) if p.is_file() else None


def file_sha(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def iter_result_lines(out: Path):
    """Every complete result record under OUT/results (a torn last line is ignored)."""
    rdir = Path(out) / "results"
    if not rdir.is_dir():
        return
    for f in sorted(rdir.glob("*.jsonl")):
        with open(f) as fh:
            for line in fh:
                if not line.endswith("\n"):
                    continue  # interrupted mid-write: this pair will be redone
                try:
                    yield json.loads(line)
                except json.JSONDecodeError:
                    continue


def finished_pairs(out: Path) -> set[tuple[str, str]]:
    return {(r["method"], r["problem"]) for r in iter_result_lines(out)}


def safe_name(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", text)


def region_file(out: Path, method: str, problem_id: str) -> Path:
    return Path(out) / "regions" / safe_name(method) / (safe_name(problem_id) + ".npz")


# --------------------------------------------------------------------------------------------
# memory


def _proc_status_kb(*keys: str) -> dict[str, int]:
    out = {}
    with open("/proc/self/status") as f:
        for line in f:
            k, _, v = line.partition(":")
            if k in keys:
                out[k] = int(v.split()[0])
    return out


class MemoryProbe:
    """Peak resident growth of one call (see the module docstring for the two modes)."""

    def __init__(self) -> None:
        self.mode = "vmhwm"
        try:
            self._reset()
            _proc_status_kb("VmHWM", "VmRSS")["VmHWM"]
        except (OSError, KeyError, ValueError):
            self.mode = "ru_maxrss"
        self._base_maxrss = self._maxrss_kb()

    @staticmethod
    def _reset() -> None:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")

    @staticmethod
    def _maxrss_kb() -> int:
        import resource

        r = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        return r // 1024 if sys.platform == "darwin" else r

    def rss_mb(self) -> float | None:
        try:
            return _proc_status_kb("VmRSS")["VmRSS"] / 1024.0
        except (OSError, KeyError):
            return None

    def mark_build(self) -> None:
        self._base_maxrss = self._maxrss_kb()

    def before(self) -> int:
        if self.mode == "vmhwm":
            self._reset()
            return _proc_status_kb("VmRSS")["VmRSS"]
        return self._base_maxrss

    def after(self, token: int) -> float:
        if self.mode == "vmhwm":
            return max(0, _proc_status_kb("VmHWM")["VmHWM"] - token) / 1024.0
        return max(0, self._maxrss_kb() - token) / 1024.0


# --------------------------------------------------------------------------------------------
# one attempt -> one record


def _scalar_info(info: dict) -> dict:
    keep = {}
    for k, v in (info or {}).items():
        if isinstance(v, (bool, int, float, str)) or v is None:
            keep[str(k)] = v
        elif isinstance(v, (np.integer, np.floating, np.bool_)):
            keep[str(k)] = v.item()
    return keep


def _validate(free, path, start, goal) -> tuple[bool | None, str]:
    try:
        from cprpn.planning.validate import validate_path
    except ModuleNotFoundError:
        return None, "validator unavailable"
    rep = validate_path(free, path, start, goal)
    return bool(rep.ok), str(getattr(rep, "reason", "") or "")


def make_record(method: str, problem: S.Problem, attempt, free: np.ndarray, mem_peak_mb,
                mem_mode: str, mem_build_mb, shard: tuple[int, int]) -> dict:
    """The flat, JSON-ready record of one attempt (the unit every report number comes from)."""
    r = attempt.result
    success = bool(r.success)
    valid, reason = (None, "")
    length = None
    if success:
        valid, reason = _validate(free, r.path, problem.start, problem.goal)
        length = float(r.length_px)
    if problem.reachable:
        correct = success and valid is not False
    else:
        correct = r.status == "no_path"
        if success:
            valid, reason = False, "returned a path where none exists"
    total = float(r.timings.get("total", attempt.e2e_s))
    # one definition of region size for every method: pixels of region & free (what a planner
    # confined to the region can search; metrics_seg.region_size), whatever the planner counts
    if attempt.region is not None:
        region_px = int(np.count_nonzero(np.asarray(attempt.region, dtype=bool) & free))
    else:
        region_px = None if r.region_px is None else int(r.region_px)
    # in-region: solved on rung 0 of a ladder, or (no ladder) solved inside the given region
    if r.rung is not None:
        in_region = bool(correct and problem.reachable and r.rung == 0)
    elif attempt.region is not None:
        in_region = bool(correct and problem.reachable)
    else:
        in_region = None
    ratio = length / problem.ref_length if (length is not None and problem.ref_length) else None
    return {
        "method": method, "problem": problem.id, "suite": problem.suite,
        "expected": problem.expected, "status": r.status, "success": success,
        "correct": bool(correct), "valid": valid, "valid_reason": reason,
        "e2e_s": attempt.e2e_s, "total_s": total, "inference_s": attempt.inference_s,
        "planner_s": max(attempt.e2e_s - attempt.inference_s, 0.0), "region_s": attempt.region_s,
        "rung": r.rung, "in_region": in_region, "region_px": region_px,
        "planner_region_px": None if r.region_px is None else int(r.region_px),
        "length_px": length, "ref_length": problem.ref_length, "grid_length": problem.grid_length,
        "length_ratio": ratio, "mem_peak_mb": mem_peak_mb, "mem_mode": mem_mode,
        "mem_build_mb": mem_build_mb,
        "path": np.asarray(r.path, dtype=float).round(3).tolist() if success else [],
        "info": _scalar_info(r.info), "shard": f"{shard[0]}/{shard[1]}", "pid": os.getpid(),
    }


def _error_record(method: str, problem: S.Problem, exc: BaseException, shard) -> dict:
    return {"method": method, "problem": problem.id, "suite": problem.suite,
            "expected": problem.expected, "status": "error", "success": False, "correct": False,
            "valid": None, "valid_reason": f"{type(exc).__name__}: {exc}", "e2e_s": None,
            "total_s": None, "inference_s": None, "planner_s": None, "region_s": None,
            "rung": None, "in_region": None, "region_px": None, "planner_region_px": None,
            "length_px": None,
            "ref_length": problem.ref_length,
            "grid_length": problem.grid_length, "length_ratio": None, "mem_peak_mb": None,
            "mem_mode": None, "mem_build_mb": None, "path": [], "info": {},
            "shard": f"{shard[0]}/{shard[1]}", "pid": os.getpid()}


def _save_region(out: Path, method: str, problem: S.Problem, free: np.ndarray,
                 region: np.ndarray | None, path: np.ndarray) -> None:
    f = region_file(out, method, problem.id)
    f.parent.mkdir(parents=True, exist_ok=True)
    tmp = f.with_name(f.stem + ".tmp.npz")
    arrays = {"path": np.asarray(path, dtype=float)}
    if region is not None:
        region = np.asarray(region, dtype=bool) & free  # what the planner could search
        arrays["region_bits"] = np.packbits(region)
        arrays["region_shape"] = np.asarray(region.shape)
    np.savez_compressed(tmp, **arrays)
    os.replace(tmp, f)


# --------------------------------------------------------------------------------------------
# worker side

_BUILT: dict[tuple, tuple[BuiltMethod, float | None]] = {}
_PROBLEMS: dict[str, dict[str, S.Problem]] = {}
_PROBE: MemoryProbe | None = None


def _problems_by_id(path: str) -> dict[str, S.Problem]:
    if path not in _PROBLEMS:
        _PROBLEMS[path] = {p.id: p for p in S.read_problems(Path(path))}
    return _PROBLEMS[path]


def run_task(task: dict) -> dict:
    """Run one method on a list of problems, appending records to this process's results file.

    Runs in a worker process (or in-process for --workers 1). Returns a short summary.
    """
    global _PROBE
    spec: MethodSpec = task["spec"]
    out = Path(task["out"])
    shard = tuple(task["shard"])
    probs = _problems_by_id(str(out / "problems.jsonl"))
    problems = [probs[i] for i in task["problems"]]
    if _PROBE is None:
        _PROBE = MemoryProbe()
    opts = {k: task[k] for k in ("time_limit_s", "weights", "backend", "threads", "halfwidth_px")}
    key = (spec.name, json.dumps(spec.kwargs, sort_keys=True, default=str),
           json.dumps(opts, sort_keys=True))
    t_start = time.perf_counter()
    if key not in _BUILT:
        rss0 = _PROBE.rss_mb()
        try:
            built = BuiltMethod(spec, **opts)
        except MethodUnavailable as e:
            return {"method": spec.name, "done": 0, "skipped": str(e)}
        rss1 = _PROBE.rss_mb()
        _BUILT[key] = (built, None if rss0 is None else max(rss1 - rss0, 0.0))
        _PROBE.mark_build()
        _warm_up(built, problems[0], task["warmup"])
    built, build_mb = _BUILT[key]
    examples = set(task["examples"])
    rfile = out / "results" / f"shard{shard[0]}of{shard[1]}-{os.getpid()}.jsonl"
    rfile.parent.mkdir(parents=True, exist_ok=True)
    errors = 0
    _terminate_torn_line(rfile)
    with open(rfile, "a") as fh:
        for p in problems:
            free = S.problem_free(p)
            if built.spec.warmup == "shape" and free.shape not in built.warmed_shapes:
                _warm_up(built, p, task["warmup"])
            token = _PROBE.before()
            try:
                attempt = built.run(free, p)
            except Exception as e:  # recorded as a failure of this method, never hidden
                rec = _error_record(spec.name, p, e, shard)
                errors += 1
            else:
                peak = _PROBE.after(token)
                rec = make_record(spec.name, p, attempt, free, round(peak, 3), _PROBE.mode,
                                  None if build_mb is None else round(build_mb, 3), shard)
                if p.id in examples:
                    _save_region(out, spec.name, p, free, built.display_region(free, p, attempt),
                                 attempt.result.path)
            fh.write(json.dumps(rec) + "\n")
            fh.flush()
    return {"method": spec.name, "done": len(problems), "errors": errors, "skipped": None,
            "seconds": time.perf_counter() - t_start}


def _terminate_torn_line(path: Path) -> None:
    """End a line an interrupted run left half-written, so appended records start clean."""
    if path.is_file() and path.stat().st_size:
        with open(path, "rb+") as f:
            f.seek(-1, os.SEEK_END)
            if f.read(1) != b"\n":
                f.write(b"\n")


MAX_WARMUP_RUNS = 8


def _warm_up(built: BuiltMethod, problem: S.Problem, times: int) -> None:
    """Untimed solves (JIT compiles, first inference, per-shape backend builds) before timing.

    At least ``max(times, spec.warmup_runs)`` solves (none when ``times`` is 0), then more while
    the last one still ran much faster (> 1.5x) than the one before it (up to MAX_WARMUP_RUNS):
    torch's CPU backends take a few calls to settle.
    """
    free = S.problem_free(problem)
    least = 0 if int(times) <= 0 else max(int(times), built.spec.warmup_runs)
    took: list[float] = []
    for i in range(MAX_WARMUP_RUNS if least else 0):
        try:
            took.append(built.run(free, problem).e2e_s)
        except Exception:  # the timed run will record the failure
            break
        if i + 1 >= least and (len(took) < 2 or took[-1] > took[-2] / 1.5):
            break
    built.warmed_shapes.add(free.shape)


def _init_worker(threads: int) -> None:
    os.environ["OMP_NUM_THREADS"] = str(threads)
    os.environ["MKL_NUM_THREADS"] = str(threads)


# --------------------------------------------------------------------------------------------
# main side


def problem_spec(cfg: BenchConfig, specs: list[S.SuiteSpec]) -> dict:
    return {"version": BENCH_VERSION, "suites": [s.to_dict() for s in specs]}


def _prepare_out(cfg: BenchConfig, spec: dict) -> list[S.Problem]:
    out = cfg.out
    out.mkdir(parents=True, exist_ok=True)
    meta = read_bench_json(out)
    has_results = any(True for _ in iter_result_lines(out))
    if cfg.fresh:
        for sub in ("results", "regions", "report"):
            shutil.rmtree(out / sub, ignore_errors=True)
        for name in ("problems.jsonl", "bench.json"):
            (out / name).unlink(missing_ok=True)
        meta, has_results = None, False
    if meta is not None and meta.get("problem_spec") != spec:
        raise ConfigError(f"{out} holds a bench with different problems (suites, n, seed or mode); "
                          "use another --out or pass --fresh to start over")
    if has_results and not cfg.resume:
        raise ConfigError(f"{out} already holds results; pass --resume to continue them "
                          "or --fresh to start over")
    pfile = out / "problems.jsonl"
    if meta is not None and pfile.is_file() and meta.get("problems_sha") == file_sha(pfile):
        return S.read_problems(pfile)
    problems = S.build_problems([S.SuiteSpec(**d) for d in spec["suites"]])
    S.write_problems(pfile, problems)
    _write_json(out / "bench.json", {"problem_spec": spec, "problems_sha": file_sha(pfile),
                                     "runs": (meta or {}).get("runs", []),
                                     "skipped": (meta or {}).get("skipped", {})})
    return problems


def _method_specs(cfg: BenchConfig, suite_names: list[str]) -> list[MethodSpec]:
    specs = [get_method(m) for m in cfg.methods]
    if len({s.name for s in specs}) != len(specs):
        raise ConfigError("a method is listed twice in --methods")
    abl_suite = "dense" if "dense" in suite_names else suite_names[0]
    for name, ckpt in cfg.ablations.items():
        spec = ablation_method(name, ckpt, cfg.ablation_base)
        specs.append(replace(spec, suites=(abl_suite,)))
    return specs


def method_info(spec: MethodSpec, cfg: BenchConfig) -> dict:
    """What the report needs to know about a method, stored in bench.json."""
    weights = spec.kwargs.get("weights") or (cfg.weights if spec.weights_kw else None)
    return {"kind": spec.kind, "region": spec.region, "paper_row": spec.paper_row,
            "uses_region": spec.uses_region, "description": spec.description,
            "planner": spec.planner, "weights": None if weights is None else str(weights),
            "kwargs": {k: str(v) if isinstance(v, os.PathLike) else v for k, v in spec.kwargs.items()}}


def _chunks(items: list, k: int) -> list[list]:
    if not items:
        return []
    k = max(1, min(k, len(items)))
    size = math.ceil(len(items) / k)
    return [items[i:i + size] for i in range(0, len(items), size)]


def example_ids(problems: list[S.Problem], n_examples: int) -> list[str]:
    """The first ``n_examples`` reachable problems of each suite (drawn in the examples figure)."""
    out, count = [], {}
    for p in problems:
        if p.reachable and count.get(p.suite, 0) < n_examples:
            out.append(p.id)
            count[p.suite] = count.get(p.suite, 0) + 1
    return out


def run_bench(config: BenchConfig) -> dict:
    """Run a benchmark into ``config.out`` and (by default) render its report; returns a summary."""
    cfg = config.resolved()
    if cfg.suites is None:
        cfg.suites = ["dense", "sparse"] + (["real"] if cfg.maps_dir or S.default_maps_dir() else [])
        if "real" not in cfg.suites and cfg.verbose:
            print("bench: no real maps found (set --maps-dir or CPRPN_MAPS_DIR); running dense "
                  "and sparse only", flush=True)
    specs = S.suite_specs(cfg.suites, cfg.n, quick=cfg.quick, seed=cfg.seed, size_px=cfg.size_px,
                          pairs_per_map=cfg.pairs_per_map, maps_dir=cfg.maps_dir,
                          suite_dirs=cfg.suite_dirs)
    spec = problem_spec(cfg, specs)
    t0 = time.perf_counter()
    problems = _prepare_out(cfg, spec)
    t_problems = time.perf_counter() - t0
    i, n = cfg.shard
    mine = [p for k, p in enumerate(problems) if k % n == i]
    methods = _method_specs(cfg, [s.name for s in specs])
    done = finished_pairs(cfg.out)
    examples = example_ids(problems, cfg.n_examples)
    tasks = []
    for m in methods:
        pending = [p.id for p in mine if (m.name, p.id) not in done
                   and (m.suites is None or p.suite in m.suites)]
        for chunk in _chunks(pending, cfg.workers):
            tasks.append({"spec": m, "out": str(cfg.out), "problems": chunk, "shard": cfg.shard,
                          "time_limit_s": cfg.time_limit_s, "weights": cfg.weights,
                          "backend": cfg.backend, "threads": _threads_per_worker(cfg.workers),
                          "halfwidth_px": cfg.halfwidth_px, "warmup": cfg.warmup,
                          "examples": [e for e in examples if e in set(chunk)]})
    if cfg.verbose:
        print(f"bench: {len(problems)} problems ({len(mine)} in shard {i}/{n}), "
              f"{len(methods)} methods, {len(tasks)} tasks, {cfg.workers} worker(s); "
              f"problems ready in {t_problems:.1f} s", flush=True)
    load0 = _loadavg()
    summaries = _execute(tasks, cfg)
    skipped = {s["method"]: s["skipped"] for s in summaries if s.get("skipped")}
    meta = read_bench_json(cfg.out) or {}
    prev_skipped = {k: v for k, v in meta.get("skipped", {}).items() if k not in {m.name for m in methods}}
    run = {"started": time.strftime("%Y-%m-%dT%H:%M:%S"), "methods": [m.name for m in methods],
           "shard": f"{i}/{n}", "workers": cfg.workers, "time_limit_s": cfg.time_limit_s,
           "quick": cfg.quick, "weights": cfg.weights, "backend": cfg.backend,
           "ablations": cfg.ablations,
           "warmup": cfg.warmup, "halfwidth_px": cfg.halfwidth_px,
           "seconds": round(time.perf_counter() - t0, 2), "host": _host_info(cfg.workers),
           "loadavg_1min": [load0, _loadavg()]}  # other processes competing for the CPUs
    meta.update(runs=meta.get("runs", []) + [run], skipped={**prev_skipped, **skipped},
                methods={**meta.get("methods", {}), **{m.name: method_info(m, cfg) for m in methods}})
    _write_json(cfg.out / "bench.json", meta)
    report_dir = None
    if cfg.report:
        from cprpn.bench.report import write_report

        report_dir = write_report(cfg.out)
    return {"out": str(cfg.out), "problems": len(problems), "shard_problems": len(mine),
            "tasks": len(tasks), "skipped": skipped, "report": str(report_dir) if report_dir else None,
            "seconds": time.perf_counter() - t0}


def _threads_per_worker(workers: int) -> int | None:
    """Intra-op threads per worker: all cores for one worker (None = library default), else a share."""
    return None if workers == 1 else max(1, (os.cpu_count() or 1) // workers)


def _execute(tasks: list[dict], cfg: BenchConfig) -> list[dict]:
    results = []
    if cfg.workers == 1:
        for t in tasks:
            results.append(_log(run_task(t), cfg))
        return results
    threads = _threads_per_worker(cfg.workers)
    with ProcessPoolExecutor(cfg.workers, mp_context=get_context("spawn"),
                             initializer=_init_worker, initargs=(threads,)) as pool:
        for res in pool.map(run_task, tasks):
            results.append(_log(res, cfg))
    return results


def _log(summary: dict, cfg: BenchConfig) -> dict:
    if cfg.verbose:
        if summary.get("skipped"):
            print(f"  {summary['method']}: skipped ({summary['skipped']})", flush=True)
        else:
            err = f", {summary['errors']} errors" if summary.get("errors") else ""
            print(f"  {summary['method']}: {summary['done']} problems in {summary['seconds']:.1f} s{err}",
                  flush=True)
    return summary


def _loadavg() -> float | None:
    try:
        return round(os.getloadavg()[0], 2)
    except (OSError, AttributeError):
        return None


def _host_info(workers: int) -> dict:
    return {"python": platform.python_version(), "machine": platform.machine(),
            "processor": platform.processor(), "cpus": os.cpu_count(), "workers": workers,
            "system": platform.system()}


def merge_dirs(dirs: list[str | Path], out: str | Path, report: bool = True) -> dict:
    """Join shard folders into ``out``: same problems required; results concatenated, deduplicated."""
    dirs = [Path(d) for d in dirs]
    out = Path(out)
    if not dirs:
        raise ConfigError("bench merge needs at least one folder")
    metas = []
    for d in dirs:
        m = read_bench_json(d)
        if m is None or not (d / "problems.jsonl").is_file():
            raise ConfigError(f"{d} is not a bench folder (no bench.json / problems.jsonl)")
        metas.append(m)
    if any(m["problem_spec"] != metas[0]["problem_spec"] or m["problems_sha"] != metas[0]["problems_sha"]
           for m in metas):
        raise ConfigError("the folders hold different problem sets; only shards of one bench can be merged")
    out.mkdir(parents=True, exist_ok=True)
    if out.resolve() not in {d.resolve() for d in dirs}:
        if any(True for _ in iter_result_lines(out)):
            raise ConfigError(f"{out} already holds results; merge into an empty folder")
        shutil.copyfile(dirs[0] / "problems.jsonl", out / "problems.jsonl")
    seen: dict[tuple[str, str], dict] = {}
    for d in dirs:
        for rec in iter_result_lines(d):
            seen[(rec["method"], rec["problem"])] = rec
    (out / "results").mkdir(exist_ok=True)
    merged = out / "results" / "merged.jsonl"
    tmp = merged.with_name("merged.jsonl.tmp")
    with open(tmp, "w") as f:
        for rec in seen.values():
            f.write(json.dumps(rec) + "\n")
    for old in (out / "results").glob("*.jsonl"):
        if old != merged:
            old.unlink()
    os.replace(tmp, merged)
    for d in dirs:
        if d.resolve() != out.resolve() and (d / "regions").is_dir():
            shutil.copytree(d / "regions", out / "regions", dirs_exist_ok=True)
    skipped, methods = {}, {}
    for m in metas:
        skipped.update(m.get("skipped", {}))
        methods.update(m.get("methods", {}))
    done_methods = {k[0] for k in seen}
    skipped = {k: v for k, v in skipped.items() if k not in done_methods}
    _write_json(out / "bench.json", {"problem_spec": metas[0]["problem_spec"],
                                     "problems_sha": metas[0]["problems_sha"],
                                     "runs": [r for m in metas for r in m.get("runs", [])],
                                     "skipped": skipped, "methods": methods,
                                     "merged_from": [str(d) for d in dirs]})
    report_dir = None
    if report:
        from cprpn.bench.report import write_report

        report_dir = write_report(out)
    return {"out": str(out), "records": len(seen), "report": str(report_dir) if report_dir else None}
