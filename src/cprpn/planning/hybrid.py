"""``hybrid-astar``: full-map Hybrid-A* for car-like (Reeds–Shepp) and forward-only (Dubins) robots.

The search itself is :mod:`cprpn.search.hybrid_astar` (numba); this module poses it: the robot's
conservative pose-validity maps per heading bin (:func:`cprpn.kinematics.collision.pose_valid_maps`;
a half-pixel step is certified by the 2 x 2 pixel block it spans, for both ends' bins), the 2-D
obstacle heuristic (an exact distance field from the goal on the map inflated by the footprint's
inscribed radius: admissible), analytic expansion towards the exact goal pose with a Reeds–Shepp /
Dubins curve (:mod:`cprpn.kinematics.curves`, OMPL's state spaces) between chunks of expansions,
and the deadline (checked between chunks; the kernel also polls the deadline's flag).

The result's ``poses`` are [x, y, θ, direction] pixel rows at most half a pixel apart (θ the body
heading, direction +1 forward / −1 reverse); ``path`` is their (x, y).
"""
from __future__ import annotations

import math
import time

import numpy as np

from cprpn.errors import ConfigError
from cprpn.maps.grid import DEFAULT_RESOLUTION_M, inflate_mask
from cprpn.planning.base import INVALID, NOT_FOUND, OK, REASON_KEY, TIMEOUT, PlannerBase, PlanResult
from cprpn.planning.problem import Problem
from cprpn.planning.stop import Progress, StopCondition, kernel_flag
from cprpn.search.astar import distance_field
from cprpn.search.hybrid_astar import SAMPLE_PX, hybrid_core, poses_ok, trace

DEFAULT_HEADINGS = 72
CHUNK = 512            # expansions between deadline checks and analytic-expansion tries
MAX_NODES = 4_000_000  # continuous poses kept (the node index itself is map-sized and lazy)


