"""The bench end to end (cprpn.bench.runner via the CLI): quick run, resume, shard + merge, plug-ins,
skips. Most run real benches of a few seconds, hence ``slow``."""
from __future__ import annotations

import csv
import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from cprpn.bench import methods as M
from cprpn.bench import suites as S
from cprpn.bench.report import write_report
from cprpn.bench.runner import BenchConfig, parse_shard, run_bench
from cprpn.bench.store import finished_pairs
from cprpn.cli import main
from cprpn.errors import ConfigError

MAPS = S.default_maps_dir()
needs_maps = pytest.mark.skipif(MAPS is None, reason="shared real maps not found")
FAST = ["astar", "anyangle", "region-oracle", "informed-rrtstar", "rrtstar-masked"]
EXACT = ["astar", "anyangle", "region-oracle"]


def _records(out: Path) -> list[dict]:
    return [json.loads(line) for line in (out / "report" / "results.jsonl").read_text().splitlines()]


def _problem_ids(out: Path) -> list[str]:
    return [p.id for p in S.read_problems(out / "problems.jsonl")]


@pytest.fixture(scope="module")
def quick(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("bench") / "quick"
    assert main(["bench", "--quick", "--out", str(out), "--methods", *FAST, "-q"]) == 0
    return out


@pytest.mark.slow
@needs_maps
def test_quick_writes_report_tables_raw_results_and_figures(quick: Path) -> None:
    rep = quick / "report"
    for name in ("README.md", "table1.md", "table1.csv", "summary.csv", "results.csv",
                 "results.jsonl", "problems.jsonl"):
        assert (rep / name).is_file(), name
    pngs = sorted(rep.glob("*.png"))
    assert {p.name for p in pngs} >= {"fig_latency_dense.png", "fig_violin_dense.png",
                                      "fig_sparse_dense.png", "fig_examples_dense.png"}
    assert all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size < 400_000 for p in pngs)
    # Table I carries the paper's own numbers beside ours
    t1 = (rep / "table1.md").read_text()
    assert "success % (paper)" in t1 and "time s (paper)" in t1
    # ours may be < 100 % when a loaded machine starves the 0.5 s quick time limit; the paper's is 100
    assert re.search(r"\| informed-rrtstar \| IRRT\* \| \d+\.\d\d \| 100\.00 \|", t1), t1
    assert "5.47" in t1 and "7187" in t1 and "MPT-RRT*" in t1
    readme = (rep / "README.md").read_text()
    assert "## Table I (dense suite)" in readme and "fig_violin_real.png" in readme
    # CSV rows = JSONL records, one per (method, problem)
    with open(rep / "results.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == len(_records(quick)) == len(FAST) * len(_problem_ids(quick))


@pytest.mark.slow
@needs_maps
def test_every_method_sees_the_same_problems_and_exact_planners_validate(quick: Path) -> None:
    recs = _records(quick)
    ids = set(_problem_ids(quick))
    for m in FAST:
        assert {r["problem"] for r in recs if r["method"] == m} == ids
    with open(quick / "report" / "summary.csv") as f:
        summary = list(csv.DictReader(f))
    for row in summary:
        if row["method"] in EXACT:
            assert float(row["valid_pct"]) == 100.0, row
            assert float(row["success_pct"]) == 100.0, row
    for r in recs:
        if r["success"]:
            assert r["valid"] is True, r
            assert r["e2e_s"] > 0 and r["planner_s"] == pytest.approx(r["e2e_s"] - r["inference_s"])
        if r["method"] == "anyangle" and r["success"]:  # Theta* over the exact optimum (or itself)
            assert r["length_ratio"] >= 1.0 - 1e-9
            if r["ref_kind"] == S.REF_THETA:
                assert r["length_ratio"] == pytest.approx(1.0)
        if r["method"] == "region-oracle" and r["expected"] == "path":
            assert r["region_px"] > 0 and r["in_region"] is True


@pytest.mark.slow
@needs_maps
def test_problem_rules_held_out_seeds_scen_rows_and_no_path_rows(quick: Path) -> None:
    probs = S.read_problems(quick / "problems.jsonl")
    dense = [p for p in probs if p.suite == "dense"]
    sparse = [p for p in probs if p.suite == "sparse"]
    assert len(dense) == len(sparse) == 2
    assert all(200_000 <= p.source["seed"] < 210_000 and p.source["density"] == "dense" for p in dense)
    assert all(300_000 <= p.source["seed"] < 310_000 and p.source["density"] == "sparse" for p in sparse)
    assert all(p.inflation_px == pytest.approx(2.0) for p in dense + sparse)
    scen = [p for p in probs if p.meta.get("rule") == "scen"]
    reach = [p for p in scen if p.reachable]
    unreach = [p for p in scen if not p.reachable]
    assert reach and len(unreach) == 2  # rmtst01.map.scen marks two rows unreachable
    for p in reach:  # our A* reproduces the Moving AI optimal lengths
        assert p.grid_length == pytest.approx(p.meta["scen_length"], abs=1e-4)
        assert p.inflation_px == 0.0
    recs = {(r["method"], r["problem"]): r for r in _records(quick)}
    for p in unreach:
        for m in FAST:
            r = recs[(m, p.id)]
            assert r["status"] == "no_path" and r["correct"], r
    # quick mode keeps real maps small; every map file of the folder that fits is used
    maps = {p.source["path"] for p in probs if p.suite == "real"}
    assert len(maps) == len(S.discover_maps(MAPS, 200))


@pytest.mark.slow
@needs_maps
def test_resume_skips_finished_pairs_and_redoes_a_torn_line(tmp_path: Path) -> None:
    out = tmp_path / "r"
    args = ["bench", "--quick", "--suite", "dense", "real", "--out", str(out), "-q", "--no-report"]
    assert main(args + ["--methods", "astar"]) == 0
    assert not (out / "report").exists()  # --no-report: the CLI renders no report
    before = finished_pairs(out)
    assert len(before) == len(_problem_ids(out))
    # a second run into the same folder must be explicit about continuing
    assert main(args + ["--methods", "astar"]) == 1
    files = sorted((out / "results").glob("*.jsonl"))
    lines = sum(len(f.read_text().splitlines()) for f in files)
    assert main(args + ["--methods", "astar", "--resume"]) == 0
    assert sum(len(f.read_text().splitlines()) for f in sorted((out / "results").glob("*.jsonl"))) == lines
    # interrupt mid-write: the torn last record is redone, nothing else
    f = files[0]
    text = f.read_text()
    last = json.loads(text.splitlines()[-1])
    f.write_text(text[: text.rstrip("\n").rfind("\n") + 1] + text.splitlines()[-1][:30])
    assert (last["method"], last["problem"]) not in finished_pairs(out)
    assert main(args + ["--methods", "astar", "anyangle", "--resume"]) == 0
    after = finished_pairs(out)
    assert (last["method"], last["problem"]) in after
    assert after == before | {("anyangle", p) for p in _problem_ids(out)}


@pytest.mark.slow
@needs_maps
def test_shards_merge_to_the_unsharded_problem_set(tmp_path: Path) -> None:
    base = ["bench", "--quick", "--suite", "dense", "real", "--methods", "astar", "-q"]
    assert main(base + ["--out", str(tmp_path / "all"), "--no-report"]) == 0
    assert main(base + ["--out", str(tmp_path / "s0"), "--shard", "0/2", "--no-report"]) == 0
    assert main(base + ["--out", str(tmp_path / "s1"), "--shard", "1/2", "--no-report",
                        "--workers", "2"]) == 0
    s0, s1, full = (finished_pairs(tmp_path / d) for d in ("s0", "s1", "all"))
    assert s0 and s1 and not (s0 & s1)
    assert (tmp_path / "s0" / "problems.jsonl").read_bytes() == (tmp_path / "all" / "problems.jsonl").read_bytes()
    assert main(["bench", "merge", str(tmp_path / "s0"), str(tmp_path / "s1"),
                 "--out", str(tmp_path / "m")]) == 0
    assert finished_pairs(tmp_path / "m") == full
    assert (tmp_path / "m" / "report" / "README.md").is_file()
    # shards of a different bench (other n) are refused
    assert main(base + ["--out", str(tmp_path / "other"), "--n", "1", "--no-report"]) == 0
    assert main(["bench", "merge", str(tmp_path / "s0"), str(tmp_path / "other"),
                 "--out", str(tmp_path / "bad")]) == 1


@pytest.mark.slow
def test_plugin_method_joins_without_harness_changes(tmp_path: Path) -> None:
    spec = M.register_method(M.MethodSpec("astar-w2", "astar", {"heuristic_weight": 2.0},
                                          description="weighted A* (test plug-in)"))
    try:
        res = run_bench(BenchConfig(out=tmp_path / "p", suites=["dense"], n=2, quick=True,
                                    methods=["astar", spec.name], verbose=False))
    finally:
        M.METHODS.pop(spec.name)
    assert not (tmp_path / "p" / "report").exists()  # the runner never renders the report
    write_report(res["out"])
    recs = _records(Path(res["out"]))
    mine = [r for r in recs if r["method"] == "astar-w2"]
    assert len(mine) == 2 and all(r["correct"] and 1.0 <= r["length_ratio"] <= 2.0 for r in mine)
    assert "astar-w2" in (tmp_path / "p" / "report" / "table1.md").read_text()


@pytest.mark.slow
def test_unavailable_method_is_skipped_with_a_note(tmp_path: Path) -> None:
    out = tmp_path / "s"  # (the CLI refuses missing --weights up front; the bench skips the method)
    run_bench(BenchConfig(out=out, suites=["dense"], quick=True, methods=["astar", "cprpn"],
                          weights=str(tmp_path / "missing.pt"), verbose=False))
    write_report(out)
    readme = (out / "report" / "README.md").read_text()
    assert "## Skipped methods" in readme and "`cprpn`" in readme
    assert "(cprpn skipped:" in (out / "report" / "table1.md").read_text()
    assert {r["method"] for r in _records(out)} == {"astar"}


@pytest.mark.slow
def test_learned_methods_time_inference_and_fill_table2(tmp_path: Path) -> None:
    torch = pytest.importorskip("torch")
    from cprpn.models.checkpoint import save_checkpoint
    from cprpn.models.cprpn import build_model

    torch.manual_seed(0)
    ckpt = save_checkpoint(tmp_path / "tiny.pt", build_model("tiny"))
    out = tmp_path / "l"
    assert main(["bench", "--quick", "--suite", "dense", "--size", "64", "--n", "2", "--out", str(out),
                 "-q", "--methods", "cprpn", "cprpn-rrtstar", "--weights", str(ckpt), "--warmup", "0",
                 "--examples", "1", "--backend", "inference_mode", "--ablation", f"no-aux={ckpt}"]) == 0
    recs = _records(out)
    assert {r["method"] for r in recs} == {"cprpn", "cprpn-rrtstar", "ablation:no-aux"}
    for r in recs:
        assert r["inference_s"] > 0 and r["e2e_s"] >= r["inference_s"]
        if r["method"] == "cprpn-rrtstar":  # RRT* confined to the net's region: may find none
            assert r["status"] in ("ok", "not_found", "timeout") and r["valid"] in (True, None)
        else:
            assert r["correct"] and r["valid"] is True  # the ladder reaches the goal whatever the net says
        assert r["region_px"] is not None and r["in_region"] is not None
    t2 = (out / "report" / "table2.md").read_text()
    assert "no-aux (w/o L_conn & L_topo)" in t2 and "95.83" in t2 and "full (full model)" in t2
    assert (out / "report" / "fig_examples_dense.png").is_file()


@pytest.mark.slow
def test_suite_dir_adds_a_users_folder(tmp_path: Path) -> None:
    folder = tmp_path / "mymaps"
    folder.mkdir()
    grid = np.ones((24, 40), dtype=bool)
    grid[1:-1, 1:-1] = False
    grid[4:20, 18:21] = True  # a wall with gaps above and below
    rows = ["".join("@" if v else "." for v in row) for row in grid]
    (folder / "room.map").write_text(f"type octile\nheight 24\nwidth 40\nmap\n" + "\n".join(rows) + "\n")
    out = tmp_path / "d"
    assert main(["bench", "--quick", "--suite", "dense", "--suite-dir", str(folder), "--n", "3",
                 "--methods", "astar", "--out", str(out), "-q", "--no-report"]) == 0
    probs = [p for p in S.read_problems(out / "problems.jsonl") if p.suite == "mymaps"]
    assert len(probs) == 3 and all(p.id.startswith("mymaps/room/p") for p in probs)
    assert all(p.reachable and p.ref_length <= p.grid_length + 1e-9 for p in probs)


def test_bad_options_are_clean_errors(tmp_path: Path, capsys) -> None:
    with pytest.raises(ConfigError):
        parse_shard("2/2")
    with pytest.raises(ConfigError):
        S.suite_specs(["forest"], 2)
    assert main(["bench", "--quick", "--shard", "1/x", "--out", str(tmp_path / "x")]) == 1
    assert main(["bench", "--quick", "--methods", "nope", "--out", str(tmp_path / "y")]) == 1
    err = capsys.readouterr().err
    assert "--shard" in err and "unknown method 'nope'" in err
    with pytest.raises(ConfigError):
        M.get_method("nope")
    with pytest.raises(ConfigError):
        M.register_method(M.get_method("astar"))  # names are unique
    shutil.rmtree(tmp_path / "x", ignore_errors=True)
