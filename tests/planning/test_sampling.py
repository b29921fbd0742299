"""OMPL RRT* / Informed RRT* baselines: valid paths, masks respected, protocols, fast failures."""
from __future__ import annotations

import math
import time

import numpy as np
import pytest
from scipy import ndimage

from cprpn.errors import ConfigError
from cprpn.maps.forest import random_forest
from cprpn.planning.base import INVALID, NO_PATH, NOT_FOUND, OK, TIMEOUT
from cprpn.planning.registry import get_planner
from cprpn.planning.sampling import OMPLPlanner, _close_to_goal
from cprpn.planning.stop import first_solution, protocol, time_limit
from cprpn.search.anyangle import theta_star
from cprpn.search.geometry import los, path_collision_free

NAMES = ["rrtstar", "informed-rrtstar", "rrtstar-masked", "informed-rrtstar-masked"]
LIMIT_S = 3.0  # generous: the first protocol returns at its first solution anyway
FIRST = first_solution() | time_limit(LIMIT_S)


@pytest.fixture(scope="module", autouse=True)
def _warm_numba():
    los(np.ones((2, 2), bool), 0.0, 0.0, 1.0, 1.0)  # JIT load off the timed tests' clocks


@pytest.fixture(scope="module")
def forest():
    """A 96 px sparse forest with start/goal in opposite corners of its largest component."""
    free = random_forest(5, "sparse", size_px=96).inflate(0.1).free
    labels, _ = ndimage.label(free)
    cells = np.argwhere(labels == np.argmax(np.bincount(labels.ravel())[1:]) + 1)  # (row, col)
    start = tuple(float(v) for v in cells[np.argmin(cells.sum(1))][::-1])
    goal = tuple(float(v) for v in cells[np.argmax(cells.sum(1))][::-1])
    ref = theta_star(free, start, goal)
    assert ref.found and ref.length > 100
    # ground-truth-like corridor around the any-angle path
    rr, cc = np.mgrid[:96, :96]
    near = np.zeros_like(free)
    for x, y in np.linspace(ref.path[:-1], ref.path[1:], 40).reshape(-1, 2):
        near |= (cc - x) ** 2 + (rr - y) ** 2 <= 8 ** 2
    return free, start, goal, ref, near & free


@pytest.fixture(scope="module")
def block():
    """An easy map: one block between start and goal (first solutions in a few iterations)."""
    free = np.ones((96, 96), bool)
    free[30:66, 44:52] = False
    start, goal = (10.0, 48.0), (86.0, 50.0)
    return free, start, goal, theta_star(free, start, goal)


def _ends_exactly(path, start, goal) -> bool:
    return tuple(path[0]) == tuple(start) and tuple(path[-1]) == tuple(goal)


@pytest.mark.parametrize("name", NAMES)
def test_every_registered_planner_solves_a_forest(forest, name):
    free, start, goal, ref, mask = forest
    planner = get_planner(name)
    res = planner.plan(free, start, goal, region=mask if planner.region_role else None, stop=FIRST)
    assert res.status == OK and res.planner == name
    assert _ends_exactly(res.path, start, goal)
    assert path_collision_free(free, res.path)
    # no shorter than the continuous optimum (Theta* is within ~1 % of it), and a real detour
    # is impossible to miss: the straight line is blocked on this map
    assert res.length_px >= 0.98 * ref.length
    assert not los(free, *start, *goal)
    assert res.info["time_to_first_s"] is not None and res.info["iterations"] > 0
    assert res.timings["total"] >= res.timings["plan"] > 0


def test_edges_never_slip_through_a_pixel_corner():
    # a diagonal wall of pixels touching only at corners, open beyond row 49: the straight
    # start-goal line crosses it exactly at the corner (22.5, 22.5), which a sampled edge check
    # would let through; the supercover validator must send the tree round the end of the wall
    free = np.ones((64, 64), bool)
    idx = np.arange(50)
    free[idx, idx] = False
    start, goal = (40.0, 5.0), (5.0, 40.0)
    assert not los(free, *start, *goal)
    for proto in ("first", "budget"):
        res = OMPLPlanner("rrtstar").plan(free, start, goal, stop=protocol(proto, budget_s=0.2, reference_length=1e9))
        assert res.status == OK and path_collision_free(free, res.path)
        assert res.length_px > 80  # round the wall's end, not 49.5 px straight through


@pytest.mark.parametrize("name", ["rrtstar-masked", "informed-rrtstar-masked"])
def test_masked_planner_stays_in_an_l_shaped_mask(name):
    # open map; the mask is an L, so the straight start-goal line leaves it
    free = np.ones((64, 64), bool)
    mask = np.zeros_like(free)
    mask[4:12, 4:60] = True
    mask[4:60, 52:60] = True
    start, goal = (6.0, 8.0), (56.0, 56.0)
    res = get_planner(name).plan(free, start, goal, region=mask, stop=time_limit(0.3))
    assert res.status == OK and _ends_exactly(res.path, start, goal)
    cells = np.floor(res.path + 0.5).astype(int)
    assert mask[cells[:, 1], cells[:, 0]].all()          # every vertex in the mask
    assert path_collision_free(mask, res.path)           # every segment too
    assert res.length_px > math.dist(start, goal) + 10   # it went round the corner
    assert res.region_px == int(mask.sum()) and res.info["mask_patched"] is False
    # the unmasked planner cuts straight across
    free_res = get_planner(name.replace("-masked", "")).plan(free, start, goal, stop=time_limit(0.3))
    assert free_res.length_px < res.length_px - 10


