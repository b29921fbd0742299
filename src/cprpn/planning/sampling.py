"""Sampling-based baselines: OMPL RRT* and Informed RRT*, on the full map or inside a mask.

These are the paper's RRT* / IRRT* rows and, with ``masked=True``, the way MPT-RRT* and
UNet-RRT* use a predicted region: the mask is ANDed into the validity checker, so every tree
vertex and every edge lies in ``free & mask`` (DESIGN §6).

What OMPL 2.0.1's Python API (nanobind) allows, as measured:

- ``ompl.base.MotionValidator`` can be subclassed in Python and set with
  ``SpaceInformation.setMotionValidator``; RRT* then calls our ``checkMotion`` for every edge and
  never the state validity checker for new states. We check edges with the project's one segment
  rule, :func:`cprpn.search.geometry.line_of_sight` (supercover, every touched pixel free; its
  numba kernel ``los`` directly, as the wrapper's input checks cost more than the check), so a
  tree edge is valid exactly when the rest of cprpn says it is. The returned path is still
  re-checked with ``path_collision_free`` (a failure there is reported, never returned).
- Seeding: ``ou.RNG.setSeed`` re-seeds the generator of per-instance seeds even after RNGs were
  created (OMPL logs an error saying it will not be deterministic; it is, as long as the same
  objects are created in the same order, which ``plan`` does). Runs are repeatable for the
  "first" and "target" protocols (they stop on a solution event); "budget" stops on the clock, so
  the number of iterations, hence the final path, varies slightly from run to run.
- Termination: RRT* only adds its solution to the problem definition when ``solve`` returns, so an
  exact-solution condition never fires. Instead the objective's cost threshold makes RRT* stop by
  itself (+inf = first solution, the target length minus the goal tolerance for "target", since
  OMPL's cost ends up to that far short of the goal we append; 0 = never for "budget"), ORed
  with a timed condition and a Python condition that polls ``bestCost()`` each iteration to time
  the first solution (``setIntermediateSolutionCallback`` cannot be set from Python).
- ``SpaceInformation.freeState`` on a state from ``allocState`` crashes the interpreter; states
  are left to Python's garbage collector. OMPL objects are kept local to ``plan`` so that nothing
  is alive at exit and nanobind prints no "leaked" report (it has no switch for it in Python).
"""
from __future__ import annotations

import math
import numbers
import time

import numpy as np
from ompl import base as ob
from ompl import geometric as og
from ompl import util as ou

from cprpn.errors import ConfigError
from cprpn.maps.grid import point_cell
from cprpn.planning.base import INVALID, NO_PATH, OK, REASON_KEY, TIMEOUT, PlannerBase, PlanResult, path_length
from cprpn.planning.capabilities import Capabilities
from cprpn.planning.problem import Problem
from cprpn.planning.exact import restricted_failure
from cprpn.planning.stop import DEFAULT_BUDGET_S, Progress, StopCondition, kernel_flag, remaining_s, time_limit
from cprpn.search.connectivity import reachable
from cprpn.search.geometry import line_of_sight, los, path_collision_free
from cprpn.search.local import local_astar

ou.setLogLevel(ou.LOG_WARN)

ALGORITHMS = {"rrtstar": og.RRTstar, "informed-rrtstar": og.InformedRRTstar}
_START_GOAL_DISK_PX = 2.0  # radius of the free disk added to a mask around start and goal
_GOAL_JOIN_MARGIN_PX = 8  # window margin of the local A* that joins the last vertex to the goal


class _SegmentValidator(ob.MotionValidator):
    """OMPL edge check: valid iff every pixel the segment touches is allowed (the project's rule)."""

    def __init__(self, si: ob.SpaceInformation, allowed: np.ndarray) -> None:
        super().__init__(si)
        self.allowed = allowed  # C-contiguous bool (H, W)
        self.checks = 0

    def checkMotion(self, a, b) -> bool:  # noqa: N802 (OMPL's name)
        self.checks += 1
        return los(self.allowed, a[0], a[1], b[0], b[1])  # line_of_sight's kernel, no input checks


