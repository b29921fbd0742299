"""``hybrid-astar``: Hybrid-A* for car-like (Reeds–Shepp) and forward-only (Dubins) robots, on
the full map or inside a corridor (``cprpn-hybrid``: CP-RPN's proposal through the
propose-then-plan composition).

The search itself is :mod:`cprpn.search.hybrid_astar` (numba); this module poses it:

- collision: the conservative per-(cell, heading bin) pose validity of
  :mod:`cprpn.kinematics.collision`, computed lazily for the cells the search touches (a
  half-pixel step is certified by the 2 x 2 pixel block it spans, for both ends' bins), exact
  next to the start and the goal (so a tight start or goal stays reachable);
- heuristic: max(Euclidean, the obstacle-free Reeds–Shepp / Dubins length from a lookup table,
  the exact 2-D distance from the goal through the pixels where the footprint fits at some
  heading — inside the corridor only when there is one), the last computed lazily
  (:mod:`cprpn.search.lazy_heuristic`: a resumable 2-D A* from the goal, run as far as the
  search's queries need, so its cost follows the search, not the crop);
- analytic expansion towards the exact goal pose with a Reeds–Shepp / Dubins curve
  (:mod:`cprpn.kinematics.curves`, OMPL's state spaces) between chunks of expansions;
- the deadline: every stage that scales with the map (run lengths, C-space projections, the
  proposer's view, a corridor's growth, the curve table's build) polls the deadline's flag or
  checks it between bands, and the search polls it in its kernel (and its lazy 2-D heuristic
  search) and between chunks, so a short limit is met on any map size;
- memory that follows the search: the node table, the node slots, the validity memo and the
  2-D heuristic's heap grow with what the search touches (never map x headings); the crop-sized
  arrays (the heuristic's distances and flags, run lengths) are estimated before they are
  allocated, and a search that would not fit in the
  memory available is refused with ResourceLimitError (one line) instead of dying in numpy.

With a corridor the search runs on the corridor grown by what the robot needs beyond a point
(its turning radius and footprint), on the crop of the map that holds it, and climbs a ladder
when that fails: rung 1 grows it three times as far and adds the 2-D shortest path (a bridge),
rung 2 is the full map — complete as far as the full-map search is. Under a deadline rungs 0 and
1 each stop after RUNG_TIME_SHARE of the time left, so a corridor that is hard for the car
leaves time for the full map.

The result's ``poses`` are [x, y, θ, direction] pixel rows at most half a pixel apart (θ the body
heading, direction +1 forward / −1 reverse); ``path`` is their (x, y).
"""
from __future__ import annotations

import math
import time

import numpy as np

from cprpn.errors import ConfigError, ResourceLimitError
from cprpn.kinematics.space import DEFAULT_HEADING_BINS, SAMPLE_STEP_PX, TWO_PI, StateSpace
from cprpn.maps.grid import DEFAULT_RESOLUTION_M, inflate_mask
from cprpn.planning.base import INVALID, NOT_FOUND, OK, REASON_KEY, TIMEOUT, PlannerBase, PlanResult
from cprpn.planning.capabilities import Capabilities
from cprpn.planning.problem import Problem
from cprpn.planning.stop import Progress, StopCondition, deadline_of, kernel_flag, remaining_s
from cprpn.search.astar import astar, distance_field
from cprpn.search.hybrid_astar import (
    _FULL, _DONE, _find, each_pose_ok, hybrid_core, poses_ok, rehash, trace,
)

