"""Hybrid-A* for car-like and forward-only robots (issue 20, first part): every path passes the
independent kinematic validator, the deadline holds, and point-robot planners refuse the query."""
from __future__ import annotations

import math
import time

import numpy as np
import pytest

from cprpn.errors import ConfigError
from cprpn.kinematics.collision import pose_collides
from cprpn.kinematics.robot import Footprint, Robot
from cprpn.kinematics.validate import validate_kinematic_path
from cprpn.maps.forest import random_forest
from cprpn.planning.base import Status
from cprpn.planning.exact import AStarPlanner
from cprpn.planning.hybrid import HybridAStarPlanner
from cprpn.planning.problem import Problem
from cprpn.planning.stop import time_limit

CAR = Robot("car", 0.5, Footprint.rectangle(0.5, 0.3))
DUBINS = Robot("dubins", 0.5, Footprint.rectangle(0.5, 0.3))
RES = 0.05


def _queries(robot, n=4, seed=0, size=240):
    grid = random_forest(2, "sparse", size_px=size, keep_scale=True)
    free, rng, out = grid.free, np.random.default_rng(seed), []
    cells = np.argwhere(free)
    while len(out) < n:
        a, b = cells[rng.integers(len(cells), size=2)]
        s, g = (a[1], a[0], rng.uniform(-math.pi, math.pi)), (b[1], b[0], rng.uniform(-math.pi, math.pi))
        if np.hypot(*(a - b)) < 0.5 * size or any(pose_collides(free, robot.footprint, RES, *p) for p in (s, g)):
            continue
        out.append(Problem(grid, s, g, robot=robot))
    return out


@pytest.mark.parametrize("robot", [CAR, DUBINS], ids=["car", "dubins"])
def test_paths_pass_the_independent_validator(robot):
    planner = HybridAStarPlanner(heuristic_weight=1.5)
    solved = 0
    for pr in _queries(robot):
        res = planner.solve(pr, time_limit(20.0))
        assert res.status in (Status.OK, Status.NOT_FOUND, Status.TIMEOUT), res.info
        if res.status != Status.OK:
            continue
        solved += 1
        rep = validate_kinematic_path(pr.free, RES, robot, res.poses, pr.start_pose, pr.goal_pose)
        assert rep.ok, rep.reason
        assert np.array_equal(res.path, res.poses[:, :2]) and res.info["cusps"] == rep.cusps
        if robot.model == "dubins":
            assert (res.poses[:, 3] > 0).all()  # forward only
    assert solved >= 2


def test_a_deadline_is_kept_and_a_timeout_carries_no_path():
    pr = _queries(CAR, n=1, size=240)[0]
    t0 = time.perf_counter()
    res = HybridAStarPlanner().solve(pr, time_limit(0.05))
    assert time.perf_counter() - t0 < 0.05 + 0.25
    assert res.status in (Status.OK, Status.TIMEOUT) and (res.success or len(res.path) == 0)


def test_point_robot_planners_refuse_a_car_and_hybrid_needs_headings():
    pr = _queries(CAR, n=1)[0]
    res = AStarPlanner().solve(pr)
    assert res.status == Status.INVALID and "kinematic planner" in res.info["reason"]
    flat = Problem(pr.free, pr.start, pr.goal, robot=CAR)  # no headings
    res = HybridAStarPlanner().solve(flat)
    assert res.status == Status.INVALID and "heading" in res.info["reason"]
    assert HybridAStarPlanner().solve(Problem(pr.free, pr.start_pose, pr.goal_pose)).status == Status.INVALID