def _seed_ompl(seed: int) -> None:
    """Seed OMPL's seed generator; silences the 'not deterministic' error it logs on re-seeding."""
    level = ou.getLogLevel()
    ou.setLogLevel(ou.LOG_NONE)
    try:
        ou.RNG.setSeed(int(seed) % (2**31 - 1) + 1)  # OMPL rejects seed 0
    finally:
        ou.setLogLevel(level)


def _check_number(name: str, val, positive: bool = False) -> None:
    """ConfigError unless ``val`` is a finite real number > 0 (``positive``) or >= 0."""
    ok = isinstance(val, numbers.Real) and not isinstance(val, bool) and math.isfinite(val) \
        and (val > 0 if positive else val >= 0)
    if not ok:
        raise ConfigError(f"{name} must be a {'positive' if positive else 'non-negative'} number, got {val!r}")


def _disk_around(shape: tuple[int, int], p, radius: float) -> np.ndarray:
    h, w = shape
    r0, c0 = point_cell(p)
    rr, cc = np.ogrid[:h, :w]
    return (rr - r0) ** 2 + (cc - c0) ** 2 <= radius * radius


class OMPLPlanner(PlannerBase):
    """OMPL RRT* / Informed RRT* behind the cprpn planner contract.

    When to stop is the caller's :mod:`~cprpn.planning.stop` condition, as in OMPL: e.g.
    ``first_solution() | time_limit(10)``; ``cost_below((1 + delta) * ref) | time_limit(10)`` (MPT's
    protocol; ``info["target_reached"]`` is judged on the returned path, exact goal included);
    ``time_limit(1)`` improves for one second (the default, as OMPL's ``solve(1.0)``). A cost
    condition is also given to OMPL as the objective's cost threshold, so RRT* stops by itself.
    Status TIMEOUT means no solution when the condition fired; NO_PATH is returned at once when
    start and goal are disconnected in ``free``; for masked planners a mask that does not join
    them (while free space does) is NOT_FOUND ("no path inside the mask",
    ``info["no_path_scope"] == "mask"``).

    Masked planners need ``problem.restriction``; a start or goal outside it is not an error: a
    free disk of 2 px around each is added to the mask (``info["mask_patched"]``), as a mask
    predicted from the start/goal context is meant to contain them. ``patch_endpoints=False`` keeps
    the mask as given (MPT's rule: a mask that misses the start or goal is a failure, NOT_FOUND).

    ``explore_after_s`` (masked only; MPT-RRT*-EE): grow the tree inside the mask for that long;
    without an exact solution by then, the mask is lifted (the validity checker's array is swapped
    for the full free map in place) and the *same* tree keeps growing on the full map until
    ``stop``. The planner is then complete, so NO_PATH is judged on the full map. With the start
    outside the mask the tree cannot grow there, and the full-map phase starts at once.
    """

    capabilities = Capabilities(sampling=True, protocols=True)

    def __init__(self, algorithm: str = "rrtstar", masked: bool = False,
                 goal_tolerance_px: float = 2.0, range_px: float | None = None, seed: int = 0,
                 simplify: bool = False, patch_endpoints: bool = True,
                 explore_after_s: float | None = None) -> None:
        if algorithm not in ALGORITHMS:
            raise ConfigError(f"unknown OMPL algorithm {algorithm!r}; choose one of: {', '.join(ALGORITHMS)}")
        _check_number("goal_tolerance_px", goal_tolerance_px, positive=True)
        if range_px is not None:
            _check_number("range_px", range_px, positive=True)
        if isinstance(seed, bool) or not isinstance(seed, numbers.Integral):
            raise ConfigError(f"seed must be an integer, got {seed!r}")
        self.algorithm = algorithm
        self.masked = bool(masked)
        self.goal_tolerance_px = float(goal_tolerance_px)
        self.range_px = range_px
        self.seed = int(seed)
        self.simplify = bool(simplify)
        self.patch_endpoints = bool(patch_endpoints)
        if explore_after_s is not None:
            _check_number("explore_after_s", explore_after_s, positive=True)
            if not self.masked:
                raise ConfigError("explore_after_s needs a masked planner")
        self.explore_after_s = explore_after_s
        self.name = algorithm + ("-masked" if masked else "")
        self.region_role = "restriction" if self.masked else None

    def default_stop(self) -> StopCondition:
        """OMPL's own default: improve the path for ``stop.DEFAULT_BUDGET_S`` (1 s)."""
        return time_limit(DEFAULT_BUDGET_S)

    # -- public ------------------------------------------------------------------------------
    def _solve(self, problem: Problem, stop: StopCondition | None) -> PlanResult:
        """Plan ``problem`` until ``stop`` (default :meth:`default_stop`) says to return."""
        t0 = time.perf_counter()
        free, start, goal = problem.free, problem.start, problem.goal
        info: dict = {"seed": self.seed}
        if self.masked and problem.restriction is None:
            return self.failed(INVALID, f"planner {self.name!r} needs a restriction (a region mask)", t0)
        allowed, region_px = self._allowed(free, start, goal, problem.restriction, info)
        explore = self.explore_after_s is not None
        scope = allowed if not explore else free  # EE is complete: judged on the full map
        flag = kernel_flag(stop)
        outside = [n for n, p in (("start", start), ("goal", goal)) if not scope[point_cell(p)]]
        if outside:  # only an unpatched mask can miss them (the Problem checked ``free``)
            info["no_path_scope"] = "mask"
            return restricted_failure(self.name, problem, stop, f"{' and '.join(outside)} outside the mask",
                                      region_px, info)
        if not reachable(scope, start, goal, cancel=flag):  # exact under the supercover rule: a proof
            if scope is not free:
                info["no_path_scope"] = "mask"
                return restricted_failure(self.name, problem, stop, "start and goal are not connected "
                                          "inside the mask", region_px, info)
            info["no_path_scope"] = "map"
            info[REASON_KEY] = "start and goal are not connected"
            return self._result(NO_PATH, t0, {}, info, region_px)

        target = stop.cost_target()
        if target is not None:
            info["target_length"] = float(target)
        timings: dict[str, float] = {}
        if math.dist(start, goal) <= self.goal_tolerance_px and line_of_sight(scope, start, goal):
            # RRT* only tests new vertices against the goal, so it would never notice that the
            # start already satisfies it; the straight hop is optimal anyway
            info.update(time_to_first_s=0.0, time_to_target_s=0.0, final_cost=0.0, iterations=0,
                        vertices=1, motion_checks=1, trivial=True)
            path = np.array([start, goal], dtype=float)
            info["length_px"] = path_length(path)
            if target is not None:
                info["target_reached"] = True
            return self._result(OK, t0, timings, info, region_px, path)

        path, stats = self._run(allowed, start, goal, stop, full=free if explore else None)
        timings.update(stats.pop("timings"))
        info.update(stats)
        if path is None:
            info.setdefault(REASON_KEY, "stop condition fired before any solution")
            return self._result(TIMEOUT, t0, timings, info, region_px)
        if not path_collision_free(scope, path):  # cannot happen with the exact validator
            info[REASON_KEY] = "planner path failed the collision post-check"
            return self._result(INVALID, t0, timings, info, region_px)
        info["length_px"] = path_length(path)
        if target is not None:
            info["target_reached"] = bool(info["length_px"] <= target + 1e-9)
            if info["target_reached"] and info["time_to_target_s"] is None:
                # met thanks to a short last hop, seen only now: the solve time bounds it
                info["time_to_target_s"] = timings["plan"]
        return self._result(OK, t0, timings, info, region_px, path)

    # -- internals ---------------------------------------------------------------------------
    def _allowed(self, free, start, goal, region, info) -> tuple[np.ndarray, int | None]:
        """``free`` or ``free & mask`` (mask patched to contain start and goal)."""
        if not self.masked:
            return free, None
        if region is None:
            raise ConfigError(f"planner {self.name!r} needs a region mask")
        mask = np.asarray(region)
        if mask.shape != free.shape:
            raise ConfigError(f"region shape {mask.shape} differs from the map shape {free.shape}")
        mask = mask.astype(bool, copy=False)
        region_px = int(np.count_nonzero(mask & free))  # same count as RegionPlanner: region ∩ free
        patched = False
        for p in (start, goal) if self.patch_endpoints else ():
            if not mask[point_cell(p)]:
                mask = mask | _disk_around(free.shape, p, _START_GOAL_DISK_PX)
                patched = True
        info["mask_patched"] = patched
        return np.ascontiguousarray(free & mask), region_px

    def _run(self, allowed: np.ndarray, start, goal, stop: StopCondition,
             full: np.ndarray | None = None):
        """Run OMPL until ``stop``; returns ((N, 2) path or None, stats with a "timings" entry).

        With ``full`` (explore mode) the checks read a private copy of ``allowed`` that is
        overwritten with ``full`` when the masked phase ends without a solution.
        """
        t_setup = time.perf_counter()
        if full is not None:
            allowed = allowed.copy()  # the validity checkers' array; lifted in place below
        _seed_ompl(self.seed)
        h, w = allowed.shape
        space = ob.RealVectorStateSpace(2)
        bounds = ob.RealVectorBounds(2)
        bounds.setLow(0, -0.5)
        bounds.setHigh(0, w - 0.5 - 1e-6)
        bounds.setLow(1, -0.5)
        bounds.setHigh(1, h - 0.5 - 1e-6)
        space.setBounds(bounds)
        si = ob.SpaceInformation(space)

        def state_valid(s) -> bool:
            r, c = int(math.floor(s[1] + 0.5)), int(math.floor(s[0] + 0.5))
            return 0 <= r < h and 0 <= c < w and bool(allowed[r, c])

        los(allowed, start[0], start[1], goal[0], goal[1])  # compile/load the kernel off the clock
        si.setStateValidityChecker(state_valid)
        validator = _SegmentValidator(si, allowed)
        si.setMotionValidator(validator)
        si.setup()

        pdef = ob.ProblemDefinition(si)
        s, g = si.allocState(), si.allocState()
        s[0], s[1] = start
        g[0], g[1] = goal
        pdef.setStartAndGoalStates(s, g, self.goal_tolerance_px)
        objective = ob.PathLengthOptimizationObjective(si)
        target = stop.cost_target()
        if stop.wants_first():
            threshold = math.inf  # any solution satisfies: RRT* returns at the first one
        elif target is not None:
            # the path we return adds the last hop to the exact goal (<= tolerance): stop when
            # even the worst case meets the target
            threshold = max(target - self.goal_tolerance_px, 0.0)
        else:
            threshold = 0.0  # never satisfied: run until the stop condition fires
        objective.setCostThreshold(ob.Cost(threshold))
        pdef.setOptimizationObjective(objective)

        planner = ALGORITHMS[self.algorithm](si)
        if self.range_px is not None:
            planner.setRange(float(self.range_px))
        planner.setProblemDefinition(pdef)
        planner.setup()

        events = {"first": None, "target": None}
        t_start = time.perf_counter()
        progress = Progress()  # ``stop`` is clocked: its budget counts from the start of solve()
        tol = self.goal_tolerance_px

        def poll() -> bool:
            cost = planner.bestCost().value()
            if events["first"] is None and math.isfinite(cost):
                events["first"] = time.perf_counter() - t_start
            if target is not None and events["target"] is None and cost < threshold:
                events["target"] = time.perf_counter() - t_start
            progress.iterations += 1
            progress.best_cost = cost + tol if math.isfinite(cost) else math.inf  # worst case
            events["stopped"] = bool(stop(progress))
            return events["stopped"]

        ptc = ob.PlannerTerminationCondition(poll)
        left = remaining_s(stop)
        limit = None if math.isinf(left) else left
        if limit is not None:  # the C++ clock as well, in case a Python poll is late
            ptc = ob.plannerOrTerminationCondition(ptc, ob.timedPlannerTerminationCondition(max(left, 1e-4)))
        t_setup = t_start - t_setup
        explored = None
        if full is None:
            planner.solve(ptc)
        else:
            r, c = point_cell(start)
            if allowed[r, c]:  # masked phase (an invalid start would be dropped by OMPL for good)
                planner.solve(ob.plannerOrTerminationCondition(
                    ptc, ob.timedPlannerTerminationCondition(float(self.explore_after_s))))
            over = limit is not None and remaining_s(stop) <= 0
            if not pdef.hasExactSolution() and not events.get("stopped") and not over:
                explored = time.perf_counter() - t_start
                allowed[...] = full  # same tree, same checkers: the mask is lifted
                planner.solve(ptc)
        t_plan = time.perf_counter() - t_start

        cost = planner.bestCost().value()
        solved = pdef.hasExactSolution() and math.isfinite(cost)
        # RRT* returns as soon as the threshold is met, before ``poll`` runs again
        if solved and events["first"] is None:
            events["first"] = t_plan
        if solved and target is not None and events["target"] is None and cost < threshold:
            events["target"] = t_plan
        vertices = None
        if remaining_s(stop) > 0:  # the tree's size costs a copy of it: not past the deadline
            data = ob.PlannerData(si)
            planner.getPlannerData(data)
            vertices = int(data.numVertices())
        stats = {
            "time_to_first_s": events["first"], "time_to_target_s": events["target"],
            "final_cost": cost if solved else None, "iterations": int(planner.numIterations()),
            "vertices": vertices, "motion_checks": validator.checks,
            "timings": {"setup": t_setup, "plan": t_plan},
        }
        if full is not None:
            stats["explored_after_s"] = explored  # None: solved (or stopped) inside the mask
        if target is not None:
            stats["target_reached"] = False
        if not solved:
            return None, stats

        omp_path = pdef.getSolutionPath()
        if self.simplify and remaining_s(stop) > 0:
            t_simp = time.perf_counter()
            og.PathSimplifier(si).simplify(omp_path, min(remaining_s(stop), 1e9))
            stats["timings"]["simplify"] = time.perf_counter() - t_simp
        pts = np.array([[omp_path.getState(i)[0], omp_path.getState(i)[1]]
                        for i in range(omp_path.getStateCount())], dtype=float)
        path = _close_to_goal(allowed if full is None else full, pts, start, goal)
        if path is None:
            stats["reason"] = "no path vertex near the goal sees the exact goal"
        return path, stats

    def _result(self, status, t0, timings, info, region_px=None, path=None) -> PlanResult:
        timings = dict(timings, total=time.perf_counter() - t0)
        kw = {} if path is None else {"path": path}
        return PlanResult(status, planner=self.name, region_px=region_px, timings=timings,
                          info=info, **kw)