class HybridAStarPlanner(PlannerBase):
    """Hybrid-A* on the full map for the problem's robot (``car`` or ``dubins``).

    ``headings``: heading bins (72: 5°). ``reverse_penalty`` multiplies reverse arc length,
    ``change_penalty`` (px) is added at each change of direction, ``steer_penalty`` is the share
    added to a turning arc's length (Smac's non-straight penalty), ``heuristic_weight`` > 1 trades
    optimality for speed (length <= weight x optimum for these costs).
    """

    name = "hybrid-astar"
    kinematic = True

    def __init__(self, headings: int = DEFAULT_HEADINGS, reverse_penalty: float = 2.0,
                 change_penalty: float = 2.0, steer_penalty: float = 0.05,
                 heuristic_weight: float = 1.0, goal_tolerance_px: float = 1.0,
                 goal_tolerance_rad: float = 0.05) -> None:
        if isinstance(headings, bool) or not isinstance(headings, int) or headings < 8:
            raise ConfigError(f"headings must be an integer >= 8, got {headings!r}")
        for name, v, lo in (("reverse_penalty", reverse_penalty, 1.0), ("heuristic_weight", heuristic_weight, 1.0),
                            ("change_penalty", change_penalty, 0.0), ("steer_penalty", steer_penalty, 0.0)):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= lo):
                raise ConfigError(f"{name} must be a number >= {lo:g}, got {v!r}")
        self.headings = headings
        self.reverse_penalty, self.change_penalty = float(reverse_penalty), float(change_penalty)
        self.steer_penalty, self.heuristic_weight = float(steer_penalty), float(heuristic_weight)
        self.goal_tolerance_px, self.goal_tolerance_rad = float(goal_tolerance_px), float(goal_tolerance_rad)

    def _solve(self, problem: Problem, stop: StopCondition | None) -> PlanResult:
        from cprpn.kinematics.collision import lookup_valid, pose_collides, pose_valid_maps

        t0 = time.perf_counter()
        robot = problem.robot
        if robot is None or robot.model not in ("car", "dubins"):
            return self.failed(INVALID, "hybrid-astar needs a car or dubins robot (Problem(..., robot=))", t0)
        try:
            start, goal = problem.start_pose, problem.goal_pose
        except ConfigError as e:
            return self.failed(INVALID, str(e), t0)
        res = problem.resolution or DEFAULT_RESOLUTION_M
        for name, (x, y, th) in (("start", start), ("goal", goal)):
            if pose_collides(problem.free, robot.footprint, res, x, y, th):
                return self.failed(INVALID, f"{name} pose: the footprint overlaps an obstacle", t0)
        tm: dict[str, float] = {}
        t = time.perf_counter()
        valid = pose_valid_maps(problem.free, robot.footprint, res, self.headings)
        for name, (x, y, th) in (("start", start), ("goal", goal)):
            if not lookup_valid(valid, x, y, th):  # exactly free, but not certifiable at this grid
                return self.failed(NOT_FOUND, f"{name} pose is too close to an obstacle for the "
                                              f"conservative per-heading-bin check", t0)
        tm["collision_maps"] = time.perf_counter() - t
        t = time.perf_counter()
        h2d = self._heuristic(problem, robot, res)
        tm["heuristic"] = time.perf_counter() - t
        search = HybridSearch(valid, h2d, start, goal, robot, res, self, stop)
        t = time.perf_counter()
        poses, how = search.run()
        tm["search"] = time.perf_counter() - t
        info = {"expanded": search.expanded, "headings": self.headings, "goal_reached_by": how,
                "turning_radius_px": search.r_px}
        if poses is None:
            # an exhausted search is no proof: its motions and its collision check are
            # discretised and conservative, so a path it cannot see may exist (NOT_FOUND)
            status = {"stopped": TIMEOUT, "full": TIMEOUT, "exhausted": NOT_FOUND}[how]
            info[REASON_KEY] = {"stopped": "stop condition fired before a path was found",
                                "exhausted": "the search's motion primitives reach no pose from which "
                                             "the goal is reached",
                                "full": f"the search ran out of its {MAX_NODES} node slots"}[how]
            return PlanResult(status, planner=self.name, timings=tm, info=info)
        info["cusps"] = int(np.count_nonzero(np.diff(poses[:, 3]) != 0))
        return PlanResult(OK, poses[:, :2].copy(), planner=self.name, timings=tm, info=info, poses=poses)

    def _heuristic(self, problem: Problem, robot, res: float) -> np.ndarray:
        """Flat (H*W) exact 8-connected distance to the goal on the map inflated by the
        footprint's inscribed radius (admissible: the reference point keeps that clearance)."""
        r_px = robot.footprint.inscribed_radius_m / res
        free = problem.free
        inflated = ~inflate_mask(~free, max(r_px - 1.0, 0.0)) if r_px > 1.0 else free
        gr, gc = int(math.floor(problem.goal[1] + 0.5)), int(math.floor(problem.goal[0] + 0.5))
        if not inflated[gr, gc]:
            inflated = free
        return np.ascontiguousarray(distance_field(inflated, problem.goal).reshape(-1))


