"""The planner contract, checked the same way for every registered planner.

Every planner gets the same problems, stop conditions and bad inputs; the result must have the
contract's shape (status from one enum, an (N, 2) path from exactly start to exactly goal on
success, an empty path and a reason on failure, a total time), obey the status rules (NO_PATH
only when start and goal are disconnected, TIMEOUT only when a stop condition fired) and pass
the independent validator.
"""
from __future__ import annotations

import json
import math
import time

import numpy as np
import pytest
import torch

from cprpn.errors import ConfigError, InvalidPointError
from cprpn.maps.forest import random_forest
from cprpn.models.checkpoint import save_checkpoint
from cprpn.models.cprpn import build_model
from cprpn.planning.api import plan
from cprpn.planning.base import REASON_KEY, PlanResult, Status
from cprpn.planning.problem import Problem
from cprpn.planning.registry import capabilities, get_planner, planner_names
from cprpn.planning.stop import first_solution, iterations, time_limit
from cprpn.planning.validate import validate_path
from cprpn.search.connectivity import free_components, reachable

QUICK = first_solution() | time_limit(3.0)  # for the sampling planners; exact ones finish first
# incomplete by design (MPNet without its classical fallback, RRT* restricted to a tiny untrained
# CP-RPN's region): they may give up on a connected problem, with NOT_FOUND (never NO_PATH, which
# is a proof of disconnection); every other rule of the contract still holds for them
INCOMPLETE = {"mpnet-neural", "cprpn-rrtstar", "cprpn-rs-rrtstar"}
POINT = [n for n in planner_names() if not capabilities(n).kinematic]   # plan for a point robot
KINEMATIC = [n for n in planner_names() if capabilities(n).kinematic]   # car / dubins robots, poses


class _Planners(dict):
    """name -> planner; a baseline whose module is not there skips its tests."""

    def __missing__(self, name):
        pytest.skip(f"planner {name!r}: its module is not available")


@pytest.fixture(scope="module")
def planners(tiny_ckpt, tiny_baseline_kwargs):
    """Every registered planner, built once (the learned one on a tiny random checkpoint, the
    learned baselines on tiny models)."""
    out = _Planners()
    for name in planner_names():
        kw = {"weights": tiny_ckpt, "backend": "inference_mode"} if name.startswith("cprpn") \
            else tiny_baseline_kwargs(name)
        if kw is not None:
            out[name] = get_planner(name, **kw)
    return out


def _forest_query():
    """A 96 px sparse forest, start and goal in opposite corners of its largest component."""
    free = random_forest(5, "sparse", size_px=96).inflate(0.1).free
    labels, _ = free_components(free)
    cells = np.argwhere(labels == np.argmax(np.bincount(labels.ravel())[1:]) + 1)  # (row, col)
    start = tuple(float(v) for v in cells[np.argmin(cells.sum(1))][::-1])
    goal = tuple(float(v) for v in cells[np.argmax(cells.sum(1))][::-1])
    assert reachable(free, start, goal)
    return free, start, goal


def _wall_query():
    free = np.ones((48, 48), bool)
    free[:, 23:25] = False
    return free, (5.0, 5.0), (40.0, 40.0)


def _region_for(planner, free):
    """The whole map as the region of planners that take one (masked planners' mask), None for
    the others (they refuse a region they would not use)."""
    return np.ones_like(free) if planner.region_role is not None else None


def _check_shape(res: PlanResult, name: str, start, goal, goal_tol_px: float = 0.0) -> None:
    """``goal_tol_px``: a kinematic planner reaches the goal pose within its tolerance (1 px)."""
    assert isinstance(res, PlanResult) and isinstance(res.status, Status)
    assert res.planner == name
    assert res.timings["total"] >= 0
    path = np.asarray(res.path)
    assert path.ndim == 2 and path.shape[1] == 2 and path.dtype == float
    if res.status == Status.OK:
        assert res.success and len(path) >= 2
        assert tuple(path[0]) == tuple(start)
        assert math.dist(path[-1], goal) <= goal_tol_px if goal_tol_px else tuple(path[-1]) == tuple(goal)
        assert np.isfinite(res.length_px)
    else:
        assert not res.success and len(path) == 0 and res.length_px == float("inf")
        assert isinstance(res.info.get(REASON_KEY), str) and res.info[REASON_KEY]
    json.dumps(res.to_dict())  # JSON-ready


