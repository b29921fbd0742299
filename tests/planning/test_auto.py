"""The default planner ``auto``: A* where its cost model predicts A* is cheaper, the corridor
where it predicts the corridor is, A* capped at the corridor's predicted cost (then the corridor
plans), an exact proof when no path exists, and ``info["auto"]`` saying what ran."""
from __future__ import annotations

import math

import numpy as np
import pytest

from cprpn.planning.auto import AutoPlanner, ChoiceCost, octile_px
from cprpn.planning.base import NO_PATH, OK, _warmup_forest
from cprpn.planning.problem import Problem
from cprpn.planning.registry import capabilities, get_planner
from cprpn.planning.validate import assert_valid

pytest.importorskip("torch")


@pytest.fixture(scope="module")
def auto() -> AutoPlanner:
    planner = get_planner("auto")
    planner.warm_up()
    return planner


def _comb(n: int = 96) -> tuple[np.ndarray, tuple, tuple]:
    """Walls from alternate sides: the path zig-zags, A* expands most of the map."""
    free = np.ones((n, n), dtype=bool)
    for i, c in enumerate(range(8, n - 8, 8)):
        if i % 2:
            free[4:, c] = False
        else:
            free[:-4, c] = False
    return free, (2.0, 48.0), (n - 3.0, 48.0)


def test_small_forest_plans_with_astar_and_says_so(auto):
    free, start, goal = _warmup_forest(160)  # a seeded forest, start and goal in opposite corners
    problem = Problem(free, start, goal)
    r = auto.solve(problem)
    assert r.status == OK and r.planner == "auto" and r.info["auto"]["chose"] == "astar"
    assert_valid(free, r.path, start, goal)
    exact = get_planner("astar").solve(problem)
    assert r.length_px <= exact.length_px + 1e-6  # the grid path, shortcut


def test_a_corridor_predicted_cheaper_runs_the_corridor(auto):
    free, start, goal = _comb()
    saved = auto.cost
    auto.cost = ChoiceCost(s_per_expansion=1.0)  # A* "costs" a second per expansion
    try:
        r = auto.solve(Problem(free, start, goal))
    finally:
        auto.cost = saved
    assert r.status == OK and r.planner == "auto" and r.info["auto"]["chose"] == "cprpn"
    assert "astar_capped_at" not in r.info["auto"]
    assert_valid(free, r.path, start, goal)


def test_astar_stops_at_the_corridors_cost_then_the_corridor_plans(auto, monkeypatch):
    free, start, goal = _comb()
    saved = auto.cost
    auto.cost = ChoiceCost(kappa=1e-6)  # A* predicted nearly free ...
    monkeypatch.setattr(auto.cost, "learned_s", lambda learned, problem: 1e-6)  # ... the corridor too
    try:
        r = auto.solve(Problem(free, start, goal))
        kappa_after = math.exp(auto.cost.log_kappa)
    finally:
        auto.cost = saved
    assert r.status == OK and r.info["auto"]["chose"] == "cprpn"
    assert r.info["auto"]["astar_capped_at"] == 4096 and "astar_capped" in r.timings
    assert_valid(free, r.path, start, goal)
    assert kappa_after > 1e-6  # the capped run raised the estimate: next time it predicts more


def test_no_path_is_proved_by_astar(auto):
    free = np.ones((64, 64), dtype=bool)
    free[:, 30:33] = False
    r = auto.solve(Problem(free, (5.0, 5.0), (60.0, 60.0)))
    assert r.status == NO_PATH and r.info["auto"]["chose"] == "astar"


def test_the_cost_model_learns_from_what_it_measures():
    cost = ChoiceCost(s_per_expansion=1e-7, kappa=0.01)
    d = 100.0
    assert cost.expansions(d, 50) == 50  # never more than the free pixels
    before = cost.exact_s(d, 10**9)
    cost.observe_exact(d, 40000, 40000 * 1e-6, capped=False)  # slower and wider than thought
    assert cost.exact_s(d, 10**9) > before
    low = math.exp(cost.log_kappa)
    cost.observe_exact(d, 10, 1e-6, capped=True)  # a capped run never lowers the estimate
    assert math.exp(cost.log_kappa) == pytest.approx(low)
    assert octile_px((0, 0), (3, 4)) == pytest.approx(4 + (math.sqrt(2) - 1) * 3)


def test_auto_takes_the_networks_options():
    assert capabilities("auto").region_rule and capabilities("cprpn").region_rule
    planner = get_planner("auto", threshold=0.4)
    assert planner.learned.rule is not None and planner.name == "auto"


def test_warm_up_calibrates_the_corridors_prediction_on_warm_forwards(auto):
    """The proposer's scale and the region planner's share come from warm plans at warm-up
    (the cold first forward is no measure; a prediction never corrected would keep A* chosen)."""
    assert auto.learned.proposer.cost.scale != 1.0
    assert auto.cost.region_share != ChoiceCost().region_share