DEFAULT_HEADINGS = DEFAULT_HEADING_BINS
CHUNK = 512            # expansions between deadline checks and analytic-expansion tries
MAX_NODES = 1 << 22    # continuous poses kept at most (the arrays start small and double)
START_NODES = 1 << 14  # ... and at first
NODE_BYTES = 130       # per node slot: pose, g, parent, direction, flags, 4 heap and 2 table entries
CROP_BYTES_PER_PX = 16  # per pixel of a search's crop: the lazy heuristic's distances and flags
#                        (9), run lengths (4), crop and corridor masks (2), memo index (1/16)
GROW_BAND = 512        # rows per band of a corridor's growth (the deadline is checked between bands)
TABLE_RADII = 4        # the curve-length table spans +-4 turning radii (beyond: Euclidean)
MAX_TABLE_PX = 96      # ... and at most this many pixels (a 193 x 193 x bins float32 table)
RUNG_TIME_SHARE = 0.4  # a corridor rung may use this share of the time left, then the next rung plans
NEAR_ENDS = 2.0        # exact checks within this many circumscribed radii (+1 px) of start/goal
COARSE_PX = 2.0        # the analytic curve's cheap first pass: poses this far apart, alone
NO_TABLE = np.zeros((1, 1, 1), np.float32)
VIEW_CSPACE_SIDE = 480  # px: a larger map's C-space view is projected on blocks (proposer's factor unknown)
VIEW_BLOCK_SHARE = 0.5  # ... else on blocks of half the proposer's view pixel (see view_block)
HEURISTIC_BINS = 16    # coarse bins for the heuristic's C-space projection (see _Setup._heuristic)
# private switch: True computes the 2-D heuristic eagerly, the whole crop's projection and field
# before the search (the code before the lazy heuristic, kept for tests and measurements; its
# crop-sized arrays, ~20 bytes a pixel, exceed CROP_BYTES_PER_PX)
_EAGER_HEURISTIC = False


