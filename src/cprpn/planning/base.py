"""The one planner contract: status, result type, and the interface every planner implements.

OMPL's roles in Python: a :class:`~cprpn.planning.problem.Problem` (validated query), a
:class:`~cprpn.planning.stop.StopCondition` (when to return) and a planner whose
``solve(problem, stop)`` returns a :class:`PlanResult` with one :class:`Status`. Failures are a
status with a reason under ``info[REASON_KEY]``, never None and never an exception (bad *queries*
raise when the Problem is made; ``plan`` turns that into status INVALID).

``PlannerBase.solve`` is the one template every planner runs through: it starts the clock
(:func:`cprpn.planning.stop.start_clock`: the deadline is fixed here and shared by every stage
and inner planner), checks that the problem carries only the region this planner reads
(``region_role``), calls the planner's ``_solve`` and sets ``timings["total"]``; a
:class:`~cprpn.planning.stop.DeadlineExceeded` raised by any stage becomes TIMEOUT. One-time
costs (compiling kernels, loading them from numba's cache, torch's first forward) are paid
before the clock starts: the first outermost solve of each kind of query warms the planner up
on a tiny problem (:meth:`PlannerBase.warm_up`) and says how long in ``info["load_s"]``, so a
user's deadline is spent on their problem only.
"""
from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field
from enum import Enum
from typing import ClassVar, Protocol, runtime_checkable

import numpy as np

from cprpn.errors import ConfigError, InvalidPointError
from cprpn.planning.capabilities import NONE, Capabilities
from cprpn.planning.problem import REGION_ROLES, Problem
from cprpn.planning.proposal import Proposal
from cprpn.planning.stop import StopCondition, start_clock
from cprpn.search.cancel import Interrupted
from cprpn.search.geometry import polyline_length as path_length  # noqa: F401 (re-export)


class Status(str, Enum):
    """What happened; a ``str`` so ``result.status == "ok"`` and JSON output keep working."""

    OK = "ok"                  # a path was found
    NO_PATH = "no_path"        # proven: start and goal are not connected in free space
    NOT_FOUND = "not_found"    # no path inside the planner's own restriction (a mask, a neural
    #                            rollout, a ladder without the full map); one may still exist
    TIMEOUT = "timeout"        # the stop condition fired before any (good enough) path
    INVALID = "invalid_input"  # start/goal outside the map or in an obstacle, or a bad region

    def __str__(self) -> str:
        return self.value


OK, NO_PATH, NOT_FOUND, TIMEOUT, INVALID = (Status.OK, Status.NO_PATH, Status.NOT_FOUND, Status.TIMEOUT,
                                            Status.INVALID)
REASON_KEY = "reason"  # the one key of PlanResult.info that explains a failure (or a fallback)


def empty_path() -> np.ndarray:
    return np.zeros((0, 2), dtype=float)


