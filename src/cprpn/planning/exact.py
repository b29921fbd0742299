"""The exact planners behind the Planner interface: 8-connected A* and any-angle Theta*.

They are the references the learned planner is measured against. ``masked=True`` restricts the
search to ``region ∩ free`` (a region-constrained exact search, useful as an ablation); otherwise
the region is ignored.
"""
from __future__ import annotations

import time

import numpy as np

from cprpn.errors import ConfigError, InvalidPointError
from cprpn.maps.grid import check_point
from cprpn.planning.base import INVALID, NO_PATH, OK, PlanResult
from cprpn.search.geometry import as_free_mask, line_of_sight


def check_query(free: np.ndarray, start, goal) -> tuple[tuple[float, float], tuple[float, float]]:
    """Validate start and goal with :func:`check_point` (InvalidPointError naming which)."""
    return check_point(free, start, "start"), check_point(free, goal, "goal")


def pin_endpoints(free: np.ndarray, path: np.ndarray, start, goal) -> np.ndarray:
    """Make a pixel-centre path begin at the exact ``start`` and end at the exact ``goal``.

    The searches return pixel centres; the first centre is swapped for the start point when the
    start sees the second vertex (always true for a no-corner-cutting grid step), otherwise the
    start is prepended (a segment inside one pixel touches only that pixel). Same for the goal.
    """
    s = np.asarray(start, dtype=float).reshape(1, 2)
    g = np.asarray(goal, dtype=float).reshape(1, 2)
    p = np.asarray(path, dtype=float).reshape(-1, 2)
    if len(p) <= 1:
        return np.concatenate([s, g])
    if line_of_sight(free, s[0], p[1]):
        p = np.concatenate([s, p[1:]])
    elif not np.array_equal(p[0], s[0]):
        p = np.concatenate([s, p])
    if line_of_sight(free, p[-2], g[0]):
        p = np.concatenate([p[:-1], g])
    elif not np.array_equal(p[-1], g[0]):
        p = np.concatenate([p, g])
    return p


def _search_mask(free: np.ndarray, region: np.ndarray | None, masked: bool) -> np.ndarray:
    if not masked or region is None:
        return free
    region = np.asarray(region)
    if region.shape != free.shape:
        raise ConfigError(f"region mask shape {region.shape} does not match the map {free.shape}")
    return free & region.astype(bool)


class _ExactPlanner:
    name = ""

    def __init__(self, masked: bool = False) -> None:
        self.masked = bool(masked)

    def _search(self, free: np.ndarray, start, goal):
        raise NotImplementedError

    def plan(self, free: np.ndarray, start, goal, region: np.ndarray | None = None) -> PlanResult:
        """Plan on the whole free mask (or region ∩ free when masked)."""
        t0 = time.perf_counter()
        free = as_free_mask(free)
        try:
            start, goal = check_query(free, start, goal)
            mask = _search_mask(free, region, self.masked)
            if mask is not free:
                start, goal = check_query(mask, start, goal)
        except InvalidPointError as e:
            return PlanResult(INVALID, planner=self.name, timings={"total": time.perf_counter() - t0},
                              info={"error": str(e)})
        region_px = int(mask.sum()) if mask is not free else None
        res = self._search(mask, start, goal)
        t1 = time.perf_counter()
        info = {"expanded": int(res.expanded), "masked": self.masked}
        if not res.found:
            if mask is not free:
                info["reason"] = "start and goal are not connected inside region ∩ free"
            return PlanResult(NO_PATH, planner=self.name, region_px=region_px,
                              timings={"search": t1 - t0, "total": time.perf_counter() - t0}, info=info)
        path = pin_endpoints(mask, res.path, start, goal)
        info["search_length_px"] = float(res.length)
        return PlanResult(OK, path, planner=self.name, region_px=region_px,
                          timings={"search": t1 - t0, "total": time.perf_counter() - t0}, info=info)


class AStarPlanner(_ExactPlanner):
    """8-connected optimal grid path (Moving AI rules: sqrt(2) diagonals, no corner cutting).

    ``heuristic_weight`` > 1 gives weighted A* (length <= weight x optimum).
    """

    name = "astar"

    def __init__(self, masked: bool = False, heuristic_weight: float = 1.0) -> None:
        super().__init__(masked)
        if not np.isfinite(heuristic_weight) or heuristic_weight < 1.0:
            raise ConfigError(f"heuristic_weight must be >= 1, got {heuristic_weight}")
        self.heuristic_weight = float(heuristic_weight)

    def _search(self, free, start, goal):
        from cprpn.search.astar import astar
        return astar(free, start, goal, heuristic_weight=self.heuristic_weight)


class AnyAnglePlanner(_ExactPlanner):
    """Any-angle path (Theta*): the continuous reference, ~5 % shorter than the grid optimum."""

    name = "anyangle"

    def _search(self, free, start, goal):
        from cprpn.search.anyangle import theta_star
        return theta_star(free, start, goal)
