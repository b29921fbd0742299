"""The top-level API names resolve, and the documented two-line use works on a real map."""
import numpy as np
import pytest

import cprpn

from conftest import SHARED_MAPS as SHARED


@pytest.mark.parametrize("name", [n for n in cprpn.__all__ if n != "__version__"])
def test_every_exported_name_resolves(name):
    assert getattr(cprpn, name) is not None


def test_load_inflate_plan_validate_on_a_ros_map():
    grid = cprpn.load_map(SHARED / "ros" / "lse_arena.yaml").inflate(0.1)
    free = grid.free
    cells = np.argwhere(free)
    start = (float(cells[0][1]), float(cells[0][0]))
    goal = (float(cells[-1][1]), float(cells[-1][0]))
    res = cprpn.plan(grid, start, goal, planner="anyangle")
    assert res.success
    assert cprpn.validate_path(free, res.path, start, goal).ok
    exact = cprpn.astar(free, start, goal)
    assert exact.found and res.length_px <= exact.length + 1e-9


def test_bad_start_is_one_clear_error():
    grid = cprpn.load_map(SHARED / "movingai" / "random-32-32-20.map")
    blocked = np.argwhere(grid.occupied)[0]
    with pytest.raises(cprpn.InvalidPointError, match="start"):
        cprpn.plan(grid, (float(blocked[1]), float(blocked[0])), (0.0, 0.0), planner="astar")
