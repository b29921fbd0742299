"""The network-backed planner end to end, on a tiny randomly initialised checkpoint (fast)."""
import json

import numpy as np
import pytest
import torch

from cprpn.cli import main
from cprpn.errors import ConfigError, WeightsError
from cprpn.data.build import sample_pairs
from cprpn.maps.forest import random_forest
from cprpn.metrics_seg import connectivity_ok
from cprpn.models.checkpoint import save_checkpoint
from cprpn.models.cprpn import build_model
from cprpn.planning.base import INVALID
from cprpn.planning.learned import LearnedPlanner
from cprpn.planning.problem import Problem
from cprpn.planning.region_rule import ConnectingThreshold, FixedThreshold, connecting_threshold
from cprpn.planning.registry import get_planner
from cprpn.planning.validate import validate_path
from cprpn.search.anyangle import theta_star


@pytest.fixture(scope="module")
def problems():
    out = []
    for seed in (200_000, 200_001, 300_000):
        free = random_forest(seed, "dense" if seed < 300_000 else "sparse", size_px=96).inflate(0.1).free
        for s, g in sample_pairs(free, np.random.default_rng(seed), 2, min_dist_px=30):
            out.append((free, s, g))
    return out


def test_learned_planner_always_returns_a_valid_path(tiny_ckpt, problems):
    planner = get_planner("cprpn", weights=tiny_ckpt, backend="inference_mode")
    assert isinstance(planner, LearnedPlanner)
    for free, s, g in problems:
        res = planner.plan(free, s, g)
        assert res.success, res.status
        assert validate_path(free, res.path, s, g).ok
        assert res.rung in (0, 1, 2, 3)
        t = res.timings
        assert t["inference"] > 0 and t["total"] >= t["inference"] + t["planner"] - 1e-9
        ref = theta_star(free, s, g)
        assert res.length_px >= ref.length * 0.97  # cannot beat the any-angle optimum by much


def test_probability_map_and_threshold(tiny_ckpt, problems):
    planner = LearnedPlanner(weights=tiny_ckpt, backend="inference_mode", threshold=0.5)
    free, s, g = problems[0]
    proposal = planner.propose(Problem(free, s, g))
    prob = proposal.prob
    assert proposal.cutoff == 0.5 and np.array_equal(proposal.region, prob >= 0.5)
    assert prob.shape == free.shape and prob.dtype == np.float32
    assert 0.0 <= prob.min() and prob.max() <= 1.0
    # threshold 0 -> the region is the whole free map, so the planner stays in region (rung 0)
    res = LearnedPlanner(weights=tiny_ckpt, backend="inference_mode", threshold=0.0).plan(free, s, g)
    assert res.rung == 0 and res.region_px == int(free.sum())


def test_invalid_start_is_a_status_not_a_crash(tiny_ckpt, problems):
    free, s, g = problems[0]
    blocked = np.argwhere(~free)[0]
    res = LearnedPlanner(weights=tiny_ckpt, backend="inference_mode").plan(free, (blocked[1], blocked[0]), g)
    assert res.status == INVALID and "start" in res.info["reason"]


def test_demo_cli_writes_png_and_reports(tiny_ckpt, tmp_path, capsys):
    out = tmp_path / "demo.png"
    rc = main(["demo", "--weights", str(tiny_ckpt), "--size", "96", "--backend", "inference_mode",
               "--out", str(out)])
    text = capsys.readouterr().out
    assert rc == 0, text
    assert out.stat().st_size > 5000
    assert "validator: ok" in text and "ratio" in text


def test_plan_cli_with_cprpn_planner(tiny_ckpt, tmp_path):
    free = random_forest(5, size_px=96).inflate(0.1)
    from cprpn.maps.io import save_map
    save_map(free, tmp_path / "m.npy")
    (s, g), = sample_pairs(free.free, np.random.default_rng(1), 1, min_dist_px=30)
    out = tmp_path / "p.json"
    rc = main(["plan", "--map", str(tmp_path / "m.npy"), "--start", f"{s[0]},{s[1]}", "--goal", f"{g[0]},{g[1]}",
               "--planner", "cprpn", "--weights", str(tiny_ckpt), "--robot-radius-m", "0", "--out", str(out)])
    assert rc == 0
    d = json.loads(out.read_text())
    assert d["success"] and d["planner"] == "cprpn" and "inference" in d["timings_s"]