class HybridAStarPlanner(PlannerBase):
    """Hybrid-A* for the problem's robot (``car`` or ``dubins``), on the full map or in the
    problem's corridor (its role: ``corridor``; the ladder leaves it to stay complete).

    ``headings``: heading bins (72: 5°). ``reverse_penalty`` multiplies reverse arc length,
    ``change_penalty`` (px) is added at each change of direction, ``steer_penalty`` is the share
    added to a turning arc's length (Smac's non-straight penalty), ``heuristic_weight`` > 1 trades
    optimality for speed (length <= weight x optimum for these costs). ``corridor_grow``: how far
    a corridor is grown, in units of (turning radius + circumscribed radius).
    """

    name = "hybrid-astar"
    capabilities = Capabilities(kinematic=True, weighted=True)
    region_role = "corridor"

    def __init__(self, headings: int = DEFAULT_HEADINGS, reverse_penalty: float = 2.0,
                 change_penalty: float = 2.0, steer_penalty: float = 0.05,
                 heuristic_weight: float = 1.0, goal_tolerance_px: float = 1.0,
                 goal_tolerance_rad: float = 0.05, corridor_grow: float = 1.0) -> None:
        if isinstance(headings, bool) or not isinstance(headings, int) or headings < 8:
            raise ConfigError(f"headings must be an integer >= 8, got {headings!r}")
        for name, v, lo in (("reverse_penalty", reverse_penalty, 1.0), ("heuristic_weight", heuristic_weight, 1.0),
                            ("change_penalty", change_penalty, 0.0), ("steer_penalty", steer_penalty, 0.0),
                            ("corridor_grow", corridor_grow, 0.0)):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= lo):
                raise ConfigError(f"{name} must be a number >= {lo:g}, got {v!r}")
        self.headings = headings
        self.reverse_penalty, self.change_penalty = float(reverse_penalty), float(change_penalty)
        self.steer_penalty, self.heuristic_weight = float(steer_penalty), float(heuristic_weight)
        self.goal_tolerance_px, self.goal_tolerance_rad = float(goal_tolerance_px), float(goal_tolerance_rad)
        self.corridor_grow = float(corridor_grow)

    def proposal_view(self, problem: Problem, view_factor: float | None = None,
                      stop: StopCondition | None = None) -> Problem:
        """The problem a point-robot proposer sees for this robot: the map where its reference
        point fits at some heading (a corridor through gaps only a point fits is no use), on
        blocks of :func:`view_block` pixels."""
        return cspace_view(problem, view_block(problem, view_factor), stop)

    def _solve(self, problem: Problem, stop: StopCondition | None) -> PlanResult:
        from cprpn.kinematics.collision import pose_collides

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
        setup = _Setup(problem, robot, res, self.headings, stop)
        tm["setup"] = time.perf_counter() - t
        if problem.corridor is None:
            return self._search(setup, None, stop, tm, rung=None)
        grow = self.corridor_grow * (setup.r_px + setup.rho_px)
        ends = (setup.start[:2], setup.goal[:2])
        rungs = [lambda: grow_region(problem.corridor, grow, ends, stop),
                 lambda: grow_region(problem.corridor, 3 * grow, ends, stop) | _bridge(setup, grow, stop),
                 lambda: None]
        result = None
        for rung, region in enumerate(rungs):
            result = self._search(setup, region, stop, tm, rung)
            if result.status != NOT_FOUND:
                return result
        return result

    def _search(self, setup: _Setup, region, stop: StopCondition | None, tm: dict, rung: int | None) -> PlanResult:
        """One search on the full map (``region`` None) or inside ``region()`` (a bool mask of
        the reference point's cells), on the crop of the map that holds it."""
        label = "" if rung is None else f"_rung{rung}"
        t = time.perf_counter()
        allowed = region() if callable(region) else region
        col, heuristic, box = setup.context(allowed, self.name, stop)
        tm["heuristic" + label] = time.perf_counter() - t  # (lazy: its set-up only, the rest is in the search)
        # a corridor rung has a share of the time left: a corridor the car can only weave
        # through can cost more than the full map (seen: 5 s in a 78,000 px corridor of a 1920²
        # forest against 0.4 s on the full map); the last rung has all of it
        left = remaining_s(stop)
        until = time.perf_counter() + RUNG_TIME_SHARE * left if rung in (0, 1) and math.isfinite(left) else math.inf
        search = HybridSearch(col, heuristic, setup, self, stop, box, until)
        t = time.perf_counter()
        poses, how = search.run()
        tm["search" + label] = time.perf_counter() - t
        info = {"expanded": search.expanded, "headings": self.headings, "goal_reached_by": how,
                "turning_radius_px": setup.r_px}
        region_px = None if allowed is None else int(np.count_nonzero(allowed))
        if poses is None:
            # an exhausted search is no proof: its motions and its collision check are
            # discretised and conservative, so a path it cannot see may exist (NOT_FOUND)
            status = {"stopped": TIMEOUT, "full": TIMEOUT, "exhausted": NOT_FOUND, "rung time": NOT_FOUND}[how]
            where = "in the region" if allowed is not None else ""
            info[REASON_KEY] = {"stopped": "stop condition fired before a path was found",
                                "exhausted": f"the search's motion primitives reach no pose {where} from "
                                             f"which the goal is reached".replace("  ", " "),
                                "full": f"the search ran out of its {MAX_NODES} node slots",
                                "rung time": f"the corridor rung's share ({RUNG_TIME_SHARE:g}) of the time left ran "
                                             f"out"}[how]
            return PlanResult(status, planner=self.name, rung=rung, region_px=region_px, timings=tm, info=info)
        info["cusps"] = int(np.count_nonzero(np.diff(poses[:, 3]) != 0))
        return PlanResult(OK, poses[:, :2].copy(), planner=self.name, rung=rung, region_px=region_px,
                          timings=tm, info=info, poses=poses)