@pytest.mark.parametrize("name", POINT)
def test_connected_problem_gives_a_valid_path(planners, name):
    free, start, goal = _forest_query()
    res = planners[name].plan(free, start, goal, region=_region_for(planners[name], free), stop=QUICK)
    _check_shape(res, name, start, goal)
    if name in INCOMPLETE and res.status != Status.OK:
        assert res.status == Status.NOT_FOUND, res.info
        return
    assert res.status == Status.OK, res.info
    assert validate_path(free, res.path, start, goal).ok


@pytest.mark.parametrize("name", POINT)
def test_disconnected_problem_is_no_path(planners, name):
    free, start, goal = _wall_query()
    res = planners[name].plan(free, start, goal, region=_region_for(planners[name], free), stop=QUICK)
    _check_shape(res, name, start, goal)
    assert res.status == Status.NO_PATH


@pytest.mark.parametrize("name", POINT)
def test_start_equal_to_goal(planners, name):
    free, start, _ = _forest_query()
    res = planners[name].plan(free, start, start, region=_region_for(planners[name], free), stop=QUICK)
    _check_shape(res, name, start, start)
    assert res.status == Status.OK and res.length_px == 0.0


@pytest.mark.parametrize("name", POINT)
def test_bad_inputs(planners, name):
    free, start, goal = _forest_query()
    blocked = tuple(float(v) for v in np.argwhere(~free)[0][::-1])
    for s, g, which in ((blocked, goal, "start"), (start, (500.0, 3.0), "goal"),
                        ((float("nan"), 1.0), goal, "start")):
        res = planners[name].plan(free, s, g, stop=QUICK)
        assert res.status == Status.INVALID and which in res.info[REASON_KEY]
        _check_shape(res, name, s, g)
        with pytest.raises(InvalidPointError, match=which):
            plan(free, s, g, planner=planners[name])
    with pytest.raises(ConfigError, match="region"):
        planners[name].plan(free, start, goal, region=np.ones((3, 3), bool))
    # a region of a role the planner does not read is refused, never silently ignored
    other = "corridor" if planners[name].region_role != "corridor" else "restriction"
    res = planners[name].solve(Problem(free, start, goal).with_region(np.ones_like(free), other), QUICK)
    assert res.status == Status.INVALID and other in res.info[REASON_KEY]


@pytest.mark.parametrize("name", POINT)
def test_stop_conditions_are_honoured(planners, name):
    """An iteration cap of one: a planner either finishes within it or reports TIMEOUT."""
    n = 321  # a 1-px serpentine of ~26,000 free px: more than one chunk of exact search
    free = np.zeros((n, n), bool)
    free[1::4, 1:n - 1] = True
    for i, r in enumerate(range(1, n - 4, 4)):
        free[r:r + 5, n - 2 if i % 2 == 0 else 1] = True
    start, goal = (1.0, 1.0), (float(n - 2), float(n - 4))
    problem = planners[name].given(Problem(free, start, goal), _region_for(planners[name], free))
    res = planners[name].solve(problem, iterations(1))
    _check_shape(res, name, start, goal)
    assert res.status in (Status.OK, Status.TIMEOUT) + ((Status.NOT_FOUND,) if name in INCOMPLETE else ())
    if res.status == Status.OK:
        assert validate_path(free, res.path, start, goal).ok
    if name in ("astar", "anyangle") or name.startswith(("rrtstar", "informed")):
        assert res.status == Status.TIMEOUT  # neither a full search nor RRT* fits in one step
    res = planners[name].solve(problem, time_limit(0.05) | iterations(10**9))
    _check_shape(res, name, start, goal)
    assert res.status in (Status.OK, Status.TIMEOUT) + ((Status.NOT_FOUND,) if name in INCOMPLETE else ())
    assert res.timings["total"] < 0.05 + 1.0  # returns promptly after the budget


def _serpentine(n: int) -> tuple[np.ndarray, tuple, tuple]:
    """A 1-px serpentine corridor filling an n x n map: every search must walk all of it."""
    free = np.zeros((n, n), bool)
    free[1::4, 1:n - 1] = True
    for i, r in enumerate(range(1, n - 4, 4)):
        free[r:r + 5, n - 2 if i % 2 == 0 else 1] = True
    return free, (1.0, 1.0), (float(n - 2), float(n - 4))