def _two_lane_prob():
    """64 px open map; two lanes join start and goal: a confident but longer upper lane (0.9, with
    one 0.6 pixel), a direct lower one at 0.4, background 0.1."""
    free = np.ones((64, 64), bool)
    prob = np.full(free.shape, 0.1, np.float32)
    prob[10:13, 4:60] = 0.9
    prob[10:50, 4:7] = 0.9
    prob[10:50, 57:60] = 0.9
    prob[10:13, 30] = 0.6       # a full-width weak column: the upper route's bottleneck is 0.6
    prob[47:50, 7:57] = 0.4
    return free, prob, (5.0, 48.0), (58.0, 48.0)


def test_connecting_threshold_is_the_route_bottleneck():
    free, prob, s, g = _two_lane_prob()
    t = connecting_threshold(free, prob, s, g, 0.2, 0.95)
    assert 0.6 - 1 / 128 <= t <= 0.6                         # the upper route's weakest pixel
    assert connectivity_ok(prob >= t, free, s, g)
    assert not connectivity_ok(prob >= t + 1 / 64, free, s, g)
    assert connecting_threshold(free, prob, s, g, 0.2, 0.5) == 0.5  # hi already connects
    assert connecting_threshold(free, prob, s, g, 0.65, 0.9) is None  # nothing in range does
    blocked = free.copy()
    blocked[:, 31] = False                                   # a wall: no cut-off connects
    assert connecting_threshold(blocked, prob, s, g, 0.05, 0.9) is None


def test_planner_with_threshold_range_uses_the_connecting_cut_off(tiny_ckpt, problems):
    free, prob, s, g = _two_lane_prob()
    planner = LearnedPlanner(weights=tiny_ckpt, backend="inference_mode", threshold_range=(0.3, 0.95))
    assert planner.rule == ConnectingThreshold(0.3, 0.95)
    used = planner.rule.choose(free, prob, s, g)
    region = prob >= used
    res = planner.planner.plan(free, s, g, region)
    assert res.success and res.rung == 0
    assert res.region_px == int((region & free).sum()) < int((prob >= 0.3).sum())
    fixed = LearnedPlanner(weights=tiny_ckpt, backend="inference_mode", threshold=0.7)
    assert fixed.rule == FixedThreshold(0.7) and fixed.rule.choose(free, prob, s, g) == 0.7
    # nothing in [0.65, 0.9] connects -> the low end, the widest region, for the repairs
    assert ConnectingThreshold(0.65, 0.9).choose(free, prob, s, g) == 0.65
    # a real problem end to end, stored-in-checkpoint rule
    f2, s2, g2 = problems[0]
    res2 = planner.plan(f2, s2, g2)
    assert res2.success and validate_path(f2, res2.path, s2, g2).ok
    assert 0.3 <= res2.info["threshold"] <= 0.95


def test_region_rule_stored_in_checkpoint_and_checked(tmp_path):
    path = tmp_path / "r.pt"
    planning = {"region_rule": {"kind": "connecting", "lo": 0.3, "hi": 0.9}, "resolution_m": 0.05}
    save_checkpoint(path, build_model("tiny"), planning=planning)
    planner = LearnedPlanner(weights=path, backend="inference_mode")
    assert planner.rule == ConnectingThreshold(0.3, 0.9)
    assert planner.predictor.meta.resolution_m == 0.05 and planner.predictor.meta.inflation_m == 0.1
    # an explicit fixed threshold overrides the stored rule
    assert LearnedPlanner(weights=path, backend="inference_mode", threshold=0.6).rule == FixedThreshold(0.6)
    for bad in ((0.9, 0.3), (0.0, 0.5), ("a", 0.5), (0.5,), (0.2, float("nan"))):
        with pytest.raises(ConfigError, match="threshold range"):
            LearnedPlanner(weights=path, backend="inference_mode", threshold_range=bad)
    for bad in (2, -1, float("nan"), "x"):
        with pytest.raises(ConfigError, match="threshold"):
            LearnedPlanner(weights=path, backend="inference_mode", threshold=bad)
    # a checkpoint without the field plans with the default fixed cut-off; a bad field is refused
    save_checkpoint(tmp_path / "plain.pt", build_model("tiny"))
    assert LearnedPlanner(weights=tmp_path / "plain.pt", backend="inference_mode").rule == FixedThreshold(0.5)
    save_checkpoint(tmp_path / "bad.pt", build_model("tiny"), planning={"region_rule": {"kind": "magic"}})
    with pytest.raises(WeightsError, match="region rule"):
        LearnedPlanner(weights=tmp_path / "bad.pt", backend="inference_mode")