class _Setup:
    """What every search of one problem shares: the robot in pixels, the map's row runs, the
    footprint's kernel runs and its shape in pixels, the curve-length table."""

    def __init__(self, problem: Problem, robot, res: float, n_bins: int, stop: StopCondition | None = None) -> None:
        from cprpn.kinematics.collision import footprint_shape_px, kernel_run_table
        from cprpn.kinematics.curves import curve_length_table

        self.problem, self.robot, self.n_bins, self.res = problem, robot, n_bins, res
        self.space = StateSpace(robot, res, n_bins)
        self.start = np.asarray(problem.start_pose, float)
        self.goal = np.asarray(problem.goal_pose, float)
        self.r_px = self.space.turning_radius_px
        self.rho_px = self.space.circumscribed_radius_px
        self.offsets, self.runs, self.kh = kernel_run_table(robot.footprint, res, n_bins)
        self.h_table = kernel_run_table(robot.footprint, res, HEURISTIC_BINS)  # the heuristic's projection
        self.shape = footprint_shape_px(robot.footprint, res)
        self.free = problem.free
        extent = int(min(MAX_TABLE_PX, math.ceil(TABLE_RADII * self.r_px)))
        self.table = curve_length_table(robot.model, self.r_px, n_bins, extent, deadline_of(stop)) \
            if extent >= 2 else NO_TABLE
        self.near_px = near_ends_px(robot, res)

    def crop_of(self, allowed: np.ndarray | None) -> tuple[int, int, int, int]:
        """(r0, r1, c0, c1): the block holding ``allowed`` and every footprint over it."""
        h, w = self.free.shape
        if allowed is None:
            return 0, h, 0, w
        rows, cols = np.flatnonzero(allowed.any(1)), np.flatnonzero(allowed.any(0))
        m = self.kh + 1
        return max(rows[0] - m, 0), min(rows[-1] + 1 + m, h), max(cols[0] - m, 0), min(cols[-1] + 1 + m, w)

    def context(self, allowed: np.ndarray | None, name: str = "hybrid-astar", stop: StopCondition | None = None):
        """(collision context, 2-D obstacle heuristic (a LazyObstacleHeuristic), crop (r0, c0)) for
        a search in ``allowed``; ResourceLimitError before anything crop-sized is allocated when
        it would not fit."""
        from cprpn.kinematics.collision import free_run_lengths, new_memo

        r0, r1, c0, c1 = self.crop_of(allowed)
        check_search_memory(name, r1 - r0, c1 - c0)
        _check(stop, "the search's crop")
        flag = kernel_flag(stop)
        free = np.ascontiguousarray(self.free[r0:r1, c0:c1])
        inside = np.ones(free.shape, bool) if allowed is None else np.ascontiguousarray(allowed[r0:r1, c0:c1])
        ends = np.array([self.start[0] - c0, self.start[1] - r0, self.goal[0] - c0, self.goal[1] - r0,
                         self.near_px, self.r_px])
        runlen = free_run_lengths(free, flag)
        memo = new_memo(*free.shape, self.n_bins)  # grows with the search (HybridSearch)
        # off the crop counts as occupied (conservative; the crop's margin keeps every footprint
        # over an allowed cell inside it)
        col = (*memo, runlen, self.offsets, self.runs, int(self.kh), inside, free, self.shape, ends)
        return col, self._heuristic(free, runlen, inside, (r0, c0), flag), (r0, c0)

    def _heuristic(self, free: np.ndarray, runlen: np.ndarray, inside: np.ndarray, origin: tuple[int, int],
                   flag: np.ndarray):
        """The exact 8-connected distance to the goal through the pixels where the footprint
        fits at some heading bin (the search's own collision model, projected on the plane),
        inside ``inside``, plus disks about the start and the goal where the search checks
        exactly: a lower bound on the search's path (up to the octile metric's <= 8 % on
        oblique runs), far tighter than the map inflated by the inscribed radius, which lets a
        long car through gaps it only fits sideways. Lazy (:mod:`cprpn.search.lazy_heuristic`):
        nothing is computed here beyond the goal's pixel; the search's kernel resumes the 2-D
        search as it asks, polling ``flag``. With the private switch _EAGER_HEURISTIC, the
        whole crop's projection and field first, as before (both O(crop) passes poll ``flag``)."""
        from cprpn.search.lazy_heuristic import LazyObstacleHeuristic

        ends = [(x - origin[1], y - origin[0]) for x, y in (self.start[:2], self.goal[:2])]
        lazy = LazyObstacleHeuristic(runlen, *self.h_table, inside, ends[0], ends[1], self.near_px, flag)
        return lazy.settle_all(self._field(free, runlen, inside, origin, flag)) if _EAGER_HEURISTIC else lazy

    def _field(self, free: np.ndarray, runlen: np.ndarray, inside: np.ndarray, origin: tuple[int, int],
               flag: np.ndarray) -> np.ndarray:
        """The eager heuristic (before issue 29): the flat field of :meth:`_heuristic` over the
        whole crop, from the projection of every pixel."""
        from cprpn.kinematics.collision import cspace_projection

        ends = [(x - origin[1], y - origin[0]) for x, y in (self.start[:2], self.goal[:2])]
        passable = cspace_projection(free, self.robot.footprint, self.res, HEURISTIC_BINS, ends,
                                     self.near_px, runlen, inside=inside, cancel=flag) & inside
        goal = (self.goal[0] - origin[1], self.goal[1] - origin[0])
        return np.ascontiguousarray(distance_field(passable, goal, cancel=flag).reshape(-1))