@dataclass
class PlanResult:
    """What every planner returns; failures are a status, never None or an exception.

    ``path`` is an (N, 2) float array of (x, y) pixel points from start to goal, empty when no
    path was found. ``rung`` is the fallback-ladder rung that produced the path for region-based
    planners (0 = inside the given region; see planning.region), None for the others.
    ``timings`` maps stage name to seconds; ``timings["total"]`` is always present.
    ``proposal``: what a propose-then-plan planner proposed (the corridor shown to users), None
    for planners that propose nothing or when the fast path answered. ``poses``: for kinematic
    planners, (N, 4) [x, y, θ, direction] pixel rows (θ the body heading, direction +1 forward,
    −1 reverse); ``path`` is then their (x, y).
    """

    status: Status
    path: np.ndarray = field(default_factory=empty_path)
    planner: str = ""
    rung: int | None = None
    region_px: int | None = None
    timings: dict[str, float] = field(default_factory=dict)
    info: dict = field(default_factory=dict)
    proposal: Proposal | None = field(default=None, repr=False, compare=False)
    poses: np.ndarray | None = field(default=None, repr=False, compare=False)

    @property
    def success(self) -> bool:
        return self.status == OK and len(self.path) >= 1

    @property
    def length_px(self) -> float:
        return path_length(self.path) if self.success else float("inf")

    def to_dict(self, grid=None) -> dict:
        """JSON-ready dict; with an OccupancyGrid also the points in map metres."""
        d = {
            "status": Status(self.status).value, "success": self.success, "planner": self.planner,
            "length_px": self.length_px if self.success else None,
            "rung": self.rung, "region_px": self.region_px,
            "timings_s": {k: float(v) for k, v in self.timings.items()},
            "path_px": json_array(self.path),
            **({"poses_px": json_array(self.poses)} if self.poses is not None else {}),
            "info": strict_json(self.info),
        }
        if grid is not None:
            d["resolution_m"] = grid.resolution
            d["origin_m"] = list(grid.origin)
            d["length_m"] = self.length_px * grid.resolution if self.success else None
            d["path_m"] = json_array(grid.pixel_to_world(self.path)) if self.success else []
            if self.poses is not None:  # θ is already in the map frame; x, y to metres
                poses = np.asarray(self.poses, dtype=float)
                d["poses_m"] = json_array(np.column_stack([grid.pixel_to_world(poses[:, :2]), poses[:, 2:4]]))
        return d


class JsonArray(list):
    """A nested list of finite floats, already strict JSON: :func:`strict_json` passes it on
    unwalked (a report's paths are most of its numbers: walking them was ~2 ms a request)."""


def json_array(a) -> list:
    """A float array as strict-JSON nested lists: checked finite at once by numpy (a
    :class:`JsonArray`), else walked by :func:`strict_json` (non-finite values as None)."""
    arr = np.asarray(a, dtype=float)
    if np.isfinite(arr).all():
        return JsonArray(arr.tolist())
    return strict_json(arr.tolist())


