"""Windowed A*: exact inside its window, None when the window does not join the points."""
from __future__ import annotations

import numpy as np

from cprpn.search.astar import astar
from cprpn.search.geometry import path_collision_free
from cprpn.search.local import astar_in_window, local_astar


def test_local_astar_is_astar_on_the_window():
    rng = np.random.default_rng(0)
    free = rng.random((60, 80)) > 0.25
    cells = np.argwhere(free)
    checked = 0
    for _ in range(40):
        (r0, c0), (r1, c1) = cells[rng.integers(len(cells), size=2)]
        a, b = (float(c0), float(r0)), (float(c1), float(r1))
        chain = local_astar(free, a, b, margin=3)
        lo_r, hi_r = max(min(r0, r1) - 3, 0), min(max(r0, r1) + 4, 60)
        lo_c, hi_c = max(min(c0, c1) - 3, 0), min(max(c0, c1) + 4, 80)
        sub = free[lo_r:hi_r, lo_c:hi_c]
        ref = astar(sub, (c0 - lo_c, r0 - lo_r), (c1 - lo_c, r1 - lo_r))
        assert (chain is None) == (not ref.found)
        if chain is not None:
            checked += 1
            assert np.array_equal(chain, ref.path + [lo_c, lo_r])  # global pixel centres
            assert path_collision_free(free, chain)
            assert (chain[:, 1] >= lo_r).all() and (chain[:, 1] < hi_r).all()
    assert checked > 10


def test_window_that_does_not_join_gives_none():
    free = np.ones((30, 30), bool)
    free[5:25, 15] = False  # a wall with a way round it far from the points
    assert local_astar(free, (12.0, 15.0), (18.0, 15.0), margin=2) is None
    assert local_astar(free, (12.0, 15.0), (18.0, 15.0), margin=12) is not None
    assert astar(free, (12, 15), (18, 15)).found
    # a point outside the window, or blocked: no chain, no exception
    assert astar_in_window(free, (1.0, 1.0), (3.0, 3.0), (2, 10, 2, 10)) is None
    assert astar_in_window(free, (15.0, 10.0), (3.0, 3.0), (0, 30, 0, 30)) is None
