"""The bench's output folder: its layout, and every read and write of the files in it.

Layout (everything needed to recompute any reported number)::

    OUT/bench.json          the problem spec, the runs made in this folder, methods, skipped methods
    OUT/problems.jsonl      the problems, one JSON object a line (see suites.BenchQuery)
    OUT/results/*.jsonl     one line per (method, problem) attempt, appended as it finishes
                            (one file per worker process: shardIofN-PID.jsonl; merged.jsonl)
    OUT/regions/M/P.npz     region + path of the example problems (for the examples figure)
    OUT/report/             README.md, tables, figures, merged results (see report.py)

Why one module: the runner writes these files, the report and ``merge`` read them, and a resume
must agree with both on what a finished pair is; the rules live here once. Whole files are
written atomically (:mod:`cprpn.fsutil`); results are appended a line at a time and a torn last
line (a run killed mid-write) is ignored by readers and ended by the next writer, so that pair is
simply redone.
"""
from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from cprpn.bench import suites as S
from cprpn.bench.record import ResultRecord, record_line
from cprpn.errors import ConfigError
from cprpn.fsutil import atomic_open, atomic_path, atomic_write_json

BENCH_JSON = "bench.json"
PROBLEMS_JSONL = "problems.jsonl"
RESULTS_DIR = "results"
REGIONS_DIR = "regions"
REPORT_DIR = "report"
MERGED_JSONL = "merged.jsonl"
CONTENTION_KEY = "contention"  # bench.json: busy processes beside every run in the folder


# --------------------------------------------------------------------------------------------
# paths and bench.json


def problems_file(out: str | os.PathLike) -> Path:
    return Path(out) / PROBLEMS_JSONL


def report_dir(out: str | os.PathLike) -> Path:
    return Path(out) / REPORT_DIR


def read_bench_json(out: str | os.PathLike) -> dict | None:
    """The folder's bench.json, or None when it has none."""
    p = Path(out) / BENCH_JSON
    return json.loads(p.read_text()) if p.is_file() else None


def write_bench_json(out: str | os.PathLike, meta: dict) -> None:
    atomic_write_json(Path(out) / BENCH_JSON, meta, sort_keys=True, default=str)


def contention_level(meta: dict | None) -> int:
    """Busy processes the folder's results were measured beside (0 for folders from before the
    contention mode)."""
    return int((meta or {}).get(CONTENTION_KEY, 0))


def file_sha(path: str | os.PathLike) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def is_bench_folder(out: str | os.PathLike) -> bool:
    return read_bench_json(out) is not None and problems_file(out).is_file()


# --------------------------------------------------------------------------------------------
# results


def iter_result_lines(out: str | os.PathLike) -> Iterator[dict]:
    """Every complete result record under OUT/results (a torn last line is ignored)."""
    rdir = Path(out) / RESULTS_DIR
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


def load_results(out: str | os.PathLike) -> list[dict]:
    """All records of a bench folder, one per (method, problem) (a later duplicate wins)."""
    seen: dict[tuple[str, str], dict] = {}
    for rec in iter_result_lines(out):
        seen[(rec["method"], rec["problem"])] = rec
    return list(seen.values())


def finished_pairs(out: str | os.PathLike) -> set[tuple[str, str]]:
    """The (method, problem) pairs a resume skips."""
    return {(r["method"], r["problem"]) for r in iter_result_lines(out)}


def has_results(out: str | os.PathLike) -> bool:
    return any(True for _ in iter_result_lines(out))


class ResultsAppender:
    """This process's results file, opened for appending one record a line (flushed each)."""

    def __init__(self, out: str | os.PathLike, shard: tuple[int, int]) -> None:
        self.path = Path(out) / RESULTS_DIR / f"shard{shard[0]}of{shard[1]}-{os.getpid()}.jsonl"
        self._fh = None

    def __enter__(self) -> "ResultsAppender":
        self.path.parent.mkdir(parents=True, exist_ok=True)
        _terminate_torn_line(self.path)
        self._fh = open(self.path, "a")
        return self

    def write(self, rec: ResultRecord) -> None:
        self._fh.write(record_line(rec))
        self._fh.flush()

    def __exit__(self, *exc: object) -> None:
        self._fh.close()


def _terminate_torn_line(path: Path) -> None:
    """End a line an interrupted run left half-written, so appended records start clean."""
    if path.is_file() and path.stat().st_size:
        with open(path, "rb+") as f:
            f.seek(-1, os.SEEK_END)
            if f.read(1) != b"\n":
                f.write(b"\n")


def write_records(path: str | os.PathLike, records: list[dict]) -> None:
    """Write ``records`` (parsed result lines) to one JSONL file atomically."""
    with atomic_open(path, "w") as f:
        for rec in records:
            f.write(record_line(rec))


# --------------------------------------------------------------------------------------------
# example regions