def test_fast_paths_skip_the_network(tiny_ckpt):
    free = np.ones((64, 64), bool)
    free[20:40, 30:34] = False
    planner = LearnedPlanner(weights=tiny_ckpt, backend="inference_mode")
    for s, g in (((5.0, 5.0), (60.0, 10.0)), ((7.0, 7.0), (7.0, 7.0))):
        res = planner.plan(free, s, g)
        assert res.success and res.info["fast_path"] and "inference" not in res.timings
        assert res.path.tolist() == [list(s), list(g)]
    res = planner.plan(free, (10.0, 30.0), (55.0, 30.0))  # the wall is in the way: the network runs
    assert res.success and "fast_path" not in res.info and res.timings["inference"] > 0


def test_second_look_at_twice_the_resolution_when_the_region_holds_no_path():
    # a held-out maze (the bench's family-maze/200002): its 2-px walls vanish from the shipped
    # weights' 120² view, the region crosses them and the planner needs its ladder; at twice the
    # resolution (240²) the walls stand and the path lies inside the region
    from cprpn.data.build import env_map
    from cprpn.maps.grid import inflate_mask

    free = ~inflate_mask(env_map(200002, "maze", None, 480).occupied, 2.0)
    problem = Problem(free, (9.0, 39.0), (464.0, 149.0), resolution=0.05)
    planner = LearnedPlanner()
    first = planner.propose(problem)
    assert planner.proposer.finer_factor(problem, first) == pytest.approx(first.view.factor / 2)
    assert planner.planner.solve(problem.with_region(first.region)).rung > 0
    res = planner.solve(problem)
    assert res.success and res.rung == 0 and res.info["finer_look_used"] and res.info["first_look_rung"] > 0
    assert res.info["finer_look"] == pytest.approx(first.view.factor / 2)
    assert res.info["network_input"] == [240, 240]
    assert validate_path(free, res.path, problem.start, problem.goal).ok
    no_look = LearnedPlanner(predictor=planner.predictor)  # same weights: a fast path never looks twice
    assert "finer_look" not in no_look.solve(Problem(free, (9.0, 39.0), (10.0, 39.0))).info


def test_second_look_stays_within_the_view_bound():
    from cprpn.planning.predictor import NetworkView
    from cprpn.planning.proposal import Proposal

    planner = LearnedPlanner().proposer

    def proposal(shape, factor):
        view = NetworkView(np.ones((2, 2), bool), (0.0, 0.0), (1.0, 1.0), factor, shape)
        return Proposal(np.zeros(shape, bool), np.zeros((2, 2), np.float32), view, 0.5)

    assert planner.finer_factor(Problem(np.ones((480, 480), bool), (1, 1), (9, 9)), proposal((480, 480), 4.0)) == 2.0
    small = Problem(np.ones((512, 512), bool), (1, 1), (9, 9), resolution=1.0)
    assert planner.finer_factor(small, proposal((512, 512), 1.0)) is None  # at the map's own pixels
    assert planner.finer_factor(small, proposal((512, 512), 1.6)) == 1.0   # never finer than the map
    big = Problem(np.ones((7680, 7680), bool), (1, 1), (9, 9), resolution=0.05)
    assert planner.finer_factor(big, proposal((7680, 7680), 12.0)) is None  # 1280² > 2 x the 320 cap
