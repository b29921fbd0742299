"""Windowed A*: short grid chains between two nearby points, at the cost of the window.

Why: planners often need a short detour (hook a start onto a corridor, repair a segment that
clips a corner, join a sampling planner's last vertex to the goal). A full-map A* would pay for
map-sized arrays each time; searching the bounding box of the two points plus a margin costs
only that box, and the chain is still an exact 8-connected no-corner-cutting path inside it.
"""
from __future__ import annotations

import numpy as np

from cprpn.errors import InvalidPointError
from cprpn.maps.grid import point_cell
from cprpn.search.astar import astar


def astar_in_window(free: np.ndarray, a, b, window: tuple[int, int, int, int]) -> np.ndarray | None:
    """A* pixel chain (global (x, y) pixel centres) from point a to point b inside
    ``window`` = (r0, r1, c0, c1) slice bounds; None when either point is outside the window or
    blocked, or the window does not join them."""
    r0, r1, c0, c1 = window
    sub = np.ascontiguousarray(free[r0:r1, c0:c1])
    off = np.array([c0, r0], dtype=float)
    try:
        res = astar(sub, np.asarray(a, dtype=float) - off, np.asarray(b, dtype=float) - off)
    except InvalidPointError:
        return None
    return res.path + off if res.found else None


def local_astar(free: np.ndarray, a, b, margin: int) -> np.ndarray | None:
    """A* chain between two (x, y) points in the bounding box of their pixels grown by
    ``margin`` px (clipped to the map); None when that box does not join them."""
    (ar, ac), (br, bc) = point_cell(a), point_cell(b)
    window = (max(min(ar, br) - margin, 0), min(max(ar, br) + margin + 1, free.shape[0]),
              max(min(ac, bc) - margin, 0), min(max(ac, bc) + margin + 1, free.shape[1]))
    return astar_in_window(free, a, b, window)