class HybridSearch:
    """One resumable Hybrid-A* search: chunks of kernel expansions, analytic expansion between."""

    def __init__(self, valid, h2d, start, goal, robot, res: float, planner: HybridAStarPlanner,
                 stop: StopCondition | None) -> None:
        n_bins, h, w = valid.shape
        self.valid, self.h2d, self.robot = valid, h2d, robot
        self.start, self.goal = np.asarray(start, float), np.asarray(goal, float)
        self.r_px = robot.turning_radius_m / res
        # an arc turns by a whole number of heading bins and is at least 1.5 px long
        k = max(1, math.ceil(1.5 / (self.r_px * 2 * math.pi / n_bins)))
        arc = self.r_px * k * 2 * math.pi / n_bins
        self.params = np.array([self.r_px, arc, n_bins, 1.0 if robot.model == "car" else 0.0,
                                planner.reverse_penalty, planner.change_penalty, planner.steer_penalty,
                                planner.heuristic_weight, planner.goal_tolerance_px,
                                planner.goal_tolerance_rad], np.float64)
        cap = min(MAX_NODES, n_bins * h * w)
        self.slot_of = np.zeros(n_bins * h * w, np.int32)  # lazily mapped: touched pages only
        self.nx, self.ny, self.nth, self.ng = (np.empty(cap) for _ in range(4))
        self.nparent = np.empty(cap, np.int64)
        self.ndir = np.empty(cap, np.int8)
        self.nclosed = np.empty(cap, np.uint8)
        self.hk, self.hv = np.empty(4 * cap), np.empty(4 * cap, np.int64)
        self.state = np.array([0, 0, 0, -1, -1, 0], np.int64)
        self.stop, self.flag = stop, kernel_flag(stop)
        self.progress = Progress()
        self.expanded = 0
        self.chunk = CHUNK
        self._seed()

    def _seed(self) -> None:
        x, y, th = self.start
        n_bins, h, w = self.valid.shape
        self.nx[0], self.ny[0], self.nth[0], self.ng[0] = x, y, th, 0.0
        self.nparent[0], self.ndir[0], self.nclosed[0] = 0, 1, 0
        node = (int(math.floor(y + 0.5)) * w + int(math.floor(x + 0.5))) * n_bins + \
            int(math.floor(th / (2 * math.pi / n_bins) + 0.5)) % n_bins
        self.slot_of[node] = 1
        self.hk[0], self.hv[0] = 0.0, 0
        self.state[:] = [1, 1, 1, -1, -1, 0]

    def run(self) -> tuple[np.ndarray | None, str]:
        """(poses, how the goal was reached) or (None, "stopped" | "exhausted" | "full")."""
        curve = self._analytic(self.start)  # the start may see the goal by one curve
        if curve is not None:
            return curve, "analytic"
        while True:
            self.expanded += int(hybrid_core(self.valid, self.h2d, self.goal, self.params, self.slot_of,
                                             self.nx, self.ny, self.nth, self.ng, self.nparent, self.ndir,
                                             self.nclosed, self.hk, self.hv, self.state, self.chunk, self.flag))
            if self.state[3] >= 0:
                return self._trace(int(self.state[3])), "search"
            last = int(self.state[4])
            if last >= 0:
                pose = np.array([self.nx[last], self.ny[last], self.nth[last]])
                curve = self._analytic(pose)
                if curve is not None:
                    head = self._trace(last)
                    return np.concatenate([head, curve[1:]]), "analytic"
                # try more often close to the goal (Dolgov: "every N expansions", N shrinking)
                self.chunk = int(np.clip(math.hypot(*(pose[:2] - self.goal[:2])) / self.r_px * 16, 16, CHUNK))
            if self.state[1] == 3:
                return None, "full"
            if self.state[1] == 2:
                return None, "exhausted"
            self.progress.iterations += 1
            if self.stop is not None and self.stop(self.progress):
                return None, "stopped"

    def _trace(self, slot: int) -> np.ndarray:
        out = trace(self.nx, self.ny, self.nth, self.ndir, self.nparent, slot, self.params,
                    int(self.state[2]) + 1)
        if len(out) > 1:
            out[0, 3] = out[1, 3]
        return out

    def _analytic(self, pose: np.ndarray) -> np.ndarray | None:
        """The Reeds–Shepp / Dubins curve from ``pose`` to the goal when it is collision-free."""
        from cprpn.kinematics.collision import lookup_valid
        from cprpn.kinematics.curves import sample_curve

        coarse = sample_curve(self.robot.model, self.r_px, tuple(pose), tuple(self.goal), 4 * SAMPLE_PX)
        if not all(lookup_valid(self.valid, x, y, th) for x, y, th in coarse[:, :3]):
            return None  # most curves hit something: a quarter of the samples rejects them
        curve = sample_curve(self.robot.model, self.r_px, tuple(pose), tuple(self.goal), SAMPLE_PX)
        if len(curve) == 0 or not poses_ok(self.valid, np.ascontiguousarray(curve[:, :3])):
            return None
        return curve
