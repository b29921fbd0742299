"""The cost-aware search on Nav2 costmaps (no ROS needed): its cost, its statuses, the corridor
planners searching inside their corridor, and the costmap files ``cprpn plan --costmap`` reads."""
from __future__ import annotations

import numpy as np
import pytest
from PIL import Image
from scipy.ndimage import distance_transform_edt

from cprpn.errors import ConfigError, MapFormatError
from cprpn.maps.grid import OccupancyGrid
from cprpn.planning.base import NO_PATH, OK, TIMEOUT
from cprpn.planning.problem import Problem
from cprpn.planning.registry import get_planner
from cprpn.planning.stop import time_limit
from cprpn.planning.validate import validate_path
from cprpn.search.astar import astar
from cprpn.search.costmap import (Costmap, check_cost_penalty, cost_astar, cost_aware_plan, cost_length,
                                  path_report, read_costmap)


def room(h: int = 60, w: int = 100) -> Costmap:
    """A walled room with a block in the middle, its costs decaying away from the walls."""
    occ = np.zeros((h, w), dtype=bool)
    occ[[0, -1], :] = occ[:, [0, -1]] = True
    occ[h // 4:3 * h // 4, 2 * w // 5:3 * w // 5] = True
    d = distance_transform_edt(~occ)
    values = np.where(d <= 2, 99, np.where(d < 12, np.rint(98 * np.exp(-0.3 * (d - 2))), 0))
    values[occ] = 100
    return Costmap(values.astype(np.int8), 0.05, (0.0, 0.0))


def test_cost_length_is_what_the_search_minimises():
    cm = room()
    free, cost = ~cm.blocked(), cm.cell_cost()
    found = cost_astar(free, cost, (5, 30), (94, 30), penalty=3.0)
    assert cost_length(cost, found.path, 3.0) == pytest.approx(found.length, rel=1e-6)
    plain = astar(free, (5, 30), (94, 30))
    assert cost_length(cost, plain.path, 0.0) == pytest.approx(plain.length, rel=1e-9)
    assert cost_length(cost, plain.path, 3.0) > found.length  # the shortest path costs more
    rep = path_report(cm, found.path, 3.0)
    assert rep["cost_length_px"] == pytest.approx(found.length, rel=1e-6)
    assert rep["clearance_min_m"] == pytest.approx(rep["clearance_min_px"] * 0.05)
    assert path_report(cm, found.path, 3.0)["clearance_median_px"] > \
        path_report(cm, plain.path, 0.0)["clearance_median_px"]


def test_cost_aware_plan_statuses():
    cm = room()
    grid = cm.blocked_grid()
    planner = get_planner("astar")
    res = cost_aware_plan(planner, Problem(grid, (5, 30), (94, 30)), cm.cell_cost(), 3.0)
    assert res.status == OK and res.timings["total"] > 0 and res.rung is None  # no corridor
    assert validate_path(grid.free, res.path, (5, 30), (94, 30)).ok
    walled = grid.occupied.copy()
    walled[:, 20] = True  # nothing crosses it
    shut = OccupancyGrid(walled, grid.resolution, grid.origin)
    res = cost_aware_plan(planner, Problem(shut, (5, 30), (94, 30)), cm.cell_cost(), 3.0)
    assert res.status == NO_PATH and "not connected" in res.info["reason"]
    big = OccupancyGrid(np.zeros((1500, 1500), dtype=bool), 0.05, (0.0, 0.0))
    res = cost_aware_plan(planner, Problem(big, (1, 1), (1498, 1498)),
                          np.full((1500, 1500), 0.5, np.float32), 3.0, time_limit(1e-4))
    assert res.status == TIMEOUT


def test_a_corridor_planner_searches_inside_its_corridor():
    """Inside the network's corridor, or that corridor grown (rung 0 or 1), not the whole map."""
    cm = room()
    grid = cm.blocked_grid()
    res = cost_aware_plan(get_planner("cprpn"), Problem(grid, (5, 30), (94, 30)), cm.cell_cost(), 3.0)
    assert res.status == OK and res.rung in (0, 1), (res.rung, res.info)
    assert validate_path(grid.free, res.path, (5, 30), (94, 30)).ok
    plain = cost_aware_plan(get_planner("astar"), Problem(grid, (5, 30), (94, 30)), cm.cell_cost(), 3.0)
    # a restriction of the whole-map search: never cheaper than its optimum
    assert cost_length(cm.cell_cost(), res.path, 3.0) >= cost_length(cm.cell_cost(), plain.path, 3.0) - 1e-6


@pytest.mark.parametrize("value, planner, kinematic, words", [
    (-1.0, "astar", False, "must be a number >= 0"),
    (float("nan"), "astar", False, "must be a number >= 0"),
    (True, "astar", False, "must be a number >= 0"),
    (2.0, "anyangle", False, "applies to the planners cprpn, auto, cprpn-rrtstar, astar"),
    (2.0, "cprpn-hybrid", True, "for a car or dubins robot"),
])
def test_bad_penalties_are_refused_naming_the_option(value, planner, kinematic, words):
    with pytest.raises(ConfigError, match=words):
        check_cost_penalty(value, planner, kinematic=kinematic, name="--cost-penalty")
    assert check_cost_penalty(0.0, "anyangle") == 0.0  # 0 plans on the mask: any planner


def test_map_saver_raw_costmaps_are_read_unknown_above_100(tmp_path):
    values = np.array([[0, 50, 99], [100, 255, 1]], np.uint8)
    Image.fromarray(values).save(tmp_path / "cm.pgm")
    (tmp_path / "cm.yaml").write_text("image: cm.pgm\nmode: raw\nresolution: 0.05\n"
                                      "origin: [0, 0, 0]\nnegate: 0\n")
    grid = OccupancyGrid(np.zeros((2, 3), dtype=bool), 0.05, (0.0, 0.0))
    cm = read_costmap(tmp_path / "cm.yaml", grid)
    assert cm.values.tolist() == [[0, 50, 99], [100, -1, 1]]
    assert cm.blocked().tolist() == [[False, False, True], [True, True, False]]
    assert cm.blocked(inscribed=False).tolist() == [[False, False, False], [True, True, False]]
    (tmp_path / "trinary.yaml").write_text("image: cm.pgm\nmode: trinary\nresolution: 0.05\n")
    with pytest.raises(MapFormatError, match="mode: raw"):
        read_costmap(tmp_path / "trinary.yaml", grid)