def test_masked_region_px_counts_mask_and_free_like_the_region_planner():
    free = np.ones((64, 64), bool)
    free[20:30, 20:30] = False                          # an obstacle inside the mask
    mask = np.zeros_like(free)
    mask[4:60, 4:60] = True
    res = get_planner("rrtstar-masked").plan(free, (6.0, 6.0), (56.0, 56.0), stop=FIRST,
                                                                   region=mask)
    region_res = get_planner("region").plan(free, (6.0, 6.0), (56.0, 56.0), region=mask)
    assert res.region_px == int((mask & free).sum()) == region_res.region_px


def test_goal_reached_round_a_corner_when_no_vertex_sees_it():
    # OMPL stops within 2 px of the goal; here the last vertex is 1.8 px away but behind a
    # blocked pixel, so the exact goal must be joined by local A* (once a false TIMEOUT)
    allowed = np.ones((12, 12), bool)
    allowed[4:7, 5] = False
    pts = np.array([[1.0, 5.0], [4.2, 5.0]])
    goal = (6.0, 5.0)
    assert not los(allowed, 4.2, 5.0, *goal)
    path = _close_to_goal(allowed, pts, (1.0, 5.0), goal)
    assert path is not None and np.array_equal(path[0], [1.0, 5.0]) and np.array_equal(path[-1], goal)
    assert path_collision_free(allowed, path)
    walled = allowed.copy()
    walled[:, 5] = False                                # now nothing joins it: still None
    assert _close_to_goal(walled, pts, (1.0, 5.0), goal) is None


def test_masked_planner_patches_start_and_goal_into_the_mask(forest):
    free, start, goal, ref, mask = forest
    cut = mask.copy()
    r, c = int(start[1]), int(start[0])
    cut[max(r - 1, 0):r + 2, max(c - 1, 0):c + 2] = False  # start lies just outside the mask
    res = get_planner("rrtstar-masked").plan(free, start, goal, region=cut, stop=FIRST)
    assert res.status == OK and res.info["mask_patched"] is True
    assert _ends_exactly(res.path, start, goal) and path_collision_free(free, res.path)


@pytest.mark.parametrize("algorithm", ["rrtstar", "informed-rrtstar"])
def test_target_protocol_reaches_the_reference_bound(block, algorithm):
    free, start, goal, ref = block
    planner = OMPLPlanner(algorithm)
    res = planner.plan(free, start, goal, stop=protocol("target", delta=0.05, time_limit_s=5.0,
                                                        reference_length=ref.length))
    assert res.status == OK and res.info["target_reached"] is True
    assert res.length_px <= 1.05 * ref.length + 1e-9
    assert res.info["target_length"] == pytest.approx(1.05 * ref.length)
    assert 0 < res.info["time_to_target_s"] <= res.timings["plan"] + 1e-9
    assert res.info["time_to_first_s"] <= res.info["time_to_target_s"]
    assert path_collision_free(free, res.path) and _ends_exactly(res.path, start, goal)


def test_unreachable_target_returns_best_path_when_time_runs_out(block):
    free, start, goal, ref = block
    planner = OMPLPlanner("rrtstar")
    t = time.perf_counter()
    res = planner.plan(free, start, goal,  # a target below the optimum
                       stop=protocol("target", time_limit_s=0.5, reference_length=0.5 * ref.length))
    assert 0.5 <= time.perf_counter() - t < 0.5 + 0.5
    assert res.status == OK and res.info["target_reached"] is False
    assert res.info["time_to_target_s"] is None and path_collision_free(free, res.path)


def test_budget_protocol_improves_on_the_first_solution(block):
    free, start, goal, ref = block
    first = OMPLPlanner("rrtstar").plan(free, start, goal, stop=FIRST)
    t = time.perf_counter()
    best = OMPLPlanner("rrtstar").plan(free, start, goal, stop=time_limit(0.4))
    assert 0.4 <= time.perf_counter() - t < 0.4 + 0.5
    assert best.status == OK and best.length_px < first.length_px
    assert best.length_px <= 1.05 * ref.length
    assert best.info["time_to_first_s"] < 0.4 and best.info["iterations"] > first.info["iterations"]


def test_same_seed_same_path_for_the_first_protocol(forest):
    free, start, goal, _, _ = forest
    a = OMPLPlanner("informed-rrtstar", seed=3).plan(free, start, goal, stop=FIRST)
    b = OMPLPlanner("informed-rrtstar", seed=3).plan(free, start, goal, stop=FIRST)
    c = OMPLPlanner("informed-rrtstar", seed=4).plan(free, start, goal, stop=FIRST)
    np.testing.assert_array_equal(a.path, b.path)
    assert a.info["iterations"] == b.info["iterations"]
    assert not np.array_equal(a.path, c.path)


