"""Run methods on suites: same problems for all, parallel, shardable, resumable.

The output folder's layout and files are :mod:`cprpn.bench.store`'s; one attempt becomes one
:class:`cprpn.bench.record.ResultRecord`; memory is measured by :mod:`cprpn.bench.memory`. The
report is a separate step (:func:`cprpn.bench.report.write_report`, called by the CLI after a run
or a merge), so this module never imports it.

Protocol: each worker builds a method's planner once (the model loads once) and warms it up with
untimed solves of its first problem (``warmup``, at least ``spec.warmup_runs``, more while still
getting faster; methods with ``warmup="shape"`` also on each new map shape, since a network
backend may compile per input shape); then it times every problem. Finished (method, problem)
pairs found in ``results/`` are skipped, so an interrupted run continues with ``--resume``.
Shard ``i/n`` takes problems ``k`` with ``k % n == i`` of the common list; ``merge`` joins shard
folders (:func:`cprpn.bench.store.merge_dirs`).

A method that cannot run here is skipped with one line saying why (recorded in bench.json and the
report): an optional module it needs is missing (its inference backend's, checked before any work,
or one a solve imports, naming the pip extra), or its planner cannot be built (bad weights). When
no method can run, :func:`run_bench` raises MethodUnavailable (the CLI: exit 1, one line) rather
than leave a report of nothing that looks like a finished bench.
"""
from __future__ import annotations

import json
import math
import os
import platform
import re
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field, replace
from multiprocessing import get_context
from pathlib import Path

from cprpn.bench import store
from cprpn.bench import suites as S
from cprpn.bench.contention import Contention
from cprpn.bench.memory import MemoryProbe
from cprpn.bench.methods import (BuiltMethod, MethodSpec, MethodUnavailable, ablation_method,
                                 get_method, method_names, quick_method_names)
from cprpn.bench.record import error_record, make_record
from cprpn.errors import ConfigError
from cprpn.models.backends import install_hint, missing_backend  # torch-free: the extras' rule


BENCH_VERSION = 1
QUICK_N, FULL_N = 2, 100
QUICK_TIME_LIMIT_S, FULL_TIME_LIMIT_S = 0.5, 90.0


@dataclass
class BenchConfig:
    """Every option of one ``cprpn bench`` run; None means "the mode's default"."""

    out: Path
    suites: list[str] | None = None  # None: dense, sparse and (when its maps are found) real;
                                     # "large": one suite per size of ``sizes``
    suite_dirs: list[str] = field(default_factory=list)
    maps_dir: str | None = None
    methods: list[str] | None = None
    n: int | None = None             # per suite but large (None: the mode's default)
    large_n: int | None = None       # per size of the large suite (None: suites.LARGE_N)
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
    sizes: list[int] | None = None   # map sides of the large suite (None: suites.LARGE_SIZES_PX)
    pairs_per_map: int = 1
    contention: int = 0              # busy processes started beside the run (0: quiet)
    warmup: int = 1
    halfwidth_px: float = 10.0
    n_examples: int = 2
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
        if isinstance(c.contention, bool) or not isinstance(c.contention, int) or c.contention < 0:
            raise ConfigError(f"--contention must be a whole number of processes >= 0, got {c.contention!r}")
        return c


def parse_shard(text: str) -> tuple[int, int]:
    """'i/n' -> (i, n)."""
    m = re.fullmatch(r"\s*(\d+)\s*/\s*(\d+)\s*", str(text))
    if not m or not (0 <= int(m.group(1)) < int(m.group(2))):
        raise ConfigError(f"--shard must look like i/n with 0 <= i < n, got {text!r}")
    return int(m.group(1)), int(m.group(2))


# --------------------------------------------------------------------------------------------
# worker side

_BUILT: dict[tuple, tuple[BuiltMethod, float | None]] = {}
_PROBLEMS: dict[str, dict[str, S.BenchQuery]] = {}
_PROBE: MemoryProbe | None = None


