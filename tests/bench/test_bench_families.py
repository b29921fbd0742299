"""The procedural-family suites (``cprpn bench --suite families`` / ``family-NAME``): held-out
test-dense seeds in each family, the dataset builder's pairs and references, a map source the
bench can rebuild, and a per-suite report table. Tiny maps (96-128 px) and fast methods only."""
from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from cprpn.bench import suites as S
from cprpn.cli import main
from cprpn.data.build import make_env
from cprpn.data.splits import get_split, split_of_seed
from cprpn.errors import ConfigError
from cprpn.maps.families import FAMILIES

SIZE = 128


def test_families_expand_to_one_suite_per_family() -> None:
    specs = S.suite_specs(["families"], 4)
    assert [s.name for s in specs] == [f"family-{f}" for f in FAMILIES] == list(S.FAMILY_SUITES)
    assert {s.kind for s in specs} == {"family"} and [s.family for s in specs] == list(FAMILIES)
    assert {s.size_px for s in specs} == {480}  # the paper's map size, like the forest suites
    assert {s.size_px for s in S.suite_specs(["family-maze"], 2, quick=True)} == {128}
    # named twice (group + single): one suite; a spec survives bench.json's round trip
    both = S.suite_specs(["family-maze", "families"], 2)
    assert [s.name for s in both].count("family-maze") == 1 and len(both) == len(FAMILIES)
    d = both[0].to_dict()
    assert d["family"] == "maze" and S.SuiteSpec(**d) == both[0]
    # the other suites' specs carry no family key (folders written before resume unchanged)
    assert "family" not in S.suite_specs(["dense"], 2)[0].to_dict()
    with pytest.raises(ConfigError, match="--size"):
        S.suite_specs(["family-cave"], 1, size_px=16)
    with pytest.raises(ConfigError, match="unknown suite"):
        S.suite_specs(["family-nope"], 1)


def test_family_problems_are_the_builders_test_dense_queries() -> None:
    specs = S.suite_specs(["family-indoor"], 3, size_px=SIZE, pairs_per_map=3)
    probs = S.build_problems(specs)
    env, _ = make_env(get_split("test-dense").start, family="indoor", size_px=SIZE)
    assert len(probs) == 3
    for p, smp in zip(probs, env.samples):  # the first pairs the builder draws, same references
        assert p.source == {"kind": "family", "family": "indoor", "seed": 200_000, "size_px": SIZE}
        assert split_of_seed(p.source["seed"]) == "test-dense"  # training builds use "train"
        assert p.meta["family"] == "indoor" and p.meta["split"] == "test-dense"
        assert p.start == tuple(smp.start) and p.goal == tuple(smp.goal)
        # the builder's any-angle length is Theta*'s; the bench's reference is the exact optimum
        assert p.ref_kind == S.REF_EXACT and p.ref_length <= smp.length_anyangle + 1e-9
        assert p.grid_length == pytest.approx(smp.length_8conn)
        assert p.inflation_px == pytest.approx(2.0) and S.problem_resolution(p) == 0.05
    S._FREE.clear()  # problem_free rebuilds the map from the source alone
    assert np.array_equal(S.problem_free(probs[0]), env.free)
    # one map per problem by default, consecutive seeds; deterministic
    one = S.build_problems(S.suite_specs(["family-indoor"], 2, size_px=SIZE))
    assert [p.source["seed"] for p in one] == [200_000, 200_001]
    assert [p.to_json() for p in one] == \
        [p.to_json() for p in S.build_problems(S.suite_specs(["family-indoor"], 2, size_px=SIZE))]


def test_every_family_suite_poses_reachable_problems() -> None:
    probs = S.build_problems(S.suite_specs(["families"], 1, size_px=96))
    assert [p.suite for p in probs] == list(S.FAMILY_SUITES)
    for p in probs:  # far-apart pairs with a path; the same seed is a different map per family
        assert p.reachable and p.ref_length >= 96 / 4 and len(p.ref_path) >= 2
    frees = [S.problem_free(p) for p in probs]
    assert all(not np.array_equal(frees[0], f) for f in frees[1:])


def test_tiny_family_run_reports_the_suite_table(tmp_path: Path) -> None:
    out = tmp_path / "fam"
    cmd = ["bench", "--suite", "family-indoor", "--n", "2", "--size", str(SIZE), "--methods",
           "astar", "anyangle", "region-oracle", "--out", str(out), "-q"]
    assert main(cmd) == 0
    rep = out / "report"
    recs = [json.loads(line) for line in (rep / "results.jsonl").read_text().splitlines()]
    assert len(recs) == 3 * 2 and all(r["correct"] and r["valid"] is True for r in recs)
    assert all(r["length_ratio"] >= 1.0 - 1e-9 for r in recs if r["method"] == "anyangle")  # vs the optimum
    readme = (rep / "README.md").read_text()
    section = readme.split("## Suite `family-indoor`\n", 1)[1].split("\n## ", 1)[0]
    header = section.strip().splitlines()[0]
    for col in ("success %", "in-region %", "region px", "length ratio"):
        assert col in header
    assert {line.split("|")[1].strip() for line in section.strip().splitlines()[2:]} == \
        {"astar", "anyangle", "region-oracle"}
    with open(rep / "summary.csv") as f:
        rows = {r["method"]: r for r in csv.DictReader(f) if r["suite"] == "family-indoor"}
    oracle = rows["region-oracle"]  # the ground-truth corridor holds the path: rung 0 every time
    assert float(oracle["success_pct"]) == 100.0 and float(oracle["in_region_pct"]) == 100.0
    assert float(oracle["region_px_mean"]) > 0 and 0.9 < float(oracle["ratio_max"]) < 1.1
    assert f"family indoor {SIZE} px, seeds 200000+" in readme  # the problems table
    assert not (rep / "table1.md").exists()  # Table I is the paper's forest protocol
    assert main(cmd[:-1] + ["--resume", "-q"]) == 0  # the stored spec resumes