def _check(stop: StopCondition | None, stage: str) -> None:
    """Raise DeadlineExceeded naming ``stage`` when ``stop``'s deadline has passed."""
    d = deadline_of(stop)
    if d is not None:
        d.check(stage)


def search_memory_bytes(height: int, width: int) -> int:
    """Estimated bytes of one search on a ``height`` x ``width`` crop before its node arrays
    grow: the crop-sized arrays (CROP_BYTES_PER_PX) and the first node arrays and 2-D heuristic
    heap. Why no heading term: the node table, the validity memo and the heuristic's heap follow
    the search (MAX_NODES bounds the first)."""
    from cprpn.search.lazy_heuristic import HEAP_ENTRY_BYTES, START_HEAP

    return CROP_BYTES_PER_PX * height * width + NODE_BYTES * START_NODES + HEAP_ENTRY_BYTES * START_HEAP


def available_memory_bytes() -> float:
    """Memory this process may still take: the kernel's MemAvailable (inf when unknown)."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return float(line.split()[1]) * 1024
    except OSError:
        pass
    return math.inf


def check_search_memory(name: str, height: int, width: int) -> int:
    """The estimate for a search on a ``height`` x ``width`` crop; ResourceLimitError (one line)
    when it exceeds the memory available, before anything crop-sized is allocated."""
    need = search_memory_bytes(height, width)
    limit = available_memory_bytes()
    if need > limit:
        raise ResourceLimitError(
            f"{name} on a {height} x {width} px map needs about {need / 2 ** 30:.1f} GiB for its heuristic "
            f"and collision maps, above the {limit / 2 ** 30:.1f} GiB of memory available; use a smaller or "
            f"coarser map")
    return need


def near_ends_px(robot, res: float) -> float:
    """How close to the start or the goal a pose is checked exactly (px): NEAR_ENDS
    circumscribed radii and a pixel."""
    return NEAR_ENDS * robot.footprint.circumscribed_radius_m / res + 1.0


def view_block(problem: Problem, view_factor: float | None = None) -> int:
    """Side k (px) of the blocks :func:`cspace_view` projects on for a proposer that sees the
    map at ``view_factor`` map pixels per view pixel: half its view pixel (VIEW_BLOCK_SHARE),
    or, when it does not say, the map's side over VIEW_CSPACE_SIDE. Why half: the projection's
    detail finer than the view is lost in the view, and its cost falls with k²; on whole view
    pixels (k = the factor) a block is blocked by any obstacle under it, which closes gaps the
    car takes (rung 0 on 41 of 50 dense 480² queries and 2 of 10 at 1920², against 48 of 50 and
    8 of 10 at half; 49 of 50 on full-resolution 480² views, which cost 9.1 ms against 4.1)."""
    if view_factor is not None:
        return max(1, int(VIEW_BLOCK_SHARE * view_factor))
    return max(1, max(problem.shape) // VIEW_CSPACE_SIDE)


def cspace_view(problem: Problem, block: int | None = None, stop: StopCondition | None = None) -> Problem:
    """``problem`` for a point robot on its robot's C-space projection (HEURISTIC_BINS bins;
    start and goal kept, with the disks about them the search checks exactly): what a kinematic
    planner gives a point-robot proposer (``ProposeThenPlan``), projected on blocks of ``block``
    x ``block`` pixels (a block free when all its pixels are; None: :func:`view_block`'s side
    rule) and drawn back on the map's pixels. Every O(map) pass polls ``stop``'s deadline."""
    from cprpn.kinematics.collision import add_disks, block_projection, cspace_projection

    robot, res = problem.robot, problem.resolution or DEFAULT_RESOLUTION_M
    free = problem.free
    k = view_block(problem) if block is None else int(block)
    if k < 1:
        raise ConfigError(f"block must be an integer >= 1, got {block!r}")
    near = near_ends_px(robot, res)
    flag = kernel_flag(stop)
    if k == 1:
        proj = cspace_projection(free, robot.footprint, res, HEURISTIC_BINS, cancel=flag)
    else:
        proj = block_projection(free, robot.footprint, res, HEURISTIC_BINS, k, cancel=flag)
    add_disks(proj, free, (problem.start, problem.goal), near)
    return Problem(proj, problem.start, problem.goal, resolution=problem.resolution)


def grow_region(corridor: np.ndarray, grow_px: float, points=(), stop: StopCondition | None = None) -> np.ndarray:
    """The corridor grown by ``grow_px`` (computed on the corridor's crop, in bands of GROW_BAND
    rows with ``stop``'s deadline checked between them), with disks of that radius about
    ``points`` (the start and the goal): where a kinematic robot's reference point may go when
    a point robot's corridor is given. Why grow: the point corridor hugs obstacles a footprint
    cannot, and a turn of radius R swings out by up to R."""
    h, w = corridor.shape
    g = int(math.ceil(grow_px)) + 1
    mask = np.array(corridor, dtype=bool)
    for x, y in points:
        mask[min(max(int(round(y)), 0), h - 1), min(max(int(round(x)), 0), w - 1)] = True
    rows, cols = np.flatnonzero(mask.any(1)), np.flatnonzero(mask.any(0))
    r0, r1, c0, c1 = max(rows[0] - g, 0), min(rows[-1] + 1 + g, h), max(cols[0] - g, 0), min(cols[-1] + 1 + g, w)
    out = np.zeros_like(mask)
    crop = mask[r0:r1, c0:c1]
    if crop.all():  # a whole-map region (a composition without a proposal): nothing to grow
        out[r0:r1, c0:c1] = True
        return out
    for b0 in range(0, r1 - r0, GROW_BAND):  # a band sees every source within g rows of it: exact
        _check(stop, "the corridor's growth")
        b1 = min(b0 + GROW_BAND, r1 - r0)
        lo, hi = max(b0 - g, 0), min(b1 + g, r1 - r0)
        out[r0 + b0:r0 + b1, c0:c1] = inflate_mask(crop[lo:hi], grow_px)[b0 - lo:b1 - lo]
    return out


def _bridge(setup: _Setup, grow_px: float, stop: StopCondition | None = None) -> np.ndarray:
    """The 2-D shortest path (8-connected A*) on the robot's C-space view of the full map
    (:func:`cspace_view`: no gap only a point fits) grown by ``grow_px``: connects a corridor
    that misses the way (empty when no such path exists)."""
    free = cspace_view(setup.problem, stop=stop).free
    d = deadline_of(stop)
    found = astar(free, tuple(setup.start[:2]), tuple(setup.goal[:2]),
                  should_stop=None if d is None else d.expired)
    _check(stop, "the corridor's bridge")
    mask = np.zeros(free.shape, bool)
    if found.found:
        p = found.path.astype(int)
        mask[p[:, 1], p[:, 0]] = True
        mask = grow_region(mask, grow_px, (), stop)
    return mask


class HybridSearch:
    """One resumable Hybrid-A* search: chunks of kernel expansions, analytic expansion between.
    Coordinates inside are the crop's (``box`` = its (r0, c0) on the map). Its node arrays start
    at START_NODES slots and double when the kernel runs short (up to MAX_NODES), and the
    validity memo's tile pool doubles when half used: memory follows the search."""

    def __init__(self, col, heuristic, setup: _Setup, planner: HybridAStarPlanner, stop: StopCondition | None,
                 box: tuple[int, int], until: float = math.inf) -> None:
        h, w = col[7].shape
        n_bins = setup.n_bins
        self.col, self.heuristic, self.setup, self.box = col, heuristic, setup, box
        self.model, self.r_px = setup.robot.model, setup.r_px
        shift = np.array([box[1], box[0], 0.0])
        self.shift = shift
        self.start, self.goal = setup.start - shift, setup.goal - shift
        # an arc turns by a whole number of heading bins and is at least 1.5 px long
        k = max(1, math.ceil(1.5 / (self.r_px * TWO_PI / n_bins)))
        arc = self.r_px * k * TWO_PI / n_bins
        self.params = np.array([self.r_px, arc, n_bins, 1.0 if self.model == "car" else 0.0,
                                planner.reverse_penalty, planner.change_penalty, planner.steer_penalty,
                                planner.heuristic_weight, planner.goal_tolerance_px,
                                planner.goal_tolerance_rad], np.float64)
        self.max_nodes = min(MAX_NODES, n_bins * h * w)
        cap = min(START_NODES, self.max_nodes)
        self.nx, self.ny, self.nth, self.ng = (np.empty(cap) for _ in range(4))
        self.nparent = np.empty(cap, np.int64)
        self.ndir = np.empty(cap, np.int8)
        self.nclosed = np.empty(cap, np.uint8)
        self.hk, self.hv = np.empty(4 * cap), np.empty(4 * cap, np.int64)
        self.keys, self.vals = _node_table(cap)
        self.state = np.array([0, 0, 0, -1, -1, 0], np.int64)
        self.stop, self.flag = stop, kernel_flag(stop)
        self.progress = Progress()
        self.expanded = 0
        self.until = until  # perf_counter time this search gives up at ("rung time")
        self.chunk = CHUNK
        self._seed(w, n_bins)

    def _seed(self, w: int, n_bins: int) -> None:
        x, y, th = self.start
        self.nx[0], self.ny[0], self.nth[0], self.ng[0] = x, y, th, 0.0
        self.nparent[0], self.ndir[0], self.nclosed[0] = 0, 1, 0
        node = (int(math.floor(y + 0.5)) * w + int(math.floor(x + 0.5))) * n_bins + self.setup.space.bin(th)
        e = _find(self.keys, node)
        self.keys[e], self.vals[e] = node + 1, 0
        self.hk[0], self.hv[0] = 0.0, 0
        self.state[:] = [1, 1, 1, -1, -1, 0]

    def nbytes(self) -> int:
        """Bytes held by the search's own arrays (node slots, heap, node table, memo pool, the 2-D
        heuristic's heap)."""
        arrays = (self.nx, self.ny, self.nth, self.ng, self.nparent, self.ndir, self.nclosed, self.hk, self.hv,
                  self.keys, self.vals, self.col[0], self.col[1], self.heuristic.hk, self.heuristic.hv)
        return sum(int(a.nbytes) for a in arrays)

    def _grow(self) -> bool:
        """Double the node slots, the heap and the node table (False at MAX_NODES)."""
        cap = self.nx.shape[0]
        if cap >= self.max_nodes:
            return False
        new = min(2 * cap, self.max_nodes)
        for name in ("nx", "ny", "nth", "ng", "nparent", "ndir", "nclosed"):
            setattr(self, name, _grown(getattr(self, name), new))
        self.hk, self.hv = _grown(self.hk, 4 * new), _grown(self.hv, 4 * new)
        keys, vals = _node_table(new)
        rehash(self.keys, self.vals, keys, vals)
        self.keys, self.vals = keys, vals
        return True

    def _grow_memo(self) -> None:
        from cprpn.kinematics.collision import grow_memo

        memo = grow_memo(self.col[:3])
        if memo[1] is not self.col[1]:
            self.col = (*memo, *self.col[3:])

    def run(self) -> tuple[np.ndarray | None, str]:
        """(poses on the map, how the goal was reached) or (None, "stopped" | "exhausted" |
        "full" | "rung time")."""
        poses, how = self._run()
        if poses is not None:
            poses[:, :3] += self.shift
        return poses, how

    def _run(self) -> tuple[np.ndarray | None, str]:
        curve = self._analytic(self.start)  # the start may see the goal by one curve
        if curve is not None:
            return curve, "analytic"
        lazy = self.heuristic
        while True:
            n, lazy.hk, lazy.hv = hybrid_core(self.col, lazy.lz, lazy.hk, lazy.hv, self.setup.table, self.goal,
                                              self.params, self.keys, self.vals, self.nx, self.ny, self.nth, self.ng,
                                              self.nparent, self.ndir, self.nclosed, self.hk, self.hv, self.state,
                                              self.chunk, self.flag)
            self.expanded += int(n)
            if self.state[3] >= 0:
                return self._trace(int(self.state[3])), "search"
            if self.state[1] == _FULL:
                if not self._grow():
                    return None, "full"
            else:
                last = int(self.state[4])
                if last >= 0:
                    pose = np.array([self.nx[last], self.ny[last], self.nth[last]])
                    curve = self._analytic(pose)
                    if curve is not None:
                        head = self._trace(last)
                        return np.concatenate([head, curve[1:]]), "analytic"
                    # try more often close to the goal (Dolgov: "every N expansions", N shrinking)
                    self.chunk = int(np.clip(math.hypot(*(pose[:2] - self.goal[:2])) / self.r_px * 16, 16, CHUNK))
                if self.state[1] == _DONE:
                    return None, "exhausted"
            self._grow_memo()
            if time.perf_counter() >= self.until:
                return None, "rung time"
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
        from cprpn.kinematics.curves import sample_curve

        coarse = sample_curve(self.model, self.r_px, tuple(pose), tuple(self.goal), COARSE_PX)
        if not each_pose_ok(self.col, np.ascontiguousarray(coarse[:, :3])):
            return None  # most curves hit something: poses 2 px apart reject them cheaply
        curve = sample_curve(self.model, self.r_px, tuple(pose), tuple(self.goal), SAMPLE_STEP_PX)
        if len(curve) == 0 or not poses_ok(self.col, np.ascontiguousarray(curve[:, :3])):
            return None
        return curve


def _node_table(cap: int) -> tuple[np.ndarray, np.ndarray]:
    """An empty node table for ``cap`` slots: a power of two at least twice as many entries."""
    n = 1 << (2 * cap - 1).bit_length()
    return np.zeros(n, np.int64), np.zeros(n, np.int32)


def _grown(a: np.ndarray, n: int) -> np.ndarray:
    out = np.empty(n, a.dtype)
    out[:a.shape[0]] = a
    return out
