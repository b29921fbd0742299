"""The planning problem (OMPL's ProblemDefinition): free mask, start, goal, optional region, grid.

A region has one of two roles, each its own field: ``corridor`` (where a region planner plans;
its ladder may leave it to stay complete) and ``restriction`` (a hard bound a masked planner
never leaves). A planner reads at most one of them (``PlannerBase.region_role``).

Why one object: the query is validated once, when the problem is made (start and goal inside the
map, on free cells of the *inflated* mask; a region of the map's shape), and every planner, the
learned planner's parts and the reports read the same validated values. It carries the grid
(resolution, origin) when there is one, so results can be given in metres.
"""
from __future__ import annotations

import copy

import numpy as np

from cprpn.errors import ConfigError
from cprpn.kinematics.space import TWO_PI, wrap_angle_atan2
from cprpn.maps.grid import OccupancyGrid, Point, check_point
from cprpn.search.geometry import as_free_mask


REGION_ROLES = ("corridor", "restriction")


class Problem:
    """A validated planning query; construction raises InvalidPointError / ConfigError /
    MapFormatError, so a Problem that exists is well formed.

    ``free``: C-contiguous bool (H, W), True = traversable (an inflated map). ``start``/``goal``:
    (x, y) pixel points (x = column, y = row). ``corridor``: optional bool (H, W) mask a region
    planner plans in; ``restriction``: optional bool (H, W) mask a masked planner must stay in
    (at most one of the two). ``grid``: the OccupancyGrid the free
    mask came from, when known. ``resolution``: metres per pixel of a bare mask (a grid brings
    its own; giving both must agree).

    ``robot``: a :class:`cprpn.kinematics.robot.Robot` (None: a point robot, the map inflated by
    its radius). Start and goal may be poses (x, y, θ): θ in radians, map frame (counter-clockwise
    from +x, y up), so in pixels heading θ moves (cos θ, −sin θ); ``start_heading`` /
    ``goal_heading`` hold it (None when not given). Kinematic planners need both headings.
    """

    __slots__ = ("free", "start", "goal", "corridor", "restriction", "grid", "_resolution", "robot",
                 "start_heading", "goal_heading")

    def __init__(self, free_or_grid, start, goal, corridor=None, *, restriction=None,
                 resolution: float | None = None, robot=None) -> None:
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
        (start, self.start_heading), (goal, self.goal_heading) = _pose(start, "start"), _pose(goal, "goal")
        inflated = float(grid.meta.get("inflation_m", 0.0)) if grid is not None else 0.0
        self.start: Point = check_point(free, start, "start", inflated)
        self.goal: Point = check_point(free, goal, "goal", inflated)
        self.robot = robot
        if robot is not None and self._resolution is not None:
            robot.check_fits(free.shape, self._resolution)
        self.corridor: np.ndarray | None = _check_region(corridor, free.shape)
        self.restriction: np.ndarray | None = _check_region(restriction, free.shape)
        if self.corridor is not None and self.restriction is not None:
            raise ConfigError("a problem has a corridor or a restriction, not both")

    @property
    def start_pose(self) -> tuple[float, float, float]:
        """(x, y, θ) of the start; ConfigError when no heading was given."""
        return _need_heading(self.start, self.start_heading, "start")

    @property
    def goal_pose(self) -> tuple[float, float, float]:
        return _need_heading(self.goal, self.goal_heading, "goal")

    @property
    def kinematic(self) -> bool:
        """True for a robot that a 2-D (holonomic point) planner cannot plan for: a car, a Dubins
        vehicle, or a footprint other than a disk."""
        r = self.robot
        return r is not None and not (r.model == "holonomic" and r.footprint.kind == "disk")

    @property
    def shape(self) -> tuple[int, int]:
        return self.free.shape

    @property
    def resolution(self) -> float | None:
        """Metres per pixel when known (from the grid or given), else None."""
        return self._resolution

    def with_region(self, region, role: str = "corridor") -> Problem:
        """The same query with ``region`` as its ``role`` ("corridor" or "restriction") and no
        other region (start and goal are not checked again)."""
        if role not in REGION_ROLES:
            raise ConfigError(f"a region's role is one of {REGION_ROLES}, got {role!r}")
        p = copy.copy(self)
        p.corridor = p.restriction = None
        setattr(p, role, _check_region(region, self.free.shape))
        return p

    @property
    def region(self) -> np.ndarray | None:
        """The region given, whichever its role (for reports and pictures; planners read the
        field of their role)."""
        return self.corridor if self.corridor is not None else self.restriction

    def __repr__(self) -> str:
        h, w = self.free.shape
        reg = "none"
        for role in REGION_ROLES:
            if getattr(self, role) is not None:
                reg = f"{role} {int(getattr(self, role).sum())} px"
        return f"Problem({w}x{h}, start={self.start}, goal={self.goal}, region={reg})"


MAX_HEADING_RAD = TWO_PI + 1e-9  # a larger heading is degrees typed as radians: refused


def _pose(p, name: str) -> tuple[object, float | None]:
    """Split (x, y) or (x, y, θ) into the point and the heading (None when absent)."""
    try:
        a = np.asarray(p, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        return p, None  # check_point names the problem
    if a.size == 3:
        if not np.isfinite(a[2]):
            raise ConfigError(f"{name} heading must be a finite number of radians, got {a[2]!r}")
        if abs(a[2]) > MAX_HEADING_RAD:
            raise ConfigError(f"{name} heading {a[2]:g} is outside [-2π, 2π]: headings are radians "
                              f"(for degrees write {a[2]:g}deg on the command line, or convert)")
        return (float(a[0]), float(a[1])), float(wrap_angle_atan2(a[2]))
    return p, None


def _need_heading(p, heading: float | None, name: str) -> tuple[float, float, float]:
    if heading is None:
        raise ConfigError(f"{name} needs a heading (x, y, theta) for this robot")
    return float(p[0]), float(p[1]), float(heading)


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
