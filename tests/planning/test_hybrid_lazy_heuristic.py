"""Hybrid-A*'s lazy 2-D obstacle heuristic (issue 29): the resumable 2-D A* from the goal returns
exactly the eager field's value (``distance_field`` over the C-space projection) at every cell it
is asked about, in any order and whatever its heap's size, so the planner's paths do not change;
it settles a small share of the crop on a far pair; and it stops at the deadline's flag within a
few milliseconds and resumes exactly afterwards."""
from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from cprpn.kinematics.collision import pose_collides
from cprpn.kinematics.robot import Footprint, Robot
from cprpn.maps.forest import random_forest
from cprpn.planning import hybrid
from cprpn.planning.base import Status
from cprpn.planning.problem import Problem
from cprpn.planning.stop import time_limit
from cprpn.search import lazy_heuristic
from cprpn.search.cancel import NO_FLAG, Interrupted

RES = 0.05
CAR = Robot("car", 0.5, Footprint.rectangle(0.5, 0.3))
SMALL_CAR = Robot("car", 0.3, Footprint.rectangle(0.3, 0.2, 0.05))
DISK = Robot("dubins", 0.3, Footprint.disk(0.12))


def _random_map(seed: int, shape=(90, 110), density=0.004) -> np.ndarray:
    rng = np.random.default_rng(seed)
    free = np.ones(shape, bool)
    for r, c in np.argwhere(rng.random(shape) < density):
        free[r:r + rng.integers(2, 9), c:c + rng.integers(2, 9)] = False
    return free


def _free_pose(free, robot, rng, within=None):
    cells = np.argwhere(free if within is None else free & within)
    while True:
        r, c = cells[rng.integers(len(cells))]
        pose = (c + rng.uniform(-0.5, 0.5), r + rng.uniform(-0.5, 0.5), rng.uniform(-np.pi, np.pi))
        if not pose_collides(free, robot.footprint, RES, *pose):
            return pose


def _corridor(shape, seed):
    """A region away from the map's top and left edges (the search's crop then starts inside the
    map) with scattered holes (pixels of the crop outside the region)."""
    rng = np.random.default_rng(seed)
    inside = np.zeros(shape, bool)
    inside[30:-3, 25:-3] = rng.random((shape[0] - 33, shape[1] - 28)) > 0.03
    return inside


CASES = [("random", 0, CAR, False), ("random", 1, SMALL_CAR, True), ("random", 2, DISK, False),
         ("forest", 3, CAR, False), ("forest", 4, SMALL_CAR, True), ("forest", 5, DISK, True)]


@pytest.mark.parametrize("kind, seed, robot, corridor", CASES, ids=[f"{c[0]}-{c[1]}" for c in CASES])
def test_every_queried_cell_has_the_eager_fields_value(kind, seed, robot, corridor, monkeypatch):
    free = _random_map(seed) if kind == "random" else random_forest(seed, "sparse", size_px=120).free.copy()
    if seed % 2:
        monkeypatch.setattr(lazy_heuristic, "START_HEAP", 8)  # the heap grows many times on the way
    rng = np.random.default_rng(seed)
    allowed = _corridor(free.shape, seed) if corridor else None
    for _ in range(20):  # a pair whose goal's component is worth the name
        s, g = (_free_pose(free, robot, rng, allowed) for _ in range(2))
        setup = hybrid._Setup(Problem(free, s, g, resolution=RES, robot=robot), robot, RES, 72)
        col, lazy, box = setup.context(allowed)
        field = setup._field(col[8], col[3], col[7], box, NO_FLAG).reshape(col[7].shape)
        if np.isfinite(field).sum() > 1000:
            break
    assert np.isfinite(field).sum() > 1000
    assert (box != (0, 0)) == corridor  # a crop inside the map, in the corridor's cases
    h, w = field.shape
    rng = np.random.default_rng(seed)
    # first cells about the start (as the search asks), then the whole crop in a random order
    sr, sc = int(round(setup.start[1])) - box[0], int(round(setup.start[0])) - box[1]
    near = [(r, c) for r in range(max(sr - 6, 0), min(sr + 7, h)) for c in range(max(sc - 6, 0), min(sc + 7, w))]
    order = near + [divmod(int(i), w) for i in rng.permutation(h * w)]
    got = np.array([lazy.query(r, c) for r, c in order])
    want = np.array([field[r, c] for r, c in order])
    assert np.array_equal(got, want)  # bit for bit, inf where the field is inf
    assert lazy.settled == np.isfinite(field).sum()


def test_a_goal_whose_pixel_is_blocked_is_refused_as_the_field_refuses_it():
    from cprpn.errors import InvalidPointError

    from cprpn.kinematics.collision import free_run_lengths, kernel_run_table

    free = np.ones((40, 40), bool)
    free[20, 20] = False
    table = kernel_run_table(CAR.footprint, RES, hybrid.HEURISTIC_BINS)
    with pytest.raises(InvalidPointError, match="source"):
        lazy_heuristic.LazyObstacleHeuristic(free_run_lengths(free), *table, np.ones((40, 40), bool), (5, 5),
                                             (20.0, 20.0), 3.0)