def test_a_tight_start_the_conservative_maps_reject_is_still_planned_from():
    """A start pose 0.4 px from a wall (exactly free, not certifiable per heading bin): the
    exact check near the ends lets the search leave it, and the validator accepts the path."""
    from cprpn.kinematics.collision import lookup_valid, pose_valid_maps

    free = np.ones((80, 160), bool)
    free[:, 60:62] = False
    free[20:60, 60:62] = True  # a wide door in the wall
    robot = Robot("car", 0.3, Footprint.rectangle(0.3, 0.2))  # 6 x 4 px body, 6 px radius
    # rectangle centred on the pose, 3 px ahead: the wall's face (col 59.5) 0.4 px before its front
    start = (56.1, 10.0, 0.0)
    assert not pose_collides(free, robot.footprint, RES, *start)
    assert not lookup_valid(pose_valid_maps(free, robot.footprint, RES, 72), *start)
    pr = Problem(free, start, (120.0, 40.0, 0.0), resolution=RES, robot=robot)
    res = HybridAStarPlanner().solve(pr, time_limit(10.0))
    assert res.status == Status.OK, res.info
    rep = validate_kinematic_path(free, RES, robot, res.poses, start, pr.goal_pose)
    assert rep.ok, rep.reason


def _corridor_problem():
    grid = random_forest(3, "sparse", size_px=200, keep_scale=True)
    robot = Robot("car", 0.3, Footprint.rectangle(0.3, 0.2))
    pr = None
    for s, g in (((20.0, 20.0, 0.0), (180.0, 180.0, 0.0)), ((20.0, 180.0, 0.0), (180.0, 20.0, 0.0))):
        if not any(pose_collides(grid.free, robot.footprint, RES, *p) for p in (s, g)):
            pr = Problem(grid, s, g, robot=robot)
            break
    assert pr is not None
    return pr


def test_a_corridor_restricts_the_search_and_the_ladder_keeps_it_complete():
    pr = _corridor_problem()
    full = HybridAStarPlanner().solve(pr, time_limit(20.0))
    assert full.status == Status.OK, full.info
    # a corridor along the full-map path: rung 0, inside the grown corridor, fewer expansions
    corridor = np.zeros(pr.free.shape, bool)
    for x, y in full.path:
        corridor[int(round(y)), int(round(x))] = True
    res = HybridAStarPlanner().solve(pr.with_region(corridor, "corridor"), time_limit(20.0))
    assert res.status == Status.OK and res.rung == 0, res.info
    assert res.region_px < pr.free.size / 2 and res.info["expanded"] <= full.info["expanded"]
    assert validate_kinematic_path(pr.free, RES, pr.robot, res.poses, pr.start_pose, pr.goal_pose).ok
    # a corridor that misses the way (a blob around the start only): the ladder still finds it
    blob = np.zeros(pr.free.shape, bool)
    blob[15:26, 15:26] = True
    res = HybridAStarPlanner().solve(pr.with_region(blob, "corridor"), time_limit(20.0))
    assert res.status == Status.OK and res.rung >= 1, res.info
    assert validate_kinematic_path(pr.free, RES, pr.robot, res.poses, pr.start_pose, pr.goal_pose).ok


def test_cprpn_hybrid_plans_inside_the_network_corridor(tiny_ckpt):
    from cprpn.planning.registry import get_planner

    pr = _corridor_problem()
    planner = get_planner("cprpn-hybrid", weights=tiny_ckpt, backend="inference_mode")
    seen = []  # the composition tells the planner how coarsely the network will look
    view_of = planner.planner.proposal_view
    planner.planner.proposal_view = lambda problem, factor=None, **kw: seen.append(factor) or view_of(problem, factor,
                                                                                                        **kw)
    res = planner.solve(pr, time_limit(20.0))
    assert res.status == Status.OK, res.info
    assert seen and seen[0] == planner.predictor.view_factor(pr)
    assert res.planner == "cprpn-hybrid" and res.proposal is not None and res.rung is not None
    assert "inference" in res.timings and "fast_path" not in res.info
    assert validate_kinematic_path(pr.free, RES, pr.robot, res.poses, pr.start_pose, pr.goal_pose).ok
    # a point-robot query is refused before the network looks at it
    res = planner.solve(Problem(pr.free, pr.start, pr.goal))
    assert res.status == Status.INVALID and "car or dubins" in res.info["reason"]