def _close_to_goal(allowed: np.ndarray, pts: np.ndarray, start, goal) -> np.ndarray | None:
    """Path from exactly ``start`` to exactly ``goal``.

    OMPL stops within the goal tolerance; the exact goal is appended after the latest vertex that
    sees it (normally the last one; going back only shortens the path), or reached from the last
    vertex by local A* when none sees it.
    """
    pts = pts.copy()
    pts[0] = start
    g = np.asarray(goal, dtype=float)
    if np.array_equal(pts[-1], g):
        return pts
    for k in range(len(pts) - 1, -1, -1):
        if line_of_sight(allowed, tuple(pts[k]), tuple(g)):
            return np.vstack([pts[: k + 1], g[None]])
    # No vertex sees the goal: OMPL's goal region is a disc, and near an obstacle corner the
    # disc can reach round it. Join the last vertex to the goal by a short local A* instead.
    chain = local_astar(allowed, pts[-1], g, margin=_GOAL_JOIN_MARGIN_PX)
    if chain is None:
        return None
    out = np.vstack([pts, chain, g[None]])  # chain runs between pixel centres
    keep = np.r_[True, np.any(np.diff(out, axis=0) != 0, axis=1)]
    return out[keep]


def reference_length(free: np.ndarray, start, goal) -> float:
    """Any-angle (Theta*) length on the full map: what the "target" protocol refers to."""
    from cprpn.search.anyangle import theta_star

    res = theta_star(free, start, goal)
    if not res.found:  # connectivity was checked first; Theta* agrees with it
        raise ConfigError("no reference path between start and goal; give reference_length")
    return float(res.length)