def _problems():
    """Random pairs on a 160² forest (at least 80 px apart, any headings) for three robots, and a
    wall to drive round: most need thousands of expansions (checked below)."""
    grid = random_forest(2, "sparse", size_px=160, keep_scale=True)
    cells, out = np.argwhere(grid.free), []
    for robot in (CAR, DISK, SMALL_CAR):
        rng, n = np.random.default_rng(0), len(out) + 3
        while len(out) < n:
            a, b = cells[rng.integers(len(cells), size=2)]
            s, g = (a[1], a[0], rng.uniform(-np.pi, np.pi)), (b[1], b[0], rng.uniform(-np.pi, np.pi))
            clear = not any(pose_collides(grid.free, robot.footprint, RES, *p) for p in (s, g))
            if clear and np.hypot(*(a - b)) >= 80:
                out.append(Problem(grid, s, g, robot=robot))
    free = np.ones((160, 160), bool)
    free[10:150, 75:85] = False  # a wall to drive round
    out.append(Problem(free, (20.0, 80.0, 0.0), (140.0, 80.0, 0.0), resolution=RES, robot=SMALL_CAR))
    return out


def test_the_planner_plans_the_same_paths_as_with_the_eager_field(monkeypatch):
    problems = _problems()
    corridor = np.zeros(problems[-1].free.shape, bool)
    corridor[60:100, 15:145] = True  # through the wall: rung 0 fails, rung 1 bridges round it
    problems.append(problems[-1].with_region(corridor, "corridor"))
    searched = 0
    for pr in problems:
        for weight in (1.0, 1.5):
            out = []
            for eager in (True, False):
                monkeypatch.setattr(hybrid, "_EAGER_HEURISTIC", eager)
                out.append(hybrid.HybridAStarPlanner(heuristic_weight=weight).solve(pr, time_limit(30.0)))
            old, new = out
            assert new.status == old.status and new.rung == old.rung, (old.info, new.info)
            assert new.info["expanded"] == old.info["expanded"]
            assert (new.poses is None) == (old.poses is None)
            if old.poses is not None:
                assert np.array_equal(new.poses, old.poses)
            searched += old.info["expanded"] > 0
    assert searched >= 12  # most of them needed the search, not just one analytic curve


def _capture(monkeypatch) -> list:
    seen = []
    run = hybrid.HybridSearch.run
    monkeypatch.setattr(hybrid.HybridSearch, "run", lambda self: seen.append(self) or run(self))
    return seen


def test_a_far_pair_settles_a_small_share_of_the_crop(monkeypatch):
    grid = random_forest(1, "sparse", size_px=480, keep_scale=True)
    rng = np.random.default_rng(1)
    seen = _capture(monkeypatch)
    shares = []
    while len(shares) < 3:
        s, g = _free_pose(grid.free, CAR, rng), _free_pose(grid.free, CAR, rng)
        if np.hypot(s[0] - g[0], s[1] - g[1]) < 300:
            continue
        res = hybrid.HybridAStarPlanner().solve(Problem(grid, s, g, robot=CAR), time_limit(30.0))
        assert res.status == Status.OK, res.info
        if res.info["expanded"] > 0:  # (not one analytic curve from the start)
            shares.append(seen[-1].heuristic.settled / grid.free.size)
    # measured 18.7 %, 9.3 % and 21.0 % of the 480² crop (the eager field settles all of it; on
    # 1920² car queries 1.2 to 8.4 %: the share falls as the map grows)
    assert max(shares) < 0.3 and np.median(shares) < 0.25, shares


def _enclosed_start_problem(side=1600):
    """The start boxed in by walls, the goal outside: the 2-D search from the goal must flood
    the whole outside before it knows the start's cells are unreachable (its O(map) case)."""
    free = np.ones((side, side), bool)
    free[40:44, 20:80] = free[96:100, 20:80] = False
    free[40:100, 20:24] = free[40:100, 76:80] = False
    return Problem(free, (50.0, 70.0, 0.0), (side - 50.0, side - 50.0, 0.0), resolution=RES, robot=CAR)


def test_a_query_stops_at_the_cancel_flag_within_milliseconds_and_resumes_exactly():
    pr = _enclosed_start_problem()
    setup = hybrid._Setup(pr, CAR, RES, 72)
    flag = np.zeros(1, np.uint8)
    col, lazy, box = setup.context(None)
    lazy.cancel = flag
    lazy.query(1500, 1500)  # compiled or loaded from numba's cache
    flag[0] = 1
    t = time.perf_counter()
    with pytest.raises(Interrupted):
        lazy.query(70, 50)  # a start cell: the whole outside first
    assert time.perf_counter() - t < 0.01
    flag[0] = 0
    set_at = []
    timer = threading.Timer(0.01, lambda: (flag.__setitem__(0, 1), set_at.append(time.perf_counter())))
    timer.start()
    with pytest.raises(Interrupted):
        lazy.query(70, 50)  # (the 2-D search releases the GIL: the timer's thread runs)
    stopped = time.perf_counter()
    timer.join()
    assert stopped - set_at[0] < 0.01, f"stopped {1e3 * (stopped - set_at[0]):.1f} ms after the flag"
    assert lazy.settled < 0.9 * pr.free.size  # stopped on the way
    flag[0] = 0
    assert lazy.query(70, 50) == np.inf  # resumed to the end: unreachable, as in the field
    field = setup._field(col[8], col[3], col[7], box, NO_FLAG)
    cells = np.random.default_rng(0).integers(0, pr.free.size, 2000)
    assert all(lazy.query(*divmod(int(i), pr.free.shape[1])) == field[i] for i in cells)


def test_the_planner_meets_a_deadline_that_falls_in_the_lazy_search():
    pr = _enclosed_start_problem(2000)
    planner = hybrid.HybridAStarPlanner()
    planner.solve(pr, time_limit(0.05))  # kernels loaded
    for limit in (0.05, 0.15):
        t = time.perf_counter()
        res = planner.solve(pr, time_limit(limit))
        over = time.perf_counter() - t - limit
        assert res.status == Status.TIMEOUT, res.info
        assert over <= max(0.030, 0.3 * limit), f"{limit} s: overran by {over * 1e3:.1f} ms"
