"""The exact planners behind the Planner interface: 8-connected A* and any-angle Theta*.

They are the references the learned planner is measured against. ``masked=True`` restricts the
search to ``restriction ∩ free`` (a region-constrained exact search, useful as an ablation; the
problem's ``restriction``); otherwise they take no region. ``check_query`` and ``pin_endpoints``
are shared with the other planners. Their per-node buffers are reused between queries
(:class:`cprpn.search.astar.Workspace`), so a deadline is not spent clearing map-sized arrays.
"""
from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from cprpn.errors import InvalidPointError
from cprpn.maps.grid import check_point
from cprpn.planning.base import NO_PATH, NOT_FOUND, OK, REASON_KEY, TIMEOUT, PlannerBase, PlanResult
from cprpn.planning.capabilities import Capabilities
from cprpn.planning.problem import Problem
from cprpn.planning.stop import Progress, StopCondition, kernel_flag
from cprpn.search.geometry import line_of_sight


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


def stop_callback(stop: StopCondition | None, progress: Progress | None = None) -> Callable[[], bool] | None:
    """A no-argument callback for the interruptible searches (None when nothing can stop them)."""
    if stop is None:
        return None
    progress = Progress() if progress is None else progress

    def should_stop() -> bool:
        progress.iterations += 1
        return bool(stop(progress))
    return should_stop


class _ExactPlanner(PlannerBase):
    """Exact search on ``free`` (or ``restriction ∩ free`` when masked).

    Stop conditions: exact planners return their optimum as soon as they have it, so only a time
    limit or an iteration cap (one iteration = one chunk of node expansions) can cut them short:
    then the status is TIMEOUT. Masked, a restriction that does not join start and goal gives
    NOT_FOUND (NO_PATH when they are not connected in free space at all).
    """

    name = ""

    def __init__(self, masked: bool = False) -> None:
        self.masked = bool(masked)
        self.region_role = "restriction" if self.masked else None

    def _search(self, free: np.ndarray, start, goal, should_stop, max_expansions: int | None = None):
        raise NotImplementedError

    def _solve(self, problem: Problem, stop: StopCondition | None) -> PlanResult:
        return self.search(problem, stop)

    def search(self, problem: Problem, stop: StopCondition | None,
               max_expansions: int | None = None) -> PlanResult:
        """Plan on the whole free mask (or restriction ∩ free when masked), at most
        ``max_expansions`` node expansions (then TIMEOUT with ``info["capped"]``): how the
        default planner tries exact search first for what the corridor would cost. ``stop``
        as :meth:`solve`'s once clocked; no ``timings["total"]``."""
        t0 = time.perf_counter()
        free, start, goal = problem.free, problem.start, problem.goal
        mask, region_px = free, None
        info: dict = {"masked": self.masked}
        if self.masked and problem.restriction is not None:
            mask = np.ascontiguousarray(free & problem.restriction)
            region_px = int(np.count_nonzero(mask))
            try:
                start, goal = check_query(mask, start, goal)
            except InvalidPointError as e:
                return restricted_failure(self.name, problem, stop, f"{e} (outside restriction ∩ free)",
                                          region_px, info)
        res = self._search(mask, start, goal, stop_callback(stop), max_expansions)
        info["expanded"] = int(res.expanded)
        timings = {"search": time.perf_counter() - t0}
        if getattr(res, "stopped", False):
            if max_expansions is not None and res.expanded >= max_expansions:
                info["capped"] = True
            info[REASON_KEY] = "stop condition fired before the search finished"
            return PlanResult(TIMEOUT, planner=self.name, region_px=region_px, timings=timings, info=info)
        if not res.found:
            if mask is not free:
                return restricted_failure(self.name, problem, stop, "start and goal are not connected "
                                          "inside restriction ∩ free", region_px, info, timings)
            info[REASON_KEY] = "start and goal are not connected in free space"
            return PlanResult(NO_PATH, planner=self.name, region_px=region_px, timings=timings, info=info)
        path = pin_endpoints(mask, res.path, start, goal)
        info["search_length_px"] = float(res.length)
        return PlanResult(OK, path, planner=self.name, region_px=region_px, timings=timings, info=info)



def restricted_failure(name: str, problem: Problem, stop: StopCondition | None, reason: str,
                       region_px: int | None = None, info: dict | None = None,
                       timings: dict | None = None) -> PlanResult:
    """What a planner that found nothing inside its own restriction returns: NOT_FOUND with
    ``reason`` when start and goal are connected in free space, NO_PATH when they are not (a
    full-map flood that stops at the deadline: then the Interrupted reaches ``solve``)."""
    from cprpn.search.connectivity import reachable

    info = dict(info or {})
    connected = reachable(problem.free, problem.start, problem.goal, cancel=kernel_flag(stop))
    info[REASON_KEY] = reason if connected else "start and goal are not connected in free space"
    return PlanResult(NOT_FOUND if connected else NO_PATH, planner=name, region_px=region_px,
                      timings=dict(timings or {}), info=info)


class AStarPlanner(_ExactPlanner):
    """8-connected optimal grid path (Moving AI rules: sqrt(2) diagonals, no corner cutting).

    ``heuristic_weight`` > 1 gives weighted A* (length <= weight x optimum).
    """

    name = "astar"
    capabilities = Capabilities(weighted=True, cost_aware=True)  # cost-aware: search.costmap's cost_astar

    def __init__(self, masked: bool = False, heuristic_weight: float = 1.0) -> None:
        super().__init__(masked)
        from cprpn.search.astar import check_heuristic_weight

        self.heuristic_weight = check_heuristic_weight(heuristic_weight)

    def _search(self, free, start, goal, should_stop, max_expansions=None):
        from cprpn.search.astar import astar
        kw = {} if should_stop is None else {"should_stop": should_stop}
        return astar(free, start, goal, heuristic_weight=self.heuristic_weight,
                     max_expansions=max_expansions, **kw)


class AnyAnglePlanner(_ExactPlanner):
    """Any-angle path (Theta*): the continuous reference, ~5 % shorter than the grid optimum."""

    name = "anyangle"

    def _search(self, free, start, goal, should_stop, max_expansions=None):
        from cprpn.search.anyangle import theta_star
        return theta_star(free, start, goal, max_expansions=max_expansions,
                          **({} if should_stop is None else {"should_stop": should_stop}))