@pytest.mark.parametrize("name", POINT)
def test_the_deadline_is_kept(planners, name):
    """``time_limit`` is a deadline for the whole call: the clock starts in ``solve`` and every
    stage and inner planner shares it (here a 1 Mpx serpentine whose full search takes far longer
    than the limit). Within the limit plus a margin for a busy CI machine (the deadline bench,
    benchmarks/bench_deadline.py, measures the real overrun); TIMEOUT carries no path."""
    free, start, goal = _serpentine(1001)
    problem = planners[name].given(Problem(free, start, goal), _region_for(planners[name], free))
    for limit in (0.005, 0.05):
        t0 = time.perf_counter()
        res = planners[name].solve(problem, time_limit(limit))
        wall = time.perf_counter() - t0
        _check_shape(res, name, start, goal)
        assert res.status in (Status.OK, Status.TIMEOUT, Status.NOT_FOUND), res.info
        assert wall < limit + 0.25, f"{name}: {wall:.3f} s for a {limit} s limit ({res.status})"


def test_status_is_a_string_with_one_definition():
    assert Status.OK == "ok" and str(Status.TIMEOUT) == "timeout"
    assert json.dumps({"s": Status.NO_PATH}) == '{"s": "no_path"}'
    assert {s.value for s in Status} == {"ok", "no_path", "not_found", "timeout", "invalid_input"}


# --------------------------------------------------------------------------- kinematic planners
def _car():
    from cprpn.kinematics.robot import Footprint, Robot

    return Robot("car", 0.3, Footprint.rectangle(0.3, 0.2))  # 6 px turning radius, 6 x 4 px body


def _kinematic_query():
    """A 100 px map with a block between start and goal (headings 0): every planner must turn."""
    free = np.ones((100, 100), bool)
    free[30:70, 45:55] = False
    return Problem(free, (15.0, 50.0, 0.0), (85.0, 50.0, 0.0), resolution=0.05, robot=_car())


def _kinematic_region(planner, problem):
    return np.ones_like(problem.free) if planner.region_role is not None else None


@pytest.mark.parametrize("name", KINEMATIC)
def test_kinematic_connected_problem_gives_a_valid_path(planners, name):
    from cprpn.kinematics.validate import validate_kinematic_path

    pr = _kinematic_query()
    pr = planners[name].given(pr, _kinematic_region(planners[name], pr))
    res = planners[name].solve(pr, first_solution() | time_limit(5.0))
    _check_shape(res, name, pr.start, pr.goal, goal_tol_px=1.0)
    if name in INCOMPLETE and res.status != Status.OK:
        assert res.status in (Status.NOT_FOUND, Status.TIMEOUT), res.info
        return
    assert res.status == Status.OK, res.info
    assert res.poses is not None and np.array_equal(res.path, res.poses[:, :2])
    rep = validate_kinematic_path(pr.free, 0.05, pr.robot, res.poses, pr.start_pose, pr.goal_pose)
    assert rep.ok, rep.reason
    json.dumps(res.to_dict())


@pytest.mark.parametrize("name", KINEMATIC)
def test_kinematic_bad_inputs(planners, name):
    pr = _kinematic_query()
    p = planners[name]
    region = _kinematic_region(p, pr)
    for problem, which in (
            (Problem(pr.free, (44.0, 50.0, 0.0), pr.goal_pose, resolution=0.05, robot=_car()), "start"),
            (Problem(pr.free, pr.start, pr.goal, resolution=0.05, robot=_car()), "heading"),
            (Problem(pr.free, pr.start, pr.goal), "car or dubins")):  # a point robot: not theirs
        res = p.solve(p.given(problem, region), QUICK)
        assert res.status == Status.INVALID and which in res.info[REASON_KEY], res.info
        _check_shape(res, name, problem.start, problem.goal)
    other = "corridor" if p.region_role != "corridor" else "restriction"
    res = p.solve(pr.with_region(np.ones_like(pr.free), other), QUICK)
    assert res.status == Status.INVALID and other in res.info[REASON_KEY]


@pytest.mark.parametrize("name", KINEMATIC)
def test_kinematic_deadline_is_kept(planners, name):
    """A 400 px map whose goal pose faces a wall: no quick answer, the limit holds."""
    free = np.ones((400, 400), bool)
    free[50:350, 200:204] = False
    pr = Problem(free, (20.0, 200.0, math.pi), (380.0, 200.0, 0.0), resolution=0.05, robot=_car())
    pr = planners[name].given(pr, _kinematic_region(planners[name], pr))
    for limit in (0.005, 0.05):
        t0 = time.perf_counter()
        res = planners[name].solve(pr, time_limit(limit))
        wall = time.perf_counter() - t0
        _check_shape(res, name, pr.start, pr.goal)
        assert res.status in (Status.OK, Status.TIMEOUT, Status.NOT_FOUND), res.info
        assert wall < limit + 0.25, f"{name}: {wall:.3f} s for a {limit} s limit ({res.status})"