def test_the_cspace_view_is_where_the_footprint_fits_at_some_heading():
    from cprpn.kinematics.collision import cspace_projection, pose_valid_maps
    from cprpn.planning.hybrid import HEURISTIC_BINS, cspace_view

    pr = _corridor_problem()
    fp = pr.robot.footprint
    proj = cspace_projection(pr.free, fp, RES, HEURISTIC_BINS)
    assert np.array_equal(proj, pose_valid_maps(pr.free, fp, RES, HEURISTIC_BINS).any(0))
    assert proj.sum() < pr.free.sum()  # a long footprint fits in fewer places than a point
    inside = np.zeros(pr.free.shape, bool)
    inside[::3, 5:] = True  # only there (a corridor's search needs no more)
    assert np.array_equal(cspace_projection(pr.free, fp, RES, HEURISTIC_BINS, inside=inside), proj & inside)
    view = cspace_view(pr)
    assert view.robot is None and view.start == pr.start and view.goal == pr.goal
    assert np.array_equal(view.free & ~proj, view.free & ~proj & pr.free)  # only free pixels added
    assert view.free[int(pr.start[1]), int(pr.start[0])] and view.free[int(pr.goal[1]), int(pr.goal[0])]


def test_the_cspace_view_is_drawn_on_blocks_of_half_the_proposers_view_pixel():
    from cprpn.planning.hybrid import cspace_view, near_ends_px, view_block

    pr = _corridor_problem()
    assert view_block(pr, 4.0) == 2 and view_block(pr, 8.0) == 4 and view_block(pr, 1.5) == 1
    assert view_block(pr) == 1  # a proposer that does not say: the side rule (200 px < 480)
    fine, view = cspace_view(pr).free, cspace_view(pr, 2).free
    assert np.array_equal(HybridAStarPlanner().proposal_view(pr, 4.0).free, view)
    assert view.shape == pr.free.shape and not np.array_equal(view, fine)
    assert not (view & ~pr.free).any()  # never a pixel the map blocks
    # uniform 2 x 2 blocks, but in the disks about the start and the goal (checked exactly)
    h, w = view.shape
    rebuilt = np.repeat(np.repeat(view[::2, ::2], 2, 0), 2, 1)[:h, :w]
    yy, xx = np.mgrid[:h, :w]
    r = near_ends_px(pr.robot, RES) + 2
    near = np.logical_or.reduce([(xx - x) ** 2 + (yy - y) ** 2 <= r * r for x, y in (pr.start, pr.goal)])
    assert (view == rebuilt)[~near].all()
    with pytest.raises(ConfigError, match="block"):
        cspace_view(pr, 0)


def test_under_a_deadline_a_corridor_rung_leaves_time_for_the_full_map(monkeypatch):
    import cprpn.planning.hybrid as hybrid

    free = np.ones((160, 160), bool)
    free[10:150, 75:85] = False  # a wall to drive round: ~1,300 expansions, more than one chunk
    pr = Problem(free, (20.0, 80.0, 0.0), (140.0, 80.0, 0.0), resolution=RES,
                 robot=Robot("car", 0.3, Footprint.rectangle(0.3, 0.2)))
    monkeypatch.setattr(hybrid, "RUNG_TIME_SHARE", 0.0)  # each corridor rung: one chunk, then the next
    res = HybridAStarPlanner().solve(pr.with_region(np.ones(free.shape, bool), "corridor"), time_limit(20.0))
    assert res.status == Status.OK and res.rung == 2, res.info
    assert validate_kinematic_path(pr.free, RES, pr.robot, res.poses, pr.start_pose, pr.goal_pose).ok
    assert {"search_rung0", "search_rung1", "search_rung2"} <= set(res.timings)
    # without a deadline a rung has all the time it needs
    res = HybridAStarPlanner().solve(pr.with_region(np.ones(free.shape, bool), "corridor"))
    assert res.status == Status.OK and res.rung == 0, res.info
