"""cprpn.bench.record: one record type, its two producers and its one JSON line format."""
from __future__ import annotations

import json
from dataclasses import fields

import numpy as np
import pytest

from cprpn.bench import report
from cprpn.bench.methods import Attempt
from cprpn.bench.record import TABLE_FIELDS, ResultRecord, error_record, make_record, record_line
from cprpn.bench.suites import NO_PATH_EXPECTED, BenchQuery
from cprpn.planning.base import PlanResult, Status

FREE = np.ones((20, 30), dtype=bool)


def _problem(expected: str = "path") -> BenchQuery:
    return BenchQuery("dense", "dense/7/0", {"kind": "forest", "seed": 7, "density": "dense", "size_px": 30},
                   2.0, (2.0, 3.0), (12.0, 3.0), expected, 10.0 if expected == "path" else None,
                   10.0 if expected == "path" else None)


def _attempt(status=Status.OK, path=((2.0, 3.0), (12.0, 3.0)), region=None, rung=None) -> Attempt:
    res = PlanResult(status, np.asarray(path, dtype=float).reshape(-1, 2), rung=rung, region_px=999,
                     timings={"total": 0.25},
                     info={"expanded": np.int64(5), "masked": np.bool_(True), "probe": np.zeros(3)})
    return Attempt(res, e2e_s=0.5, inference_s=0.125, region_s=None, region=region)


def test_make_record_validates_times_and_counts_the_searchable_region() -> None:
    region = np.zeros_like(FREE)
    region[0:6, :] = True
    free = FREE.copy()
    free[0, :] = False  # region & free: 5 rows x 30
    rec = make_record("m", _problem(), _attempt(region=region), free, 1.5, "vmhwm", 2.0, (1, 4))
    assert isinstance(rec, ResultRecord)
    assert rec.success and rec.correct and rec.valid is True and rec.valid_reason == ""
    assert rec.length_px == pytest.approx(10.0) and rec.length_ratio == pytest.approx(1.0)
    assert rec.planner_s == pytest.approx(0.375) and rec.total_s == 0.25
    assert rec.region_px == 150 and rec.planner_region_px == 999 and rec.in_region is True
    assert rec.info == {"expanded": 5, "masked": True}  # scalars only, as plain Python
    assert rec.shard == "1/4" and rec.status == "ok" and type(rec.status) is str


def test_a_path_where_none_exists_is_wrong_and_no_path_is_right() -> None:
    bad = make_record("m", _problem(NO_PATH_EXPECTED), _attempt(), FREE, 0.0, "vmhwm", None, (0, 1))
    assert not bad.correct and bad.valid is False and "none exists" in bad.valid_reason
    ok = make_record("m", _problem(NO_PATH_EXPECTED), _attempt(Status.NO_PATH, path=()), FREE, 0.0,
                     "vmhwm", None, (0, 1))
    assert ok.correct and ok.path == [] and ok.length_ratio is None
    ladder = make_record("m", _problem(), _attempt(rung=1), FREE, 0.0, "vmhwm", None, (0, 1))
    assert ladder.correct and ladder.in_region is False  # solved, but off rung 0


def test_error_and_success_records_share_one_field_list_and_line_format() -> None:
    ok = make_record("m", _problem(), _attempt(), FREE, 0.0, "vmhwm", None, (0, 1)).to_dict()
    err = error_record("m", _problem(), ValueError("boom"), (0, 1)).to_dict()
    names = [f.name for f in fields(ResultRecord)]
    assert list(ok) == list(err) == names
    assert err["status"] == "error" and not err["success"] and err["valid_reason"] == "ValueError: boom"
    assert err["ref_length"] == 10.0 and err["e2e_s"] is None and err["path"] == []
    line = record_line(error_record("m", _problem(), ValueError("boom"), (0, 1)))
    assert line.endswith("\n") and line.count("\n") == 1 and json.loads(line) == err
    assert record_line(err) == line  # parsed records are written back identically (merge, report)
    assert report.CSV_FIELDS == TABLE_FIELDS == tuple(n for n in names if n not in ("path", "info"))
