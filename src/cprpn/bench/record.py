"""One per-problem result record: the unit every reported number is computed from.

Why a type: the record's fields used to be spelled out by hand in three places (a successful
attempt, a failed one, the report's CSV columns) and drifted. :class:`ResultRecord` names each field
once; :func:`make_record` and :func:`error_record` are the only producers and :func:`record_line` is
the only serializer (the runner appends with it, ``merge`` and the report copy records with it).
Readers (report, merge, resume) see the plain dicts parsed from those lines.
"""
from __future__ import annotations

import json
import os
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields
from typing import Any

import numpy as np

from cprpn.bench.suites import BenchQuery


@dataclass(kw_only=True)
class ResultRecord:
    """One attempt of one method on one problem; field order is the JSON and CSV column order."""

    method: str
    problem: str                      # BenchQuery.id
    suite: str
    expected: str                     # "path" or "no_path" (suites.PATH_EXPECTED / NO_PATH_EXPECTED)
    status: str                       # the planner's status, or "error" when it raised
    success: bool = False             # the planner returned a path
    correct: bool = False             # validated path on a reachable problem / NO_PATH on an unreachable one
    valid: bool | None = None         # the independent validator's verdict (None: not checked)
    valid_reason: str = ""            # why not valid (or the exception of an error record)
    e2e_s: float | None = None        # problem -> path wall time, inference included
    total_s: float | None = None      # the planner's own "total" timing
    inference_s: float | None = None  # network time inside e2e_s
    planner_s: float | None = None    # e2e_s - inference_s
    region_s: float | None = None     # untimed oracle corridor construction
    rung: int | None = None           # fallback-ladder rung that solved it (region planners)
    in_region: bool | None = None     # solved inside the given / predicted region (None: no region)
    region_px: int | None = None      # pixels of region & free (one definition for every method)
    planner_region_px: int | None = None  # the planner's own region count
    length_px: float | None = None
    ref_length: float | None = None   # any-angle reference of the problem (see ref_kind)
    ref_kind: str | None = None       # suites.REF_EXACT (the optimum) or REF_THETA (Theta*, not optimal)
    grid_length: float | None = None  # 8-connected optimum of the problem
    length_ratio: float | None = None  # length_px / ref_length
    mem_peak_mb: float | None = None  # see cprpn.bench.memory
    mem_rss_peak_mb: float | None = None  # the process's whole resident peak during the solve
    mem_mode: str | None = None
    mem_build_mb: float | None = None
    path: list = field(default_factory=list)  # (x, y) points, 3 decimals; [] unless success
    info: dict = field(default_factory=dict)  # the planner's scalar info entries
    shard: str                        # "i/n"
    pid: int                          # worker process id (one results file per process)

    def to_dict(self) -> dict[str, Any]:
        """The JSON-ready mapping (field order kept)."""
        return asdict(self)


# the flat columns of results.csv: everything but the nested path and info
TABLE_FIELDS: tuple[str, ...] = tuple(f.name for f in fields(ResultRecord) if f.name not in ("path", "info"))


def record_line(rec: ResultRecord | Mapping[str, Any]) -> str:
    """One record as one JSON line (newline included): the results files' only format."""
    return json.dumps(rec.to_dict() if isinstance(rec, ResultRecord) else dict(rec)) + "\n"


def _scalar_info(info: dict | None) -> dict:
    keep = {}
    for k, v in (info or {}).items():
        if isinstance(v, (bool, int, float, str)) or v is None:
            keep[str(k)] = v
        elif isinstance(v, (np.integer, np.floating, np.bool_)):
            keep[str(k)] = v.item()
    return keep


def _validate(free: np.ndarray, path, start, goal) -> tuple[bool | None, str]:
    try:
        from cprpn.planning.validate import validate_path
    except ModuleNotFoundError:
        return None, "validator unavailable"
    rep = validate_path(free, path, start, goal)
    return bool(rep.ok), str(getattr(rep, "reason", "") or "")


def _identity(method: str, problem: BenchQuery, shard: tuple[int, int]) -> dict[str, Any]:
    """The fields every record carries whatever happened: who, on what, where."""
    return {"method": method, "problem": problem.id, "suite": problem.suite,
            "expected": problem.expected, "ref_length": problem.ref_length, "ref_kind": problem.ref_kind,
            "grid_length": problem.grid_length, "shard": f"{shard[0]}/{shard[1]}", "pid": os.getpid()}


def make_record(method: str, problem: BenchQuery, attempt, free: np.ndarray, mem_peak_mb: float | None,
                mem_mode: str | None, mem_build_mb: float | None,
                shard: tuple[int, int], *, mem_rss_peak_mb: float | None = None) -> ResultRecord:
    """The record of one finished attempt (``attempt``: a methods.Attempt); validates its path."""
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
    return ResultRecord(
        **_identity(method, problem, shard), status=str(r.status), success=success,
        correct=bool(correct), valid=valid, valid_reason=reason,
        e2e_s=attempt.e2e_s, total_s=total, inference_s=attempt.inference_s,
        planner_s=max(attempt.e2e_s - attempt.inference_s, 0.0), region_s=attempt.region_s,
        rung=r.rung, in_region=in_region, region_px=region_px,
        planner_region_px=None if r.region_px is None else int(r.region_px),
        length_px=length, length_ratio=ratio, mem_peak_mb=mem_peak_mb,
        mem_rss_peak_mb=mem_rss_peak_mb, mem_mode=mem_mode,
        mem_build_mb=mem_build_mb,
        path=np.asarray(r.path, dtype=float).round(3).tolist() if success else [],
        info=_scalar_info(r.info))


def error_record(method: str, problem: BenchQuery, exc: BaseException,
                 shard: tuple[int, int]) -> ResultRecord:
    """The record of an attempt that raised: a failure of the method, never hidden."""
    return ResultRecord(**_identity(method, problem, shard), status="error",
                        valid_reason=f"{type(exc).__name__}: {exc}")
