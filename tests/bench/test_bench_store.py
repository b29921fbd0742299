"""cprpn.bench.store: the output folder's files (results lines, torn lines, regions, merge, resume rules)."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from cprpn.bench import store
from cprpn.bench import suites as S
from cprpn.bench.record import ResultRecord
from cprpn.errors import ConfigError


def _rec(method: str, problem: str, status: str = "ok", shard: str = "0/1") -> ResultRecord:
    return ResultRecord(method=method, problem=problem, suite="s", expected="path", status=status,
                        shard=shard, pid=1)


def _room_folder(tmp_path: Path) -> Path:
    """A folder with one tiny Moving AI map (a wall with gaps): a suite that builds in milliseconds."""
    folder = tmp_path / "maps"
    folder.mkdir()
    grid = np.ones((12, 20), dtype=bool)
    grid[1:-1, 1:-1] = False
    grid[3:9, 9:11] = True
    rows = ["".join("@" if v else "." for v in row) for row in grid]
    (folder / "room.map").write_text("type octile\nheight 12\nwidth 20\nmap\n" + "\n".join(rows) + "\n")
    return folder


def _spec(folder: Path, n: int = 2) -> dict:
    return {"version": 1, "suites": [S.SuiteSpec("maps", "dir", n, 0, directory=str(folder)).to_dict()]}


def _no_temporaries(root: Path) -> bool:
    return not [p for p in root.rglob("*") if ".tmp" in p.name]


def test_torn_last_line_is_ignored_and_ended_by_the_next_writer(tmp_path: Path) -> None:
    with store.ResultsAppender(tmp_path, (0, 1)) as w:
        w.write(_rec("a", "p1"))
        w.write(_rec("a", "p2"))
    f = w.path
    assert f.parent == tmp_path / "results" and f.name.startswith("shard0of1-")
    text = f.read_text()
    f.write_text(text[:-15])  # killed mid-write of the second record
    assert store.finished_pairs(tmp_path) == {("a", "p1")}
    with store.ResultsAppender(tmp_path, (0, 1)) as w:
        w.write(_rec("a", "p2"))
    lines = f.read_text().splitlines()
    assert len(lines) == 3 and json.loads(lines[-1])["problem"] == "p2"  # starts on a fresh line
    assert store.finished_pairs(tmp_path) == {("a", "p1"), ("a", "p2")}


def test_load_results_keeps_one_record_per_pair_the_later_wins(tmp_path: Path) -> None:
    store.write_records(tmp_path / "results" / "a.jsonl", [_rec("m", "p", "error").to_dict()])
    store.write_records(tmp_path / "results" / "b.jsonl", [_rec("m", "p", "ok").to_dict(),
                                                           _rec("m", "q").to_dict()])
    recs = store.load_results(tmp_path)
    assert sorted((r["problem"], r["status"]) for r in recs) == [("p", "ok"), ("q", "ok")]
    assert _no_temporaries(tmp_path)


def test_region_round_trip_keeps_only_the_searchable_part(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    free = rng.random((9, 13)) > 0.3
    region = rng.random((9, 13)) > 0.5
    path = np.array([[1.0, 2.0], [3.5, 4.25]])
    assert store.load_region(tmp_path, "m/x", "suite/1/0") is None
    store.save_region(tmp_path, "m/x", "suite/1/0", free, region, path)
    got_region, got_path = store.load_region(tmp_path, "m/x", "suite/1/0")
    assert np.array_equal(got_region, region & free) and np.array_equal(got_path, path)
    store.save_region(tmp_path, "m", "p", free, None, path)
    assert store.load_region(tmp_path, "m", "p")[0] is None
    assert store.region_file(tmp_path, "m/x", "suite/1/0").parent.name == "m_x"  # one safe file name
    assert _no_temporaries(tmp_path)


def test_prepare_out_caches_problems_and_guards_results(tmp_path: Path) -> None:
    spec = _spec(_room_folder(tmp_path))
    out = tmp_path / "out"
    problems = store.prepare_out(out, spec, fresh=False, resume=False)
    assert len(problems) == 2 and store.is_bench_folder(out)
    meta = store.read_bench_json(out)
    assert meta["problem_spec"] == spec and meta["problems_sha"] == store.file_sha(out / "problems.jsonl")
    with store.ResultsAppender(out, (0, 1)) as w:
        w.write(_rec("astar", problems[0].id))
    with pytest.raises(ConfigError, match="--resume"):
        store.prepare_out(out, spec, fresh=False, resume=False)
    again = store.prepare_out(out, spec, fresh=False, resume=True)
    assert [p.id for p in again] == [p.id for p in problems]
    with pytest.raises(ConfigError, match="different problems"):
        store.prepare_out(out, _spec(tmp_path / "maps", n=3), fresh=False, resume=True)
    (out / "report").mkdir()
    store.prepare_out(out, _spec(tmp_path / "maps", n=3), fresh=True, resume=False)
    assert not store.has_results(out) and not (out / "report").exists()
    assert _no_temporaries(out)


def _shard(tmp_path: Path, name: str, spec: dict, recs: list[ResultRecord], meta: dict) -> Path:
    d = tmp_path / name
    store.prepare_out(d, spec, fresh=False, resume=False)
    store.write_records(d / "results" / "x.jsonl", [r.to_dict() for r in recs])
    store.write_bench_json(d, {**store.read_bench_json(d), **meta})
    return d


def test_merge_joins_shards_dedups_and_refuses_other_benches(tmp_path: Path) -> None:
    spec = _spec(_room_folder(tmp_path))
    s0 = _shard(tmp_path, "s0", spec, [_rec("a", "p0"), _rec("a", "p1", "error")],
                {"skipped": {"b": "no weights"}, "runs": [{"shard": "0/2"}]})
    s1 = _shard(tmp_path, "s1", spec, [_rec("a", "p1"), _rec("b", "p1")],
                {"skipped": {}, "runs": [{"shard": "1/2"}]})
    res = store.merge_dirs([s0, s1], tmp_path / "m")
    m = tmp_path / "m"
    assert res == {"out": str(m), "records": 3}
    assert [f.name for f in (m / "results").glob("*.jsonl")] == ["merged.jsonl"]
    assert {(r["method"], r["problem"], r["status"]) for r in store.load_results(m)} == \
        {("a", "p0", "ok"), ("a", "p1", "ok"), ("b", "p1", "ok")}
    meta = store.read_bench_json(m)
    assert meta["skipped"] == {}  # b ran in the other shard
    assert [r["shard"] for r in meta["runs"]] == ["0/2", "1/2"]
    assert (m / "problems.jsonl").read_bytes() == (s0 / "problems.jsonl").read_bytes()
    assert not (m / "report").exists()  # the report is the caller's step
    assert _no_temporaries(m)
    with pytest.raises(ConfigError, match="already holds results"):
        store.merge_dirs([s0, s1], m)
    other = _shard(tmp_path, "other", _spec(tmp_path / "maps", n=3), [], {})
    with pytest.raises(ConfigError, match="different problem sets"):
        store.merge_dirs([s0, other], tmp_path / "bad")
    with pytest.raises(ConfigError, match="not a bench folder"):
        store.merge_dirs([s0, tmp_path / "maps"], tmp_path / "bad")
    with pytest.raises(ConfigError):
        store.merge_dirs([], tmp_path / "bad")