@pytest.mark.parametrize("name", ["rrtstar", "informed-rrtstar-masked"])
def test_disconnected_problem_is_no_path_at_once(name):
    free = np.ones((96, 96), bool)
    free[:, 47:49] = False  # a wall across the map
    t = time.perf_counter()
    planner = get_planner(name)
    res = planner.plan(free, (10.0, 10.0), (80.0, 80.0), stop=time_limit(10.0),
                       region=np.ones_like(free) if planner.region_role else None)
    assert time.perf_counter() - t < 0.2
    assert res.status == NO_PATH and len(res.path) == 0


def test_mask_that_does_not_join_start_and_goal_is_not_found_inside_the_mask():
    free = np.ones((64, 64), bool)
    mask = np.zeros_like(free)
    mask[5:15, 5:15] = True  # holds the start only
    res = get_planner("rrtstar-masked").plan(free, (10.0, 10.0), (50.0, 50.0), region=mask)
    assert res.status == NOT_FOUND and res.info["no_path_scope"] == "mask"  # connected in free space
    assert res.info["mask_patched"] is True  # the goal got its disk, still cut off


@pytest.mark.parametrize("start, goal", [((47.5, 40.0), (80.0, 80.0)), ((10.0, 10.0), (200.0, 5.0)),
                                         ((10.0, 10.0), (float("nan"), 5.0))])
def test_invalid_start_or_goal_is_invalid(start, goal):
    free = np.ones((96, 96), bool)
    free[:, 47:49] = False
    res = OMPLPlanner().plan(free, start, goal)
    assert res.status == INVALID and len(res.path) == 0 and res.info["reason"]


def test_time_limit_is_honoured_on_a_problem_too_hard_for_it():
    # a 1-px-wide serpentine corridor: RRT* cannot thread it in 0.2 s
    free = np.zeros((81, 81), bool)
    free[1::4, 1:80] = True
    for i, r in enumerate(range(1, 77, 4)):
        c = 79 if i % 2 == 0 else 1
        free[r:r + 5, c] = True
    start, goal = (1.0, 1.0), (79.0, 77.0)
    assert theta_star(free, start, goal).found
    for proto in ("first", "target"):
        t = time.perf_counter()
        res = OMPLPlanner("rrtstar").plan(
            free, start, goal, stop=protocol(proto, time_limit_s=0.2, reference_length=100.0))
        assert time.perf_counter() - t < 0.2 + 0.5
        assert res.status == TIMEOUT and len(res.path) == 0
        assert res.info["time_to_first_s"] is None


def test_start_within_goal_tolerance_and_off_centre_points():
    free = np.ones((40, 40), bool)
    res = OMPLPlanner().plan(free, (5.0, 5.0), (5.0, 5.0))
    assert res.status == OK and res.path.shape == (2, 2) and res.length_px == 0.0
    res = OMPLPlanner().plan(free, (5.0, 5.0), (6.0, 5.0), stop=protocol("target", reference_length=1.0))
    assert res.status == OK and res.info["target_reached"] is True
    res = OMPLPlanner().plan(free, (5.3, 5.2), (30.7, 20.4), stop=FIRST)
    assert res.status == OK and _ends_exactly(res.path, (5.3, 5.2), (30.7, 20.4))


def test_simplify_only_shortens(forest):
    free, start, goal, _, _ = forest
    raw = OMPLPlanner(seed=1).plan(free, start, goal, stop=FIRST)
    simp = OMPLPlanner(seed=1, simplify=True).plan(free, start, goal, stop=FIRST)
    assert simp.status == OK and simp.length_px <= raw.length_px + 1e-9
    assert path_collision_free(free, simp.path) and _ends_exactly(simp.path, start, goal)
    assert "simplify" in simp.timings and "simplify" not in raw.timings


def test_bad_configuration_raises():
    with pytest.raises(ConfigError):
        OMPLPlanner("prm")
    with pytest.raises(ConfigError):
        protocol("fastest")
    with pytest.raises(ConfigError):
        time_limit(0)
    with pytest.raises(ConfigError):
        protocol("target", reference_length=10.0, delta="x")
    with pytest.raises(ConfigError):
        OMPLPlanner(goal_tolerance_px=0)
    with pytest.raises(ConfigError):
        OMPLPlanner(seed=1.5)
    free = np.ones((16, 16), bool)
    assert OMPLPlanner(masked=True).plan(free, (1.0, 1.0), (10.0, 10.0)).status == INVALID  # no mask
    with pytest.raises(ConfigError):
        OMPLPlanner(masked=True).plan(free, (1.0, 1.0), (10.0, 10.0), region=np.ones((8, 8), bool))
    with pytest.raises(ConfigError):
        protocol("target", reference_length=-1.0)
    with pytest.raises(ConfigError):
        protocol("target")  # needs a reference
