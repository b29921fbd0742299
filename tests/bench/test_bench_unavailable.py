"""A method that cannot run here is reported once, up front (naming the extra); a bench where no
method can run is an error, not an empty report; the report never breaks on a method without one
successful run; every length ratio says what it is over (exact optimum or Theta*)."""
from __future__ import annotations

import importlib.util
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from cprpn.bench import plots
from cprpn.bench import runner as R
from cprpn.bench import store
from cprpn.bench import suites as S
from cprpn.bench.methods import BuiltMethod, MethodUnavailable
from cprpn.bench.record import error_record
from cprpn.bench.report import write_report
from cprpn.bench.runner import BenchConfig, run_bench
from cprpn.cli import main
from cprpn.planning.validate import validate_path

QUICK_DENSE = ["bench", "--quick", "--suite", "dense", "-q"]


@pytest.fixture
def no_onnxruntime(monkeypatch):
    """This machine as one without the [onnx] extra, whether or not it is installed."""
    real = importlib.util.find_spec
    def find_spec(name, *a, **k):
        return None if name in ("onnx", "onnxruntime") else real(name, *a, **k)

    monkeypatch.setattr(importlib.util, "find_spec", find_spec)


def test_missing_backend_is_one_line_up_front_and_no_folder(tmp_path: Path, capsys,
                                                           no_onnxruntime) -> None:
    out = tmp_path / "onnx"
    assert main([*QUICK_DENSE, "--methods", "cprpn", "--backend", "onnx", "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err and "pip install 'cprpn[onnx]'" in err
    assert err.startswith("cprpn bench: error: ")
    assert not out.exists()  # refused before any problem was built
    # the same from Python, where no CLI check stands in front of the bench
    with pytest.raises(MethodUnavailable, match=r"no method can run here: cprpn: .*cprpn\[onnx\]"):
        run_bench(BenchConfig(out=out, suites=["dense"], quick=True, methods=["cprpn"],
                              backend="onnx", verbose=False))
    assert not out.exists()


def test_missing_backend_skips_only_that_method(tmp_path: Path, capsys, no_onnxruntime) -> None:
    out = tmp_path / "mixed"
    res = run_bench(BenchConfig(out=out, suites=["dense"], quick=True, methods=["astar", "cprpn"],
                                backend="onnx"))
    said = [line for line in capsys.readouterr().out.splitlines() if "cprpn:" in line]
    assert len(said) == 1 and "unavailable" in said[0] and "[onnx]" in said[0]  # once, up front
    assert "[onnx]" in res["skipped"]["cprpn"] and res["tasks"] == 1  # no task built for it
    readme = (write_report(out) / "README.md").read_text()
    assert "## Skipped methods" in readme and "[onnx]" in readme
    assert {r["method"] for r in store.load_results(out)} == {"astar"}


def test_a_module_missing_mid_run_skips_the_method(tmp_path: Path, monkeypatch) -> None:
    run = BuiltMethod.run

    def fake(self, free, problem):
        if self.spec.name == "anyangle":
            raise ModuleNotFoundError("No module named 'onnxruntime'", name="onnxruntime")
        return run(self, free, problem)

    monkeypatch.setattr(BuiltMethod, "run", fake)
    res = run_bench(BenchConfig(out=tmp_path / "m", suites=["dense"], quick=True,
                                methods=["astar", "anyangle"], verbose=False))
    assert "onnxruntime" in res["skipped"]["anyangle"] and "[onnx]" in res["skipped"]["anyangle"]
    assert {r["method"] for r in store.load_results(tmp_path / "m")} == {"astar"}  # no error rows
    with pytest.raises(MethodUnavailable, match="no method can run here: anyangle: module"):
        run_bench(BenchConfig(out=tmp_path / "m2", suites=["dense"], quick=True,
                              methods=["anyangle"], verbose=False))


def test_unreadable_weights_alone_is_exit_1_not_an_empty_report(tmp_path: Path, capsys) -> None:
    weights = tmp_path / "weights.txt"
    weights.write_text("not a checkpoint\n")
    out = tmp_path / "w"
    assert main([*QUICK_DENSE, "--methods", "cprpn", "--weights", str(weights), "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "weights.txt" in err and "Traceback" not in err
    assert not (out / "report").exists()
    # the bench itself (no CLI check in front): the workers find it, and it is an error
    with pytest.raises(MethodUnavailable, match="no method can run here: cprpn: WeightsError"):
        run_bench(BenchConfig(out=out, suites=["dense"], quick=True, methods=["cprpn"],
                              weights=str(weights), verbose=False))


def test_report_of_a_method_without_one_success(tmp_path: Path) -> None:
    out = tmp_path / "fail"
    run_bench(BenchConfig(out=out, suites=["dense", "sparse"], quick=True, methods=["astar"],
                          verbose=False))
    shutil.rmtree(out / "results")  # keep the problems; the only method fails on every one
    with store.ResultsAppender(out, (0, 1)) as results:
        for p in S.read_problems(store.problems_file(out)):
            results.write(error_record("cprpn", p, ModuleNotFoundError("onnxruntime"), (0, 1)))
    rep = write_report(out)  # no log-scale ValueError
    readme = (rep / "README.md").read_text()
    assert "no successful runs" in readme and (rep / "fig_sparse_dense.png").is_file()
    assert "no successful runs" in (rep / "table1.md").read_text()


def test_log_axes_take_series_without_a_positive_value(tmp_path: Path) -> None:
    none = {"cprpn": {"dense": {"time_s": None, "region_px": None},
                      "sparse": {"time_s": None, "region_px": None}}}
    assert plots.sparse_dense_bars(none, tmp_path / "a.png").is_file()
    assert plots.latency_sorted({"astar": {"p": 0.0}, "cprpn": {"p": np.nan}}, "astar",
                                tmp_path / "b.png").is_file()
    assert plots.scaling_loglog({"cprpn": [(256, 0.0, None)]}, tmp_path / "c.png", 0.05).is_file()


def test_references_are_exact_recorded_and_labelled(tmp_path: Path, monkeypatch) -> None:
    specs = S.suite_specs(["dense"], 2, quick=True)
    probs = S.build_problems(specs)
    for p in probs:
        assert p.reachable and p.ref_kind == S.REF_EXACT and p.ref_length <= p.grid_length + 1e-9
        assert validate_path(S.problem_free(p), np.asarray(p.ref_path), p.start, p.goal).ok
    out = tmp_path / "exact"
    run_bench(BenchConfig(out=out, suites=["dense"], quick=True, methods=["astar"], verbose=False))
    write_report(out)
    assert "length ratio vs optimum" in (out / "report" / "table1.md").read_text()
    recs = store.load_results(out)
    assert {r["ref_kind"] for r in recs} == {S.REF_EXACT}
    # beyond the size bound: Theta*, and every label says it is not the optimum
    monkeypatch.setattr(S, "REFERENCE_MAX_CORNERS", 0)
    out = tmp_path / "theta"
    run_bench(BenchConfig(out=out, suites=["dense"], quick=True, methods=["astar"], verbose=False))
    write_report(out)
    assert {p.ref_kind for p in S.read_problems(store.problems_file(out))} == {S.REF_THETA}
    readme = (out / "report" / "README.md").read_text()
    assert "length ratio vs Theta* (not optimal)" in readme and "vs optimum" not in readme


def test_queries_stored_before_ref_kind_still_load_as_theta_star() -> None:
    p = S.build_problems(S.suite_specs(["dense"], 1, quick=True))[0]
    old = json.loads(p.to_json())
    del old["ref_kind"]  # the format of every problems.jsonl written before the exact reference
    back = S.BenchQuery.from_dict(old)
    assert back.ref_kind == S.REF_THETA and back.ref_length == p.ref_length
    unreachable = {**old, "expected": S.NO_PATH_EXPECTED, "ref_length": None}
    assert S.BenchQuery.from_dict(unreachable).ref_kind is None
    assert not hasattr(S, "Problem")  # one Problem in cprpn: planning's
    onnx = BenchConfig(out="x", backend="onnx").resolved()
    assert R.unavailable_reason(R.get_method("astar"), onnx) is None  # takes no backend
