"""OMPL RRT* / Informed RRT* / BIT* in Reeds–Shepp (car) or Dubins (dubins) space: the
``rs-rrtstar`` family, on the full map or with a region as the sampling restriction
(``rs-rrtstar-masked``: the reference point stays inside the mask, e.g. CP-RPN's corridor).

State validity is the exact footprint check grown by the most any footprint point can move
between two checked states (:func:`cprpn.kinematics.collision.grown_footprint_hits`), and OMPL's
discrete motion validator checks every curve at ``SAMPLE_STEP_PX`` of reference travel: so every
tree edge, hence the returned path, is collision-free for the continuous motion, not only at its
samples. The path is sampled back at half a pixel with the project's curves (OMPL's own
interpolation, :mod:`cprpn.kinematics.curves`) into [x, y, θ, direction] poses.

Stop conditions, seeding and the cost-threshold trick are those of
:class:`cprpn.planning.sampling.OMPLPlanner` (see its module docstring).
"""
from __future__ import annotations

import math
import time

import numpy as np
from ompl import base as ob
from ompl import geometric as og

from cprpn.errors import ConfigError
from cprpn.kinematics.space import SAMPLE_STEP_PX, StateSpace, wrap_angle_atan2
from cprpn.maps.grid import DEFAULT_RESOLUTION_M
from cprpn.planning.base import INVALID, NOT_FOUND, OK, REASON_KEY, TIMEOUT, PlannerBase, PlanResult
from cprpn.planning.capabilities import Capabilities
from cprpn.planning.problem import Problem
from cprpn.planning.sampling import _seed_ompl
from cprpn.planning.stop import DEFAULT_BUDGET_S, Progress, StopCondition, remaining_s, time_limit

ALGORITHMS = {"rrtstar": og.RRTstar, "informed-rrtstar": og.InformedRRTstar, "bitstar": og.BITstar}
GOAL_TOLERANCE_PX = 1.0   # a tree state this close (SE(2) distance) to the goal pose reaches it


