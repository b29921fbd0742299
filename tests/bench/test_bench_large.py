"""The large-map suite (``cprpn bench --suite large``): training-scale forests of several sizes,
far-apart seeded pairs, any-angle references, per-method worker processes, the scaling table and
figure. Tiny sizes (256/512 px) and fast methods only."""
from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from cprpn.bench import problem_maps
from cprpn.bench import suites as S
from cprpn.cli import main
from cprpn.data.splits import split_of_seed
from cprpn.errors import ConfigError
from cprpn.search.connectivity import free_components

SIZES = (256, 512)


def _specs(n: int = 2, pairs: int = 1):
    return S.suite_specs(["large"], 100, large_sizes=list(SIZES), large_n=n, pairs_per_map=pairs)


def test_large_problems_follow_the_documented_rules() -> None:
    probs = S.build_problems(_specs())
    assert [p.suite for p in probs] == ["large-256"] * 2 + ["large-512"] * 2
    for p in probs:
        side = p.source["size_px"]
        assert p.large and p.source["keep_scale"] is True and p.source["density"] == "dense"
        assert p.source["seed"] >= S.LARGE_SEED_START and split_of_seed(p.source["seed"]) is None
        assert p.inflation_px == pytest.approx(2.0)
        free = S.problem_free(p)
        assert free.shape == (side, side) and free.dtype == bool
        (sx, sy), (gx, gy) = p.start, p.goal
        assert np.hypot(sx - gx, sy - gy) >= side / 2  # far apart ...
        labels = free_components(free)[0]
        assert labels[int(sy), int(sx)] == labels[int(gy), int(gx)] > 0  # ... in one component
        assert p.reachable and p.ref_length >= np.hypot(sx - gx, sy - gy) - 1e-9
        assert p.grid_length is None and len(p.ref_path) >= 2  # any-angle reference only
    # deterministic, and the two pairs of one size come from two maps unless asked otherwise
    again = S.build_problems(_specs())
    assert [p.to_json() for p in again] == [p.to_json() for p in probs]
    assert len({p.source["seed"] for p in probs if p.suite == "large-256"}) == 2
    one_map = S.build_problems(_specs(n=2, pairs=2))
    assert len({p.source["seed"] for p in one_map if p.suite == "large-256"}) == 1


def test_large_spec_defaults_and_bad_sizes() -> None:
    full = S.suite_specs(["large"], 100)
    assert [s.size_px for s in full] == list(S.LARGE_SIZES_PX) and {s.n for s in full} == {S.LARGE_N}
    quick = S.suite_specs(["large"], 2, quick=True)
    assert [s.size_px for s in quick] == list(S.LARGE_QUICK_SIZES_PX)
    # the dense/sparse specs are what they were (a folder from before stays resumable)
    dense = S.suite_specs(["dense"], 3)[0].to_dict()
    assert dense["kind"] == "forest" and dense["size_px"] == 480 and "keep_scale" not in dense
    for bad in ([32], [256, 256], [256.5]):
        with pytest.raises(ConfigError):
            S.suite_specs(["large"], 1, large_sizes=bad)


def test_free_mask_cache_is_bounded_by_bytes(monkeypatch) -> None:
    monkeypatch.setattr(problem_maps, "FREE_CACHE_BYTES", 300_000)  # room for one 512 px mask, not two
    S._FREE.clear()
    srcs = [json.dumps({"kind": "forest", "seed": s, "density": "dense", "size_px": 512,
                        "keep_scale": True}, sort_keys=True) for s in (1, 2)]
    a = S._free_cached(srcs[0], 2.0)
    assert S._free_cached(srcs[0], 2.0) is a  # a hit
    S._free_cached(srcs[1], 2.0)
    assert S._free_cached(srcs[0], 2.0) is not a  # evicted by the second map, rebuilt equal
    np.testing.assert_array_equal(S._free_cached(srcs[0], 2.0), a)
    S._FREE.clear()


@pytest.mark.slow
def test_tiny_large_run_writes_the_scaling_table_and_figure(tmp_path: Path) -> None:
    out = tmp_path / "large"
    assert main(["bench", "--suite", "large", "--sizes", *map(str, SIZES), "--large-n", "2",
                 "--methods", "astar", "anyangle", "--out", str(out), "-q"]) == 0
    rep = out / "report"
    meta = json.loads((out / "bench.json").read_text())
    assert meta["runs"][-1]["isolated"] is True and meta["contention"] == 0
    assert not (out / "regions").exists()  # no example regions for large maps
    assert not (rep / "table1.md").exists()  # Table I is the 480 px protocol; not run here
    recs = [json.loads(line) for line in (rep / "results.jsonl").read_text().splitlines()]
    assert len(recs) == 2 * 2 * len(SIZES)
    pids = {r["method"]: set() for r in recs}
    for r in recs:
        pids[r["method"]].add(r["pid"])
        assert r["correct"] and r["valid"] is True
        assert r["mem_rss_peak_mb"] > 20 and r["mem_rss_peak_mb"] >= r["mem_peak_mb"]
        if r["method"] == "anyangle":  # Theta* over the exact optimum (affordable at these sizes)
            assert r["ref_kind"] == S.REF_EXACT and r["length_ratio"] >= 1.0 - 1e-9
    assert not (pids["astar"] & pids["anyangle"])  # each method in its own worker process
    with open(rep / "scaling.csv") as f:
        rows = list(csv.DictReader(f))
    assert [(r["method"], int(r["map side px"])) for r in rows] == \
        [(m, s) for m in ("anyangle", "astar") for s in SIZES]
    for r in rows:
        assert float(r["success %"]) == 100.0 and int(r["n"]) == 2
        assert float(r["map side m"]) == pytest.approx(int(r["map side px"]) * 0.05)
        assert float(r["peak RSS MB (max)"]) > 0
        if r["method"] == "astar":
            assert float(r["median / astar median"]) == 1.0
    readme = (rep / "README.md").read_text()
    assert "## Scaling: large forests at the training scale" in readme
    assert "![end-to-end time vs map side](fig_scaling.png)" in readme
    assert (rep / "fig_scaling.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "training scale" in readme  # the problems table names the generator mode


def test_large_options_need_the_large_suite(tmp_path: Path, capsys) -> None:
    assert main(["bench", "--quick", "--suite", "dense", "--sizes", "256", "--methods", "astar",
                 "--out", str(tmp_path / "x"), "-q"]) == 1
    assert "--suite large" in capsys.readouterr().err
    assert main(["bench", "--suite", "large", "--sizes", "16", "--methods", "astar",
                 "--out", str(tmp_path / "y"), "-q"]) == 1
    assert "--sizes" in capsys.readouterr().err
    assert main(["bench", "--suite", "large", "--n", "3", "--methods", "astar",
                 "--out", str(tmp_path / "z"), "-q"]) == 1
    assert "--large-n" in capsys.readouterr().err
