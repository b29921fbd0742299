"""Hybrid-A* for car-like and forward-only robots (issue 20, first part): every path passes the
independent kinematic validator, the deadline holds, and point-robot planners refuse the query."""
from __future__ import annotations

import math
import time

import numpy as np
import pytest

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