def _safe_name(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", text)


def region_file(out: str | os.PathLike, method: str, problem_id: str) -> Path:
    return Path(out) / REGIONS_DIR / _safe_name(method) / (_safe_name(problem_id) + ".npz")


def save_region(out: str | os.PathLike, method: str, problem_id: str, free: np.ndarray,
                region: np.ndarray | None, path: np.ndarray) -> None:
    """Store an example's path and the searchable part of its region (``region & free``), bit-packed."""
    arrays = {"path": np.asarray(path, dtype=float)}
    if region is not None:
        region = np.asarray(region, dtype=bool) & free  # what the planner could search
        arrays["region_bits"] = np.packbits(region)
        arrays["region_shape"] = np.asarray(region.shape)
    with atomic_open(region_file(out, method, problem_id), "wb") as fh:
        np.savez_compressed(fh, **arrays)


def load_region(out: str | os.PathLike, method: str,
                problem_id: str) -> tuple[np.ndarray | None, np.ndarray] | None:
    """``(region or None, path)`` saved by :func:`save_region`, or None when there is none."""
    f = region_file(out, method, problem_id)
    if not f.is_file():
        return None
    with np.load(f) as z:
        region = None
        if "region_bits" in z:
            shape = tuple(int(s) for s in z["region_shape"])
            region = np.unpackbits(z["region_bits"], count=shape[0] * shape[1]).reshape(shape).astype(bool)
        return region, z["path"]


# --------------------------------------------------------------------------------------------
# opening a folder for a run, merging folders


def prepare_out(out: Path, spec: dict, *, fresh: bool, resume: bool,
                contention: int = 0) -> list[S.BenchQuery]:
    """Make ``out`` ready for a run on the problems of ``spec``; returns those problems.

    Refuses a folder holding another bench's problems, results without ``resume``, or results
    measured beside another number of busy processes (one folder, one load level: quiet and
    loaded runs go to two folders, compared with ``cprpn bench report DIR --compare DIR2``);
    ``fresh`` deletes what a previous run left. The problems are built once and cached in
    problems.jsonl (its hash in bench.json says the cache is intact).
    """
    out.mkdir(parents=True, exist_ok=True)
    meta = read_bench_json(out)
    results = has_results(out)
    if fresh:
        for sub in (RESULTS_DIR, REGIONS_DIR, REPORT_DIR):
            shutil.rmtree(out / sub, ignore_errors=True)
        for name in (PROBLEMS_JSONL, BENCH_JSON):
            (out / name).unlink(missing_ok=True)
        meta, results = None, False
    if meta is not None and meta.get("problem_spec") != spec:
        raise ConfigError(f"{out} holds a bench with different problems (suites, n, seed or mode); "
                          "use another --out or pass --fresh to start over")
    if results and not resume:
        raise ConfigError(f"{out} already holds results; pass --resume to continue them "
                          "or --fresh to start over")
    if results and contention_level(meta) != contention:
        raise ConfigError(f"{out} holds results measured beside {contention_level(meta)} busy "
                          f"processes; use another --out for --contention {contention}")
    pfile = problems_file(out)
    if meta is not None and pfile.is_file() and meta.get("problems_sha") == file_sha(pfile):
        if CONTENTION_KEY not in meta or contention_level(meta) != contention:
            write_bench_json(out, {**meta, CONTENTION_KEY: contention})
        return S.read_problems(pfile)
    problems = S.build_problems([S.SuiteSpec(**d) for d in spec["suites"]])
    S.write_problems(pfile, problems)
    write_bench_json(out, {"problem_spec": spec, "problems_sha": file_sha(pfile),
                           "runs": (meta or {}).get("runs", []),
                           "skipped": (meta or {}).get("skipped", {}), CONTENTION_KEY: contention})
    return problems


def merge_dirs(dirs: list[str | os.PathLike], out: str | os.PathLike) -> dict[str, Any]:
    """Join shard folders into ``out``: same problems required; results concatenated, deduplicated.

    Returns ``{"out", "records"}``; rendering the report is the caller's step.
    """
    dirs = [Path(d) for d in dirs]
    out = Path(out)
    if not dirs:
        raise ConfigError("bench merge needs at least one folder")
    metas = []
    for d in dirs:
        if not is_bench_folder(d):
            raise ConfigError(f"{d} is not a bench folder (no bench.json / problems.jsonl)")
        metas.append(read_bench_json(d))
    if any(m["problem_spec"] != metas[0]["problem_spec"] or m["problems_sha"] != metas[0]["problems_sha"]
           for m in metas):
        raise ConfigError("the folders hold different problem sets; only shards of one bench can be merged")
    levels = sorted({contention_level(m) for m in metas})
    if len(levels) > 1:
        raise ConfigError(f"the folders were measured beside different numbers of busy processes "
                          f"({', '.join(map(str, levels))}); compare them with "
                          "'cprpn bench report DIR --compare DIR2' instead of merging")
    out.mkdir(parents=True, exist_ok=True)
    if out.resolve() not in {d.resolve() for d in dirs}:
        if has_results(out):
            raise ConfigError(f"{out} already holds results; merge into an empty folder")
        with atomic_path(problems_file(out)) as tmp:
            shutil.copyfile(problems_file(dirs[0]), tmp)
    seen: dict[tuple[str, str], dict] = {}
    for d in dirs:
        for rec in iter_result_lines(d):
            seen[(rec["method"], rec["problem"])] = rec
    merged = out / RESULTS_DIR / MERGED_JSONL
    write_records(merged, list(seen.values()))  # first, so a crash below loses nothing
    for old in (out / RESULTS_DIR).glob("*.jsonl"):
        if old != merged:
            old.unlink()
    for d in dirs:
        if d.resolve() != out.resolve() and (d / REGIONS_DIR).is_dir():
            shutil.copytree(d / REGIONS_DIR, out / REGIONS_DIR, dirs_exist_ok=True)
    skipped, methods = {}, {}
    for m in metas:
        skipped.update(m.get("skipped", {}))
        methods.update(m.get("methods", {}))
    done_methods = {k[0] for k in seen}
    skipped = {k: v for k, v in skipped.items() if k not in done_methods}
    write_bench_json(out, {"problem_spec": metas[0]["problem_spec"],
                           "problems_sha": metas[0]["problems_sha"],
                           "runs": [r for m in metas for r in m.get("runs", [])],
                           "skipped": skipped, "methods": methods, CONTENTION_KEY: levels[0],
                           "merged_from": [str(d) for d in dirs]})
    return {"out": str(out), "records": len(seen)}
