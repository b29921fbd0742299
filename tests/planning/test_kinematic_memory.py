"""The kinematic search's memory follows the search, not map x headings: its node table, slots
and validity memo grow with what it touches; what stays crop-sized is estimated before it is
allocated, and a map that would not fit is refused at once with one line (ResourceLimitError;
``cprpn plan`` exits 1) instead of allocating for a minute and dying in numpy."""
from __future__ import annotations

import time

import numpy as np
import pytest

from cprpn.errors import ResourceLimitError
from cprpn.kinematics.robot import robot_from_options
from cprpn.planning import hybrid
from cprpn.planning.base import Status
from cprpn.planning.problem import Problem
from cprpn.planning.stop import time_limit

RES = 0.05
CAR = robot_from_options("car", 0.5, (0.5, 0.3))


def _arrays(obj) -> list[np.ndarray]:
    """The search's arrays, its collision context's and its lazy 2-D heuristic's, each once."""
    out = [v for v in vars(obj).values() if isinstance(v, np.ndarray)]
    out += [a for a in obj.col if isinstance(a, np.ndarray)]
    out += [a for a in (*vars(obj.heuristic).values(), *obj.heuristic.lz) if isinstance(a, np.ndarray)]
    return list({id(a): a for a in out}.values())


def test_the_search_holds_memory_for_what_it_touches_not_for_every_heading(monkeypatch):
    side = 2000
    free = np.ones((side, side), bool)
    free[900:1100, 1000:1010] = False
    pr = Problem(free, (950, 1000, 0.0), (1060, 1000, 0.0), resolution=RES, robot=CAR)
    seen = []
    run = hybrid.HybridSearch.run
    monkeypatch.setattr(hybrid.HybridSearch, "run", lambda self: seen.append(self) or run(self))
    res = hybrid.HybridAStarPlanner().solve(pr, time_limit(20.0))
    assert res.status == Status.OK, res.info
    search = seen[-1]  # (the first solve also warms the planner up on a tiny map)
    crop_sized = sum(a.nbytes for a in _arrays(search) if a.size >= free.size)
    rest = sum(a.nbytes for a in _arrays(search) if a.size < free.size)
    # before: a (pixel, bin) node index and memo of 72 x 5 bytes per pixel (1.4 GB here)
    assert crop_sized <= 16 * free.size, crop_sized  # run lengths, corridor, map, heuristic
    assert rest <= 64 * 2 ** 20, rest  # node slots, heap, node table, memo tiles, heuristic's heap
    # the estimate the refusal below rests on bounds what the search holds for its crop
    heap = search.heuristic.hk.nbytes + search.heuristic.hv.nbytes
    assert crop_sized + heap <= hybrid.search_memory_bytes(side, side)


def test_a_map_too_large_for_the_memory_available_is_refused_at_once(monkeypatch):
    monkeypatch.setattr(hybrid, "available_memory_bytes", lambda: 2.0 * 2 ** 30)
    free = np.ones((12000, 12000), bool)
    pr = Problem(free, (100, 100, 0.0), (11900, 11900, 0.0), resolution=RES, robot=CAR)
    t = time.perf_counter()
    with pytest.raises(ResourceLimitError) as e:
        hybrid.HybridAStarPlanner().solve(pr, time_limit(1.0))
    assert time.perf_counter() - t < 1.0
    msg = str(e.value)
    assert "\n" not in msg and "12000 x 12000" in msg and "GiB" in msg
    # a small map is planned as before
    small = Problem(np.ones((60, 60), bool), (10, 30, 0.0), (50, 30, 0.0), resolution=RES, robot=CAR)
    assert hybrid.HybridAStarPlanner().solve(small, time_limit(5.0)).status == Status.OK


def test_cprpn_plan_says_so_in_one_line_and_exits_1(tmp_path, monkeypatch, capsys):
    from cprpn.cli import main

    monkeypatch.setattr(hybrid, "available_memory_bytes", lambda: 1e6)
    path = tmp_path / "m.npy"
    np.save(path, np.zeros((300, 300), bool))
    code = main(["plan", "--map", str(path), "--robot", "car", "--footprint", "0.5,0.3", "--start", "20,20,0",
                 "--goal", "280,280,0", "--planner", "hybrid-astar", "--time-limit", "1"])
    err = capsys.readouterr().err
    assert code == 1 and "Traceback" not in err and "memory available" in err
    assert len(err.strip().splitlines()) == 1, err
