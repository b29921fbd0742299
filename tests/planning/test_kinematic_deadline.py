"""Kinematic planners meet their deadline on large maps: every stage that scales with the map
(run lengths, C-space projection and view, the heuristic's distance field, a corridor's growth)
stops through the deadline's flag, and ``hybrid-astar`` / ``cprpn-hybrid`` return TIMEOUT within
the 2-D contract's allowance even when the map's heuristic alone takes far longer."""
from __future__ import annotations

import time

import numpy as np
import pytest

from cprpn.kinematics.collision import block_projection, cspace_projection, free_run_lengths
from cprpn.kinematics.robot import robot_from_options
from cprpn.planning.base import Status
from cprpn.planning.hybrid import HybridAStarPlanner, cspace_view, grow_region
from cprpn.planning.problem import Problem
from cprpn.planning.stop import DeadlineExceeded, start_clock, time_limit
from cprpn.search.astar import distance_field
from cprpn.search.cancel import Interrupted

RES = 0.05
CAR = robot_from_options("car", 0.5, (0.5, 0.3))


def _forest(side: int, seed: int = 3) -> np.ndarray:
    """Sparse square trees on a free map (cheap to draw at any size)."""
    rng = np.random.default_rng(seed)
    free = np.ones((side, side), bool)
    for r, c in rng.integers(0, side - 8, size=(side * side // 4000, 2)):
        free[r:r + 8, c:c + 8] = False
    free[:40, :40] = free[-40:, -40:] = True
    return free


def _set_flag() -> np.ndarray:
    return np.ones(1, np.uint8)


def test_every_map_sized_stage_stops_at_once_when_its_flag_is_set():
    free = _forest(2000)
    flag = _set_flag()
    runlen = free_run_lengths(free)
    stages = [
        lambda: free_run_lengths(free, flag),
        lambda: cspace_projection(free, CAR.footprint, RES, 16, runlen=runlen, cancel=flag),
        lambda: block_projection(free, CAR.footprint, RES, 16, 2, cancel=flag),
        lambda: distance_field(free, (10, 10), cancel=flag),
    ]
    for i, stage in enumerate(stages):
        with pytest.raises(Interrupted):
            stage()  # compiled (or loaded from numba's cache) on the first call
        t = time.perf_counter()
        with pytest.raises(Interrupted):
            stage()
        assert time.perf_counter() - t < 0.02, i  # a row or a slice, not the map


def test_views_and_corridor_growth_check_the_deadline():
    free = _forest(1200)
    pr = Problem(free, (20, 20, 0.0), (1180, 1180, 0.0), resolution=RES, robot=CAR)
    stop = start_clock(time_limit(1e-6))
    time.sleep(0.002)  # the watchdog has set the flag
    with pytest.raises(Interrupted):
        cspace_view(pr, 2, stop)
    corridor = np.zeros(free.shape, bool)
    corridor[20:1180, 20:1180] = np.eye(1160, dtype=bool)
    with pytest.raises(DeadlineExceeded):
        grow_region(corridor, 20.0, (), stop)
    # without a deadline the banded growth is the plain growth of the whole crop
    from cprpn.maps.grid import inflate_mask
    assert np.array_equal(grow_region(corridor[:700, :700], 20.0), inflate_mask(corridor[:700, :700], 20.0))


@pytest.mark.parametrize("limit", [0.005, 0.02])
def test_hybrid_astar_returns_on_time_on_a_map_whose_heuristic_takes_longer(limit):
    free = _forest(2400)
    pr = Problem(free, (20, 20, 0.0), (2380, 2380, 0.0), resolution=RES, robot=CAR)
    planner = HybridAStarPlanner()
    planner.solve(pr, time_limit(limit))  # numba kernels loaded from the cache
    worst = 0.0
    for _ in range(3):
        t = time.perf_counter()
        res = planner.solve(pr, time_limit(limit))
        worst = max(worst, time.perf_counter() - t - limit)
        assert res.status == Status.TIMEOUT, res.info
    assert worst <= max(0.030, 0.3 * limit), f"overran by {worst * 1e3:.1f} ms"


def test_cprpn_hybrid_returns_on_time(tiny_ckpt):
    from cprpn.planning.registry import get_planner

    free = _forest(2000)
    pr = Problem(free, (20, 20, 0.0), (1980, 1980, 0.0), resolution=RES, robot=CAR)
    planner = get_planner("cprpn-hybrid", weights=tiny_ckpt, backend="inference_mode")
    planner.solve(pr, time_limit(0.05))
    for limit in (0.02, 0.1):
        t = time.perf_counter()
        res = planner.solve(pr, time_limit(limit))
        over = time.perf_counter() - t - limit
        assert res.status == Status.TIMEOUT, res.info
        assert over <= max(0.030, 0.3 * limit), f"{limit} s: overran by {over * 1e3:.1f} ms"