def _problems_by_id(path: str) -> dict[str, S.BenchQuery]:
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
    probs = _problems_by_id(str(store.problems_file(out)))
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
            return {"method": spec.name, "done": 0, "skipped": _one_line(e)}
        rss1 = _PROBE.rss_mb()
        _BUILT[key] = (built, None if rss0 is None else max(rss1 - rss0, 0.0))
        _PROBE.mark_build()
        _warm_up(built, problems[0], task["warmup"])
    built, build_mb = _BUILT[key]
    examples = set(task["examples"])
    errors = 0
    with store.ResultsAppender(out, shard) as results:
        for p in problems:
            free = S.problem_free(p)
            if built.spec.warmup == "shape" and free.shape not in built.warmed_shapes:
                _warm_up(built, p, task["warmup"])
            token = _PROBE.before()
            try:
                attempt = built.run(free, p)
            except ModuleNotFoundError as e:  # an optional module the method needs: not a failure
                return {"method": spec.name, "done": 0, "skipped": missing_module_text(e)}
            except Exception as e:  # recorded as a failure of this method, never hidden
                rec = error_record(spec.name, p, e, shard)
                errors += 1
            else:
                peak = _PROBE.after(token)
                rss = _PROBE.peak_rss_mb()
                rec = make_record(spec.name, p, attempt, free, round(peak, 3), _PROBE.mode,
                                  None if build_mb is None else round(build_mb, 3), shard,
                                  mem_rss_peak_mb=round(rss, 3))
                if p.id in examples:
                    store.save_region(out, spec.name, p.id, free,
                                      built.display_region(free, p, attempt), attempt.result.path)
            results.write(rec)
    return {"method": spec.name, "done": len(problems), "errors": errors, "skipped": None,
            "seconds": time.perf_counter() - t_start}


MAX_WARMUP_RUNS = 8


def _warm_up(built: BuiltMethod, problem: S.BenchQuery, times: int) -> None:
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
        except Exception:  # the timed run will record the failure (or the missing module)
            break
        if i + 1 >= least and (len(took) < 2 or took[-1] > took[-2] / 1.5):
            break
    built.warmed_shapes.add(free.shape)


def _one_line(e: BaseException) -> str:
    text = str(e).strip()
    return text.splitlines()[0] if text else type(e).__name__


def missing_module_text(e: ModuleNotFoundError) -> str:
    """Why a method cannot run: the missing module, and the extra that installs it if one does."""
    name = e.name or _one_line(e)
    return f"module {name!r} is not installed{install_hint(name)}"


def unavailable_reason(spec: MethodSpec, cfg: "BenchConfig") -> str | None:
    """Why ``spec`` cannot run here, found before any work (None: it can, as far as we know):
    the inference backend it would get needs an optional module that is not installed."""
    backend = spec.kwargs.get("backend")
    if backend is None and spec.network and "backend" in spec.net_options:
        backend = cfg.backend
    return missing_backend(backend)


def _init_worker(threads: int | None) -> None:
    if threads is not None:  # None: the libraries' defaults, as in a one-worker run
        os.environ["OMP_NUM_THREADS"] = str(threads)
        os.environ["MKL_NUM_THREADS"] = str(threads)


# --------------------------------------------------------------------------------------------
# main side


def problem_spec(cfg: BenchConfig, specs: list[S.SuiteSpec]) -> dict:
    return {"version": BENCH_VERSION, "suites": [s.to_dict() for s in specs]}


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
    weights = spec.kwargs.get("weights") or (cfg.weights if spec.network else None)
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


def example_ids(problems: list[S.BenchQuery], n_examples: int) -> list[str]:
    """The first ``n_examples`` reachable problems of each suite (drawn in the examples figure);
    none of the large suite (see ``BenchQuery.large``)."""
    out, count = [], {}
    for p in problems:
        if p.reachable and not p.large and count.get(p.suite, 0) < n_examples:
            out.append(p.id)
            count[p.suite] = count.get(p.suite, 0) + 1
    return out


