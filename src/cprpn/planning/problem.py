"""The planning problem (OMPL's ProblemDefinition): free mask, start, goal, optional region, grid.

Why one object: the query is validated once, when the problem is made (start and goal inside the
map, on free cells of the *inflated* mask; a region of the map's shape), and every planner, the
learned planner's parts and the reports read the same validated values. It carries the grid
(resolution, origin) when there is one, so results can be given in metres.
"""
from __future__ import annotations

import copy

import numpy as np

from cprpn.errors import ConfigError
from cprpn.maps.grid import OccupancyGrid, Point, check_point
from cprpn.search.geometry import as_free_mask


class Problem:
    """A validated planning query; construction raises InvalidPointError / ConfigError /
    MapFormatError, so a Problem that exists is well formed.

    ``free``: C-contiguous bool (H, W), True = traversable (an inflated map). ``start``/``goal``:
    (x, y) pixel points (x = column, y = row). ``region``: optional bool (H, W) mask (a proposed
    corridor, or the mask a masked planner is restricted to). ``grid``: the OccupancyGrid the free
    mask came from, when known. ``resolution``: metres per pixel of a bare mask (a grid brings
    its own; giving both must agree).
    """

    __slots__ = ("free", "start", "goal", "region", "grid", "_resolution")

    def __init__(self, free_or_grid, start, goal, region=None, resolution: float | None = None) -> None:
        grid = free_or_grid if isinstance(free_or_grid, OccupancyGrid) else None
        free = as_free_mask(grid.free if grid is not None else free_or_grid)
        if resolution is not None:
            resolution = float(resolution)
            if not resolution > 0 or not np.isfinite(resolution):
                raise ConfigError(f"resolution must be a positive number of metres per pixel, got {resolution}")
            if grid is not None and not np.isclose(resolution, grid.resolution):
                raise ConfigError(f"resolution {resolution} disagrees with the grid's {grid.resolution}")
        self._resolution = grid.resolution if grid is not None else resolution
        self.free: np.ndarray = free
        self.grid: OccupancyGrid | None = grid
        self.start: Point = check_point(free, start, "start")
        self.goal: Point = check_point(free, goal, "goal")
        self.region: np.ndarray | None = _check_region(region, free.shape)

    @property
    def shape(self) -> tuple[int, int]:
        return self.free.shape

    @property
    def resolution(self) -> float | None:
        """Metres per pixel when known (from the grid or given), else None."""
        return self._resolution

    def with_region(self, region) -> Problem:
        """The same query with another region (start and goal are not checked again)."""
        p = copy.copy(self)
        p.region = _check_region(region, self.free.shape)
        return p

    def __repr__(self) -> str:
        h, w = self.free.shape
        reg = "none" if self.region is None else f"{int(self.region.sum())} px"
        return f"Problem({w}x{h}, start={self.start}, goal={self.goal}, region={reg})"


def as_problem(problem_or_free, start=None, goal=None, region=None) -> Problem:
    """A Problem as given, or one made from (free mask or grid, start, goal, region)."""
    if isinstance(problem_or_free, Problem):
        if start is not None or goal is not None:
            raise ConfigError("give either a Problem or (map, start, goal), not both")
        return problem_or_free if region is None else problem_or_free.with_region(region)
    if start is None or goal is None:
        raise ConfigError("a planning query needs a start and a goal")
    return Problem(problem_or_free, start, goal, region)


def _check_region(region, shape: tuple[int, int]) -> np.ndarray | None:
    if region is None:
        return None
    r = np.asarray(region)
    if r.shape != tuple(shape):
        raise ConfigError(f"region mask shape {r.shape} does not match the map {tuple(shape)}")
    if r.dtype != bool and not np.isin(r, (0, 1)).all():
        # a probability map is not a region: which pixels count is the region rule's job
        raise ConfigError("a region must be a 0/1 or bool mask; cut a probability map with a region "
                          "rule (cprpn.planning.learned) first")
    return np.ascontiguousarray(r, dtype=bool)