class KinematicOMPLPlanner(PlannerBase):
    """OMPL in ``ReedsSheppStateSpace`` / ``DubinsStateSpace`` for the problem's car or dubins
    robot; ``masked`` planners read ``problem.restriction``, grown by ``corridor_grow`` x
    (turning radius + circumscribed radius) as Hybrid-A*'s corridor (the reference point stays
    inside).
    Names: ``rs-rrtstar``, ``rs-informed-rrtstar``, ``rs-bitstar`` (+ ``-masked``); the model
    (Reeds–Shepp or Dubins) is the problem's robot's."""

    capabilities = Capabilities(kinematic=True, sampling=True, protocols=True)

    def __init__(self, algorithm: str = "rrtstar", masked: bool = False, seed: int = 0,
                 range_px: float | None = None, corridor_grow: float = 1.0) -> None:
        if algorithm not in ALGORITHMS:
            raise ConfigError(f"unknown OMPL algorithm {algorithm!r}; choose one of: {', '.join(ALGORITHMS)}")
        if range_px is not None and not (math.isfinite(range_px) and range_px > 0):
            raise ConfigError(f"range_px must be a positive number, got {range_px!r}")
        if not (math.isfinite(corridor_grow) and corridor_grow >= 0):
            raise ConfigError(f"corridor_grow must be a number >= 0, got {corridor_grow!r}")
        self.algorithm, self.masked, self.seed, self.range_px = algorithm, bool(masked), int(seed), range_px
        self.corridor_grow = float(corridor_grow)
        self.name = "rs-" + algorithm + ("-masked" if masked else "")
        self.region_role = "restriction" if masked else None

    def proposal_view(self, problem: Problem, view_factor: float | None = None,
                      stop: StopCondition | None = None) -> Problem:
        """As Hybrid-A*'s: the robot's C-space projection (:func:`cprpn.planning.hybrid.cspace_view`)."""
        from cprpn.planning.hybrid import cspace_view, view_block

        return cspace_view(problem, view_block(problem, view_factor), stop)

    def default_stop(self) -> StopCondition:
        return time_limit(DEFAULT_BUDGET_S)

    def _solve(self, problem: Problem, stop: StopCondition | None) -> PlanResult:
        from cprpn.kinematics.collision import footprint_shape_px, grown_footprint_hits, pose_collides

        t0 = time.perf_counter()
        robot = problem.robot
        if robot is None or robot.model not in ("car", "dubins"):
            return self.failed(INVALID, f"{self.name} needs a car or dubins robot (Problem(..., robot=))", t0)
        if self.masked and problem.restriction is None:
            return self.failed(INVALID, f"planner {self.name!r} needs a restriction (a region mask)", t0)
        try:
            start, goal = problem.start_pose, problem.goal_pose
        except ConfigError as e:
            return self.failed(INVALID, str(e), t0)
        res = problem.resolution or DEFAULT_RESOLUTION_M
        free = problem.free
        for name, p in (("start", start), ("goal", goal)):
            if pose_collides(free, robot.footprint, res, *p):
                return self.failed(INVALID, f"{name} pose: the footprint overlaps an obstacle", t0)
        sspace = StateSpace(robot, res)
        r_px = sspace.turning_radius_px
        shape = footprint_shape_px(robot.footprint, res)
        allowed = free
        if self.masked:  # grown as Hybrid-A*'s corridor; the ends belong to it
            from cprpn.planning.hybrid import grow_region

            allowed = free & grow_region(problem.restriction, self.corridor_grow * (r_px + shape[4]),
                                         (start[:2], goal[:2]), stop)
        # between two checked states a footprint point moves at most step + rho * step / R
        margin = 0.5 * SAMPLE_STEP_PX * (1.0 + shape[4] / r_px) + 0.01
        h, w = free.shape

        def valid(s) -> bool:
            x, y, th = s.getX(), -s.getY(), s.getYaw()
            r, c = int(math.floor(y + 0.5)), int(math.floor(x + 0.5))
            if not (0 <= r < h and 0 <= c < w and allowed[r, c]):
                return False
            return not grown_footprint_hits(free, shape, x, y, th, margin)

        space = sspace.ompl_space()
        bounds = ob.RealVectorBounds(2)
        bounds.setLow(0, -0.5)
        bounds.setHigh(0, w - 0.5)
        bounds.setLow(1, -(h - 0.5))  # OMPL's y is up: pixel row y is -y
        bounds.setHigh(1, 0.5)
        space.setBounds(bounds)
        _seed_ompl(self.seed)
        si = ob.SpaceInformation(space)
        si.setStateValidityChecker(valid)
        si.setStateValidityCheckingResolution(SAMPLE_STEP_PX / space.getMaximumExtent())
        si.setup()
        pdef = ob.ProblemDefinition(si)
        sa, sb = si.allocState(), si.allocState()
        for st, (x, y, th) in ((sa, start), (sb, goal)):
            st.setXY(float(x), -float(y))
            st.setYaw(float(th))
        if not valid(sa) or not valid(sb):
            return self.failed(NOT_FOUND, "start or goal pose has no room for the motion check's margin"
                               + (" or lies outside the mask" if self.masked else ""), t0)
        pdef.setStartAndGoalStates(sa, sb, GOAL_TOLERANCE_PX)
        objective = ob.PathLengthOptimizationObjective(si)
        target = stop.cost_target()
        threshold = math.inf if stop.wants_first() else (max(target - GOAL_TOLERANCE_PX, 0.0)
                                                           if target is not None else 0.0)
        objective.setCostThreshold(ob.Cost(threshold))
        pdef.setOptimizationObjective(objective)
        planner = ALGORITHMS[self.algorithm](si)
        if self.range_px is not None and hasattr(planner, "setRange"):
            planner.setRange(float(self.range_px))
        planner.setProblemDefinition(pdef)
        planner.setup()
        events: dict = {"first": None, "target": None}
        progress = Progress()
        t_start = time.perf_counter()

        def poll() -> bool:
            cost = planner.bestCost().value() if hasattr(planner, "bestCost") else math.inf
            if events["first"] is None and math.isfinite(cost):
                events["first"] = time.perf_counter() - t_start
            if target is not None and events["target"] is None and cost < threshold:
                events["target"] = time.perf_counter() - t_start
            progress.iterations += 1
            progress.best_cost = cost + GOAL_TOLERANCE_PX if math.isfinite(cost) else math.inf
            return bool(stop(progress))

        ptc = ob.PlannerTerminationCondition(poll)
        left = remaining_s(stop)
        if math.isfinite(left):
            ptc = ob.plannerOrTerminationCondition(ptc, ob.timedPlannerTerminationCondition(max(left, 1e-4)))
        planner.solve(ptc)
        t_plan = time.perf_counter() - t_start
        info = {"seed": self.seed, "time_to_first_s": events["first"], "time_to_target_s": events["target"],
                "turning_radius_px": r_px}
        timings = {"plan": t_plan}
        if not pdef.hasExactSolution():
            info[REASON_KEY] = "stop condition fired before any solution"
            return PlanResult(TIMEOUT, planner=self.name, timings=timings, info=info)
        if events["first"] is None:
            events["first"] = info["time_to_first_s"] = t_plan
        states = pdef.getSolutionPath()
        vertices = [(s.getX(), -s.getY(), s.getYaw()) for s in (states.getState(i) for i in range(states.getStateCount()))]

        def hop_free(poses: np.ndarray) -> bool:
            probe = si.allocState()
            for x, y, th in poses[:, :3]:
                probe.setXY(float(x), -float(y))
                probe.setYaw(float(th))
                if not valid(probe):
                    return False
            return True

        poses = self._poses(robot.model, r_px, vertices, goal, hop_free)
        if poses is None:
            info[REASON_KEY] = "the last tree state does not join the exact goal pose collision-free"
            return PlanResult(NOT_FOUND, planner=self.name, timings=timings, info=info)
        length = float(np.sum(np.hypot(*np.diff(poses[:, :2], axis=0).T)))
        info["length_px"] = length
        info["cusps"] = int(np.count_nonzero(np.diff(poses[:, 3]) != 0))
        if target is not None:
            info["target_reached"] = bool(length <= target + 1e-9)
            if info["target_reached"] and events["target"] is None:
                info["time_to_target_s"] = t_plan
        region_px = None if problem.restriction is None else int(np.count_nonzero(allowed))
        return PlanResult(OK, poses[:, :2].copy(), planner=self.name, region_px=region_px, timings=timings,
                          info=info, poses=poses)

    def _poses(self, model: str, r_px: float, vertices: list, goal, hop_free) -> np.ndarray | None:
        """The tree path's curves sampled at half a pixel, ending exactly at ``goal``: the last
        vertex (within the goal tolerance) is joined by one more curve, checked here with the
        same margin rule (``hop_free``; None when it collides)."""
        from cprpn.kinematics.curves import sample_curve

        pts = [tuple(v) for v in vertices]
        if math.hypot(pts[-1][0] - goal[0], pts[-1][1] - goal[1]) > 1e-9 or abs(pts[-1][2] - goal[2]) > 1e-9:
            pts.append(tuple(goal))
        pieces = []
        for i, (a, b) in enumerate(zip(pts[:-1], pts[1:])):
            seg = sample_curve(model, r_px, a, b, SAMPLE_STEP_PX)
            if i == len(pts) - 2 and len(pts) > len(vertices) and not hop_free(seg):
                return None
            pieces.append(seg if not pieces else seg[1:])
        if not pieces:
            return None
        out = np.concatenate(pieces)
        out[:, 2] = wrap_angle_atan2(out[:, 2])
        out[0, 3] = out[1, 3] if len(out) > 1 else 1.0
        return out