def strict_json(obj):
    """JSON-ready copy of ``obj``: numpy values as Python ones, non-finite floats as None (strict
    JSON has no NaN/inf), dict keys as strings. The one rule for every JSON cprpn writes."""
    kind = type(obj)
    if kind is float:  # the bulk of a report (its paths): first, and math's check, not numpy's
        return obj if math.isfinite(obj) else None
    if kind is JsonArray:
        return obj
    if kind is list:
        return [strict_json(v) for v in obj]
    if isinstance(obj, dict):
        return {str(k): strict_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [strict_json(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return strict_json(obj.tolist())
    if isinstance(obj, Enum):
        return obj.value
    if isinstance(obj, (np.bool_, bool)):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, (np.floating, float)):
        return float(obj) if np.isfinite(obj) else None
    return obj


@runtime_checkable
class Planner(Protocol):
    """Every planner: ``solve(problem, stop)`` plus the convenience ``plan(free, start, goal)``.

    ``region_role`` names the one region field of the Problem the planner reads: "corridor"
    (region planners: where to plan, the ladder may leave it), "restriction" (masked planners:
    a hard bound) or None; a problem that carries another region is refused (INVALID), never
    silently ignored. ``stop`` None means the planner's ``default_stop()``.
    """

    name: str
    region_role: str | None

    def solve(self, problem: Problem, stop: StopCondition | None = None) -> PlanResult:
        ...

    def plan(self, free: np.ndarray, start, goal, region: np.ndarray | None = None,
             stop: StopCondition | None = None) -> PlanResult:
        ...


WARMUP_LIMIT_S = 30.0  # each warm-up solve's cap: compiling every kernel from scratch fits in it
WARMUP_MIN_SIDE, WARMUP_MAX_SIDE = 24, 400  # px: the warm-up map's side bounds
_inside = threading.local()  # set while a solve runs: inner planners never warm up on the clock


def _warmup_forest(n: int) -> tuple[np.ndarray, tuple[float, float], tuple[float, float]]:
    """A seeded forest of side ``n`` at the training obstacle scale, and a start and goal in
    opposite corners (the free pixels, clear of obstacles by one pixel, nearest to them)."""
    from cprpn.maps.forest import random_forest

    free = random_forest(0, size_px=n, keep_scale=True).free
    pad = np.pad(free, 1)
    clear = np.ones_like(free)
    for dr in range(3):
        for dc in range(3):
            clear &= pad[dr:dr + free.shape[0], dc:dc + free.shape[1]]
    clear = np.argwhere(clear)  # (row, col) of the pixels whose 3 x 3 neighbourhood is free
    ends = []
    for corner in ((n / 8, n / 8), (7 * n / 8, 7 * n / 8)):
        r, c = clear[np.argmin(((clear - corner) ** 2).sum(axis=1))]
        ends.append((float(c), float(r)))
    return free, ends[0], ends[1]


class PlannerBase:
    """The planner template: ``solve`` owns the clock, the region check and the total time;
    subclasses implement ``_solve(problem, stop)`` (``stop`` already clocked, or None)."""

    name: str = ""
    region_role: str | None = None  # "corridor", "restriction" or None (see Planner)
    # what the class can do, declared once here (the registry answers from it without building)
    capabilities: ClassVar[Capabilities] = NONE

    @property
    def kinematic(self) -> bool:
        """Plans in (x, y, θ) for the problem's robot (else: a point robot): its capabilities'."""
        return self.capabilities.kinematic

    def default_stop(self) -> StopCondition | None:
        """The stop condition used when ``solve`` is given none (None: run to completion)."""
        return None

    def warm_up(self, robot=None, role: str | None = None, resolution: float | None = None) -> float:
        """Solve small problems once (a block past posts, a long wall between start and goal, a
        forest: every stage and the ladder run) and return the seconds they took: kernels compile or load from their cache, the network runs
        its first forward. ``role``: the tiny problem carries the whole map as that region. For a
        kinematic ``robot`` the map is sized by its turning radius and the query has headings.
        Called by the first outermost :meth:`solve` of each (robot, role) pair; services call it
        at start-up."""
        t0 = time.perf_counter()
        self._warmed().add((robot, role))
        n = self.warmup_side(resolution)
        if robot is not None:
            resolution = resolution or 0.05
            r = max(robot.turning_radius_px(resolution), robot.footprint.circumscribed_radius_m / resolution)
            n = max(n, int(min(8 * r, WARMUP_MAX_SIDE)))
        from cprpn.planning.stop import first_solution, time_limit

        heading = (0.0,) if robot is not None else ()
        block = np.ones((n, n), dtype=bool)  # a path around it, past posts (a region with
        block[n // 3:2 * n // 3, n // 3:2 * n // 3] = False  # holes): the first rung's stages
        q = max(n // 8, 3)
        for r0 in range(q, n - q, q):
            for c0 in range(2 * q, n - 2 * q, q):
                block[r0:r0 + q // 3, c0:c0 + q // 3] = False
        wall = np.ones((n, n), dtype=bool)   # a long wall: the ladder's further rungs too
        wall[n // 6:n - n // 6, n // 2 - 1:n // 2 + 1] = False
        queries = [(free, (n / 6, n / 2, *heading), (5 * n / 6, n / 2, *heading)) for free in (block, wall)]
        if robot is None:  # a forest, the maps the network was trained on: holes, refinements
            queries.append(_warmup_forest(n))
        for free, start, goal in queries:
            tiny = Problem(free, start, goal, resolution=resolution, robot=robot)
            if role is not None:
                tiny = tiny.with_region(np.ones_like(free), role)
            self.solve(tiny, first_solution() | time_limit(WARMUP_LIMIT_S))
        return time.perf_counter() - t0

    def warmup_side(self, resolution: float | None) -> int:
        """Side in pixels of :meth:`warm_up`'s map at ``resolution``: big enough for every
        stage of this planner to run (a proposer overrides it so that its view is worth a
        forward)."""
        return WARMUP_MIN_SIDE

    def _warmed(self) -> set:
        if "_warmed_keys" not in self.__dict__:
            self._warmed_keys: set = set()
        return self._warmed_keys

    def solve(self, problem: Problem, stop: StopCondition | None = None) -> PlanResult:
        """Plan ``problem`` until ``stop`` (default :meth:`default_stop`); the clock starts now,
        after the one-time warm-up of the first solve of its kind (``info["load_s"]``)."""
        if getattr(_inside, "solving", False):
            return self._clocked(problem, stop)
        role = next((r for r in REGION_ROLES if getattr(problem, r) is not None), None)
        robot = problem.robot if problem.kinematic else None
        key = (robot, role)
        load_s = None
        _inside.solving = True
        try:
            if key not in self._warmed():
                _inside.solving = False  # the warm-up is an outermost solve of its own
                load_s = self.warm_up(robot, role, problem.resolution)
                _inside.solving = True
            result = self._clocked(problem, stop)
        finally:
            _inside.solving = False
        if load_s is not None:
            result.info["load_s"] = load_s
        return result

    def _clocked(self, problem: Problem, stop: StopCondition | None) -> PlanResult:
        t0 = time.perf_counter()
        stop = start_clock(stop if stop is not None else self.default_stop(), t0)
        if problem.kinematic and not self.kinematic:
            return self.failed(INVALID, f"planner {self.name!r} plans for a point robot; a "
                                        f"{problem.robot.model} robot with a {problem.robot.footprint.kind} footprint needs a "
                                        f"kinematic planner "
                                        f"(hybrid-astar)", t0)
        for role in REGION_ROLES:
            if role != self.region_role and getattr(problem, role) is not None:
                what = f"a {self.region_role}" if self.region_role else "no region"
                return self.failed(INVALID, f"planner {self.name!r} takes {what}, but the problem "
                                            f"has a {role}", t0)
        try:
            result = self._solve(problem, stop)
        except Interrupted as e:  # a stage or a kernel saw the deadline pass
            return self.failed(TIMEOUT, str(e), t0)
        result.timings["total"] = time.perf_counter() - t0
        return result

    def _solve(self, problem: Problem, stop: StopCondition | None) -> PlanResult:
        raise NotImplementedError

    def proposal_view(self, problem: Problem, view_factor: float | None = None,
                      stop: StopCondition | None = None) -> Problem:
        """The problem a point-robot proposer should see before this planner plans ``problem``
        (``ProposeThenPlan``): itself, unless a kinematic planner draws its robot's picture.
        ``view_factor``: map pixels per pixel of the proposer's own view, when it says (a
        picture finer than that is detail the proposer drops). ``stop``: the call's clocked
        condition, whose deadline a picture that scales with the map polls."""
        return problem

    def given(self, problem: Problem, region: np.ndarray | None) -> Problem:
        """``problem`` with ``region`` in the field this planner reads (its ``region_role``);
        ConfigError when the planner takes no region. How the CLI and services pass ``--region``."""
        if region is None:
            return problem
        if self.region_role is None:
            raise ConfigError(f"planner {self.name!r} plans on the whole map and takes no region")
        return problem.with_region(region, self.region_role)

    def plan(self, free: np.ndarray, start, goal, region: np.ndarray | None = None,
             stop: StopCondition | None = None) -> PlanResult:
        """Plan on a free mask (or OccupancyGrid); ``region`` goes to this planner's role; an
        invalid start/goal gives status INVALID."""
        t0 = time.perf_counter()
        try:
            problem = self.given(Problem(free, start, goal), region)
        except InvalidPointError as e:
            return self.failed(INVALID, str(e), t0)
        return self.solve(problem, stop)

    def failed(self, status: Status, reason: str, t0: float, **fields) -> PlanResult:
        """A failure result with its reason and the time spent since ``t0``."""
        info = {**fields.pop("info", {}), REASON_KEY: reason}
        return PlanResult(status, planner=self.name, timings={"total": time.perf_counter() - t0},
                          info=info, **fields)