def run_bench(config: BenchConfig) -> dict:
    """Run a benchmark into ``config.out``; returns a summary (``out``, counts, skipped methods).

    Render the report afterwards with :func:`cprpn.bench.report.write_report` (the CLI does).
    """
    cfg = config.resolved()
    if cfg.suites is None:
        cfg.suites = ["dense", "sparse"] + (["real"] if cfg.maps_dir or S.default_maps_dir() else [])
        if "real" not in cfg.suites and cfg.verbose:
            print("bench: no real maps found (set --maps-dir or CPRPN_MAPS_DIR); running dense "
                  "and sparse only", flush=True)
    if (cfg.sizes or cfg.large_n is not None) and S.LARGE not in cfg.suites:
        raise ConfigError("--sizes and --large-n set up the large suite; add --suite large")
    if config.n is not None and not cfg.suite_dirs and set(cfg.suites) == {S.LARGE}:
        raise ConfigError("--n counts the problems of the other suites; the large suite's "
                          "problems per size are --large-n")
    specs = S.suite_specs(cfg.suites, cfg.n, quick=cfg.quick, seed=cfg.seed, size_px=cfg.size_px,
                          pairs_per_map=cfg.pairs_per_map, maps_dir=cfg.maps_dir,
                          suite_dirs=cfg.suite_dirs, large_sizes=cfg.sizes, large_n=cfg.large_n)
    spec = problem_spec(cfg, specs)
    methods = _method_specs(cfg, [s.name for s in specs])
    unavailable = {m.name: why for m in methods if (why := unavailable_reason(m, cfg))}
    _refuse_if_none_can_run(methods, unavailable)  # before building any problem
    if cfg.verbose:
        for name, why in unavailable.items():
            print(f"bench: {name}: unavailable, skipped: {why}", flush=True)
    t0 = time.perf_counter()
    problems = store.prepare_out(cfg.out, spec, fresh=cfg.fresh, resume=cfg.resume,
                                 contention=cfg.contention)
    t_problems = time.perf_counter() - t0
    i, n = cfg.shard
    mine = [p for k, p in enumerate(problems) if k % n == i]
    done = store.finished_pairs(cfg.out)
    examples = example_ids(problems, cfg.n_examples)
    tasks = []
    for m in [m for m in methods if m.name not in unavailable]:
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
    isolate = any(s.kind == "large" for s in specs)  # per-method peak RSS must be the method's own
    load0 = _loadavg()
    with Contention(cfg.contention) as load:  # its processes are gone when this block ends
        if cfg.contention and cfg.verbose:
            print(f"bench: {cfg.contention} busy process(es) running beside the run "
                  f"(pids {' '.join(map(str, load.pids))})", flush=True)
        summaries = _execute(tasks, cfg, isolate=isolate)
    if load.ended_early and cfg.verbose:
        print("bench: warning: a busy process ended before the run did (its deadline); "
              "the last results were measured with less contention", flush=True)
    skipped = {**unavailable, **{s["method"]: s["skipped"] for s in summaries if s.get("skipped")}}
    meta = store.read_bench_json(cfg.out) or {}
    prev_skipped = {k: v for k, v in meta.get("skipped", {}).items() if k not in {m.name for m in methods}}
    run = {"started": time.strftime("%Y-%m-%dT%H:%M:%S"), "methods": [m.name for m in methods],
           "shard": f"{i}/{n}", "workers": cfg.workers, "time_limit_s": cfg.time_limit_s,
           "quick": cfg.quick, "weights": cfg.weights, "backend": cfg.backend,
           "ablations": cfg.ablations,
           "warmup": cfg.warmup, "halfwidth_px": cfg.halfwidth_px,
           "isolated": isolate, "contention": cfg.contention, "contention_pids": load.pids,
           "contention_ended_early": load.ended_early,
           "seconds": round(time.perf_counter() - t0, 2), "host": _host_info(cfg.workers),
           "loadavg_1min": [load0, _loadavg()]}  # other processes competing for the CPUs
    meta.update(runs=meta.get("runs", []) + [run], skipped={**prev_skipped, **skipped},
                methods={**meta.get("methods", {}), **{m.name: method_info(m, cfg) for m in methods}})
    store.write_bench_json(cfg.out, meta)
    _refuse_if_none_can_run(methods, skipped)  # every method found it cannot run: no empty report
    return {"out": str(cfg.out), "problems": len(problems), "shard_problems": len(mine),
            "tasks": len(tasks), "skipped": skipped, "seconds": time.perf_counter() - t0}


def _refuse_if_none_can_run(methods: list[MethodSpec], skipped: dict[str, str]) -> None:
    """MethodUnavailable (one line; the CLI exits 1) when every method is in ``skipped``: a
    report of no method would look like a successful bench."""
    if methods and all(m.name in skipped for m in methods):
        reasons = "; ".join(f"{m.name}: {skipped[m.name]}" for m in methods)
        raise MethodUnavailable(f"no method can run here: {reasons}")


def _threads_per_worker(workers: int) -> int | None:
    """Intra-op threads per worker: all cores for one worker (None = library default), else a share."""
    return None if workers == 1 else max(1, (os.cpu_count() or 1) // workers)


def _execute(tasks: list[dict], cfg: BenchConfig, isolate: bool = False) -> list[dict]:
    """Run the tasks: in this process (one worker), in a pool of worker processes, or with
    ``isolate`` in a fresh pool per method, so that one method's resident peak never includes
    another's libraries, model or leftovers (the large suite reports whole-process peak RSS)."""
    results = []
    if cfg.workers == 1 and not isolate:
        for t in tasks:
            results.append(_log(run_task(t), cfg))
        return results
    threads = _threads_per_worker(cfg.workers)
    groups = [[t for t in tasks if t["spec"].name == name]
              for name in dict.fromkeys(t["spec"].name for t in tasks)] if isolate else [tasks]
    for group in groups:
        with ProcessPoolExecutor(cfg.workers, mp_context=get_context("spawn"),
                                 initializer=_init_worker, initargs=(threads,)) as pool:
            for res in pool.map(run_task, group):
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
