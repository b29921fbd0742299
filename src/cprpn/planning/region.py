"""The region planner: plan inside a proposed corridor along its skeleton, with a fallback ladder.

This is the paper's "Path Generation" step. Given a region (the network's corridor, or any mask):

1. keep R = region ∩ free; hook the start/goal onto R with a local A* when they lie outside it;
   flood-fill the 4-connected component of R from the start (4-connectivity is exactly
   reachability for 8-connected no-corner-cutting moves) and check it holds the goal; fill its
   small holes that are free space (noise in a predicted region);
2. skeletonise that component (a one-pixel medial line: clearance from the region's border,
   few pixels), on its bounding-box crop;
3. join the start and goal to their nearest visible skeleton pixels and run Dijkstra over the
   skeleton's 8-neighbour graph (Euclidean step costs);
4. local A* refinement wherever two consecutive waypoints do not see each other (a diagonal
   skeleton step past a blocked corner), in a small window, so the route the skeleton chose is
   kept; a route that needs more than _MAX_REFINEMENTS repairs (a long 1-2 px bridge of rung 2)
   is replaced by Lazy Theta* on the component (``info["route_fallback"]``);
5. line-of-sight shortcutting with taut-string tightening (optional smoothing), then a final
   collision check with the shared line of sight.

Fallback ladder when R does not join start and goal; ``rung`` in the result:

- 0: inside the region (hook-ups, hole filling and refinements included);
- 1: the region dilated by each of ``dilation_steps`` px (∩ free) and retried;
- 2: the gap between the start's and the goal's components bridged by an A* in free space
  limited to a window around the gap, then around both components (``bridge_margin_px``);
- 3: full-map any-angle search (only with ``allow_full_map``).

An empty region, or a start/goal that cannot be hooked onto it (farther than ``hookup_max_px``
or walled off locally), goes straight to rung 3. NO_PATH is returned only when start and goal are
disconnected in free space (the full-map search or connectivity.reachable proves it); with
``allow_full_map=False`` rungs 0-2 failing on a connected query is NOT_FOUND, and
``info[REASON_KEY]`` says so. Everything is deterministic: same inputs, same path.

Deadline: the stop condition is checked between stages and rungs, and the kernels that scale
with the region (flood, thinning, the skeleton's Dijkstra) poll the deadline's flag, so a
whole-map region (``corridor=None``) on a huge map still returns TIMEOUT on time.

Cost follows the region, not the map: rungs 0-2 flood the planner's own copy of R in place,
work on the component's pixel list (hole filling, thinning and the skeleton graph in
:mod:`cprpn.planning.skeleton` never scan its bounding box), search small windows
(:mod:`cprpn.search.local`) and dilate tile by tile; what still touches every pixel is a few
vectorised mask passes (R = region ∩ free, the dilation's occupancy bands).
"""
from __future__ import annotations

import threading
import time
from collections import defaultdict
from contextlib import contextmanager

import cv2
import numpy as np
from scipy.spatial import cKDTree

from cprpn.errors import ConfigError
from cprpn.maps.grid import point_cell, point_pixels
from cprpn.planning.base import NO_PATH, NOT_FOUND, OK, REASON_KEY, TIMEOUT, PlannerBase, PlanResult
from cprpn.planning.exact import pin_endpoints, stop_callback
from cprpn.planning.problem import Problem
from cprpn.planning.skeleton import SKELETONS, graph_route, skeleton_nodes
from cprpn.planning.smooth import shortcut as shortcut_path
from cprpn.planning.smooth import simplify
from cprpn.planning.smooth import smooth as smooth_path
from cprpn.planning.stop import StopCondition, deadline_of, kernel_flag
from cprpn.search.cancel import NO_FLAG
from cprpn.search.anyangle import theta_star
from cprpn.search.astar import SearchResult, astar
from cprpn.search.connectivity import flood, reachable, small_holes
from cprpn.search.geometry import first_blocked_segment, los, polyline_length
from cprpn.search.local import astar_in_window, local_astar

_REFINE_MARGIN_PX = 4     # window margin of the local A* that repairs a blocked waypoint pair
_MAX_REFINEMENTS = 64     # more repairs than this: the skeleton route is unusable, Theta* instead
_DILATE_TILE_PX = 128     # tile side of the rung-1 dilation (cost follows the region's tiles)
ROUTES = ("skeleton", "anyangle")  # RegionPlanner(route=...): how a path is found inside a region


class RegionPlanner(PlannerBase):
    """Skeleton ("Voronoi") planner inside a region, with the dilate / bridge / full-map ladder.

    - skeleton: "thin" (Guo-Hall thinning visiting only border pixels, numba; the default: the same
      result as skimage.morphology.thin and several times faster than skimage's skeletonize on
      corridor crops), "skeletonize" (skimage, Zhang-Suen) or "medial_axis" (skimage; slowest).
    - dilation_steps: rung-1 dilation radii in px, tried in order.
    - bridge_margin_px: margin of the rung-2 bridging windows.
    - hookup_max_px: a start/goal farther than this from the region is not hooked onto it.
    - fill_holes_px: holes of the region's component up to this many px are filled with their free
      pixels before skeletonising (0: off); obstacles stay out, so only noise is removed.
    - shortcut / smooth: post-processing of the skeleton path (smoothing after shortcutting).
    - allow_full_map: allow rung 3; full_map_planner: "anyangle" (Theta*) or "astar".
    - route: how a rung finds its path inside the region's component: "skeleton" (the paper's
      Voronoi-style route: skeleton graph, local refinement, shortcutting) or "anyangle" (Lazy
      Theta* on the component's crop: the shortest any-angle path the region holds, at a cost
      that grows with the crop instead of the skeleton; see README "Planning").
    """

    name = "region"
    region_role = "corridor"

    def __init__(self, skeleton: str = "thin", dilation_steps: tuple[int, ...] = (2, 4, 8),
                 bridge_margin_px: int = 16, hookup_max_px: float = 48.0, fill_holes_px: int = 64,
                 shortcut: bool = True, smooth: bool = False, allow_full_map: bool = True,
                 full_map_planner: str = "anyangle", route: str = "skeleton") -> None:
        if skeleton not in SKELETONS:
            raise ConfigError(f"skeleton must be one of {', '.join(SKELETONS)}, got {skeleton!r}")
        steps = tuple(int(d) for d in dilation_steps)
        if any(d < 1 for d in steps):
            raise ConfigError(f"dilation_steps must be positive pixel radii, got {dilation_steps!r}")
        if bridge_margin_px < 0 or hookup_max_px < 0 or fill_holes_px < 0:
            raise ConfigError("bridge_margin_px, hookup_max_px and fill_holes_px must be >= 0")
        if full_map_planner not in ("anyangle", "astar"):
            raise ConfigError(f"full_map_planner must be 'anyangle' or 'astar', got {full_map_planner!r}")
        if route not in ROUTES:
            raise ConfigError(f"route must be one of {', '.join(ROUTES)}, got {route!r}")
        self.route = route
        self.skeleton = skeleton
        self.dilation_steps = steps
        self.bridge_margin_px = int(bridge_margin_px)
        self.hookup_max_px = float(hookup_max_px)
        self.fill_holes_px = int(fill_holes_px)
        self.shortcut = bool(shortcut)
        self.smooth = bool(smooth)
        self.allow_full_map = bool(allow_full_map)
        self.full_map_planner = full_map_planner
        self._call = threading.local()  # this call's deadline: services share one planner across threads

    # ------------------------------------------------------------------ entry point
    def _solve(self, problem: Problem, stop: StopCondition | None) -> PlanResult:
        """Plan from ``problem.start`` to ``problem.goal`` inside ``problem.corridor``.

        ``corridor=None`` plans on the skeleton of the whole free map: a classic Voronoi-roadmap
        planner, about 80 ms on a 480 px forest and up to ~20 % longer than any-angle where the
        roadmap picks another way round the obstacles (use "anyangle" for the full-map optimum).
        ``stop`` is checked between stages and before each ladder rung: when it fires, TIMEOUT.
        """
        t0 = time.perf_counter()
        tm: dict[str, float] = defaultdict(float)
        free, start, goal, region = problem.free, problem.start, problem.goal, problem.corridor
        should_stop = stop_callback(stop)  # None without a stop condition
        self._call.deadline, self._call.flag = deadline_of(stop), kernel_flag(stop)

        def expired() -> bool:
            return should_stop is not None and should_stop()
        with _stage(tm, "components"):
            r = free.copy() if region is None else region & free
            region_px = int(np.count_nonzero(r))
        info: dict = {"route": self.route, "skeleton": self.skeleton, "rungs_tried": [0]}

        def done(status: str, path: np.ndarray | None, rung: int | None) -> PlanResult:
            tm["total"] = time.perf_counter() - t0
            if rung is not None and rung > 0:
                tm["ladder"] = time.perf_counter() - t_ladder
            return PlanResult(status, path if path is not None else np.zeros((0, 2)), planner=self.name,
                              rung=rung, region_px=region_px, timings=dict(tm), info=info)

        # rung 0: the region itself, with the start and goal hooked onto it; a point on a pixel
        # border touches up to four pixels (all free: the Problem checked), and every search on
        # the region's crop checks them all, so they join the region with the point's own pixel
        hooked = region_px > 0
        if hooked:
            with _stage(tm, "hookup"):
                for name, p in (("start", start), ("goal", goal)):
                    how = self._hookup(free, r, p)
                    info[f"hookup_{name}"] = how
                    hooked = hooked and how != "failed"
                    if how != "failed":
                        rows, cols = point_pixels(p)
                        r[np.ix_(sorted(rows), sorted(cols))] = True
        if hooked:  # (without a region every hole is an obstacle: nothing to fill)
            path = self._attempt(free, r, start, goal, tm, info, fill_holes=region is not None)
            if path is not None:
                return done(OK, path, 0)
        t_ladder = time.perf_counter()
        if expired():
            info[REASON_KEY] = "stop condition fired after rung 0"
            return done(TIMEOUT, None, None)
        if hooked:
            # rung 1: dilate the region
            for d in self.dilation_steps:
                info["rungs_tried"].append(1)
                self._check("the ladder's dilation")
                with _stage(tm, "dilate"):
                    rd = _dilate(r, free, d)
                path = self._attempt(free, rd, start, goal, tm, info)
                if path is not None:
                    info["dilation_px"] = d
                    return done(OK, path, 1)
            # rung 2: bridge the gap between the start's and the goal's components
            info["rungs_tried"].append(2)
            self._check("the ladder's bridge")
            with _stage(tm, "bridge"):
                rb = self._bridge(free, r, start, goal, info)
            if rb is not None:
                path = self._attempt(free, rb, start, goal, tm, info)
                if path is not None:
                    return done(OK, path, 2)
        if not self.allow_full_map:
            with _stage(tm, "reachable"):
                connected = reachable(free, start, goal, cancel=self._flag)
            info[REASON_KEY] = ("region ladder (rungs 0-2) found no path and full-map search is disabled"
                              if connected else "start and goal are not connected in free space")
            return done(NOT_FOUND if connected else NO_PATH, None, None)
        # rung 3: full-map search; it also proves disconnection
        if expired():
            info[REASON_KEY] = "stop condition fired before the full-map rung"
            return done(TIMEOUT, None, None)
        info["rungs_tried"].append(3)
        with _stage(tm, "search"):
            res = self._full_map_search(free, start, goal, should_stop=should_stop)
        if res.stopped:
            info[REASON_KEY] = "stop condition fired during the full-map search"
            return done(TIMEOUT, None, None)
        if not res.found:
            info[REASON_KEY] = "start and goal are not connected in free space"
            return done(NO_PATH, None, None)
        path = res.path
        short = self._postprocess(free, path, tm, info)
        return done(OK, path if short is None else short, 3)

    # ------------------------------------------------------------------ rung 0 work
    def _attempt(self, free, r, start, goal, tm, info, fill_holes: bool = True) -> np.ndarray | None:
        """Path inside region ``r`` (start and goal already in it), or None when the region does
        not join them."""
        h, w = free.shape
        (sr, sc), (gr, gc) = point_cell(start), point_cell(goal)
        self._check("the region's components")
        with _stage(tm, "components"):
            cells, reached = _component(r, sr * w + sc, gr * w + gc, self._flag)
            if not reached:
                return None
            # the component's crop (bounding box + 1 px); `local` lists its pixels there, so
            # the steps below cost the component, not the crop
            rows, cols = cells // w, cells % w
            r0, r1 = max(int(rows.min()) - 1, 0), min(int(rows.max()) + 2, h)
            c0, c1 = max(int(cols.min()) - 1, 0), min(int(cols.max()) + 2, w)
            local = (rows - r0) * (c1 - c0) + (cols - c0)
            self._check("the region's components")
            comp = np.zeros((r1 - r0, c1 - c0), dtype=bool)
            comp.reshape(-1)[local] = True
            if self.fill_holes_px and fill_holes:
                local = _fill_holes(comp, local, free[r0:r1, c0:c1], self.fill_holes_px)
            info["region_used_px"] = int(len(local))
        if los(free, start[0], start[1], goal[0], goal[1]):
            info["direct"] = True
            return self._postprocess(free, np.array([start, goal], dtype=float), tm, info)
        off = np.array([c0, r0], dtype=float)
        s_loc, g_loc = np.array(start) - off, np.array(goal) - off
        self._check("the region's skeleton")
        if self.route == "anyangle":
            return self._anyangle_route(free, comp, s_loc, g_loc, off, tm, info)
        with _stage(tm, "skeleton"):
            nodes = skeleton_nodes(comp, self.skeleton, local, cancel=self._flag)
            if len(nodes) == 0:
                nodes = np.sort(local)
        with _stage(tm, "graph"):
            xy = np.stack([nodes % comp.shape[1], nodes // comp.shape[1]], axis=1).astype(float)
            info["skeleton_nodes"] = int(len(nodes))
        self._check("the skeleton route")
        with _stage(tm, "search"):
            chain = graph_route(comp, nodes, xy, s_loc, g_loc, cancel=self._flag)
            if chain is None:  # skeleton gap (not expected for one component): A* in the component
                info["skeleton_gap"] = True
                res = astar(comp, s_loc, g_loc, should_stop=self._expired)
                if res.stopped:
                    self._check("the skeleton route")
                chain = pin_endpoints(comp, res.path, s_loc, g_loc)
        self._check("the route's refinement")
        with _stage(tm, "refine"):
            path, n_fixed = _refine(free, chain + off, (r0, r1, c0, c1))
            info["refined_segments"] = n_fixed
        if path is None:  # the skeleton's route could not be repaired: search the component itself
            info["route_fallback"] = "anyangle"
            return self._anyangle_route(free, comp, s_loc, g_loc, off, tm, info)
        return self._postprocess(free, path, tm, info)

    def _anyangle_route(self, free, comp, s_loc, g_loc, off, tm, info) -> np.ndarray | None:
        """Lazy Theta* on the component's crop ``comp`` (it holds both points, so it finds a path)."""
        with _stage(tm, "search"):
            res = theta_star(comp, s_loc, g_loc, should_stop=self._expired)
            if res.stopped:
                self._check("the any-angle route")
            path = pin_endpoints(comp, res.path, s_loc, g_loc) + off
        return self._postprocess(free, path, tm, info)

    @property
    def _flag(self) -> np.ndarray:
        return getattr(self._call, "flag", NO_FLAG)

    def _check(self, stage: str) -> None:
        """Raise DeadlineExceeded naming ``stage`` when this call's deadline has passed."""
        d = getattr(self._call, "deadline", None)
        if d is not None:
            d.check(stage)

    def _expired(self) -> bool:
        d = getattr(self._call, "deadline", None)
        return d is not None and d.expired()

    def _postprocess(self, free, path, tm, info) -> np.ndarray | None:
        with _stage(tm, "shortcut"):
            path = simplify(path)
            info["raw_length_px"] = polyline_length(path)
            if self.shortcut:
                path = shortcut_path(free, path)
                info["shortcut_length_px"] = polyline_length(path)
        if self.smooth:
            with _stage(tm, "smooth"):
                path = smooth_path(free, path)
                info["smooth_length_px"] = polyline_length(path)
        with _stage(tm, "check"):
            ok = first_blocked_segment(free, path) == -1
        if not ok:  # never expected: a bug upstream; the ladder takes over
            info["self_check_failed"] = True
            return None
        return path

    def _hookup(self, free, r, p) -> str:
        """Join point ``p`` to region ``r`` in place; returns how: inside / astar / failed."""
        pr, pc = point_cell(p)
        if r[pr, pc]:
            return "inside"
        half = int(np.ceil(self.hookup_max_px))
        lo_r, lo_c = max(pr - half, 0), max(pc - half, 0)
        rows, cols = np.nonzero(r[lo_r:pr + half + 1, lo_c:pc + half + 1])
        if len(rows) == 0:
            return "failed"
        rows, cols = rows + lo_r, cols + lo_c
        d2 = (rows - pr) ** 2 + (cols - pc) ** 2
        k = int(np.argmin(d2))
        if d2[k] > self.hookup_max_px ** 2:
            return "failed"
        chain = local_astar(free, (pc, pr), (cols[k], rows[k]), 2 * _REFINE_MARGIN_PX)
        if chain is None:
            return "failed"
        _paint_chain(r, chain)
        return "astar"

    # ------------------------------------------------------------------ ladder
    def _bridge(self, free, r, start, goal, info) -> np.ndarray | None:
        """Region ``r`` plus an A* bridge from the start's component to the goal's, or None."""
        h, w = free.shape
        (sr, sc), (gr, gc) = point_cell(start), point_cell(goal)
        ps = _border_cells(r, _component(r, sr * w + sc, -1, self._flag)[0])
        pg = _border_cells(r, _component(r, gr * w + gc, -1, self._flag)[0])
        ps_rc = np.stack([ps // w, ps % w], axis=1)
        pg_rc = np.stack([pg // w, pg % w], axis=1)
        dist, j = cKDTree(pg_rc).query(ps_rc)
        i = int(np.argmin(dist))
        a, b = ps_rc[i], pg_rc[int(j[i])]
        info["bridge_gap_px"] = float(dist[i])
        chain = local_astar(free, (a[1], a[0]), (b[1], b[0]), self.bridge_margin_px)
        if chain is None:  # the gap is walled off locally: search around both components
            both = np.concatenate([ps_rc, pg_rc])
            m = self.bridge_margin_px
            window = (max(int(both[:, 0].min()) - m, 0), min(int(both[:, 0].max()) + m + 1, h),
                      max(int(both[:, 1].min()) - m, 0), min(int(both[:, 1].max()) + m + 1, w))
            chain = astar_in_window(free, (a[1], a[0]), (b[1], b[0]), window)
        if chain is None:
            info["bridge"] = "failed"
            return None
        info["bridge"] = "ok"
        info["bridge_length_px"] = polyline_length(chain)
        rb = r.copy()
        _paint_chain(rb, chain)
        return rb

    def _full_map_search(self, free, start, goal, should_stop=None) -> SearchResult:
        """Rung 3: exact full-map search, its path pinned to the exact start and goal.
        ``should_stop`` is asked between chunks of expansions; ``stopped`` says it fired."""
        if self.full_map_planner == "anyangle":
            res = theta_star(free, start, goal, should_stop=should_stop)
        else:
            res = astar(free, start, goal, should_stop=should_stop)
        if res.found:
            res.path = pin_endpoints(free, res.path, start, goal)
        return res


# ---------------------------------------------------------------------- components and routes
def _component(r: np.ndarray, src: int, target: int, cancel: np.ndarray = NO_FLAG) -> tuple[np.ndarray, bool]:
    """connectivity.flood of a region mask (its cost is the component's, not the map's)."""
    return flood(r, src, target, cancel=cancel)


def _border_cells(mask: np.ndarray, cells: np.ndarray) -> np.ndarray:
    """The cells (flat indices) of a component with a 4-neighbour outside ``mask`` (or the map)."""
    h, w = mask.shape
    flat = mask.reshape(-1)
    rr, cc = cells // w, cells % w
    inner = (rr > 0) & (rr < h - 1) & (cc > 0) & (cc < w - 1)
    c = cells[inner]
    inner[inner] = flat[c - w] & flat[c + w] & flat[c - 1] & flat[c + 1]
    return cells[~inner]


def _fill_holes(comp: np.ndarray, local: np.ndarray, free: np.ndarray, max_px: int) -> np.ndarray:
    """Fill, in place, the holes of the component ``comp`` (its pixels: flat indices ``local``)
    of at most ``max_px`` pixels with their free pixels; returns the pixels after filling."""
    holes = small_holes(comp.shape, local, max_px)
    holes = holes[free[holes // comp.shape[1], holes % comp.shape[1]]]
    if len(holes) == 0:
        return local
    comp.reshape(-1)[holes] = True
    return np.concatenate([local, holes])


def _refine(free: np.ndarray, path: np.ndarray, box) -> tuple[np.ndarray | None, int]:
    """Replace every segment that is not collision-free by a local A* chain (small window first,
    then the component's crop); None when a segment cannot be repaired."""
    fixed = 0
    i = first_blocked_segment(free, path)
    while i >= 0:
        if fixed >= _MAX_REFINEMENTS:
            return None, fixed
        a, b = path[i], path[i + 1]
        chain = local_astar(free, a, b, _REFINE_MARGIN_PX)
        if chain is None:
            chain = astar_in_window(free, a, b, box)
        if chain is None:
            return None, fixed
        # a -> its pixel centre and b's pixel centre -> b stay inside one pixel each
        path = np.concatenate([path[:i + 1], chain, path[i + 1:]])
        fixed += 1
        i = first_blocked_segment(free, path)
    return path, fixed


# ---------------------------------------------------------------------- helpers
@contextmanager
def _stage(tm: dict, name: str):
    t = time.perf_counter()
    try:
        yield
    finally:
        tm[name] += time.perf_counter() - t


def _dilate(r: np.ndarray, free: np.ndarray, d: int) -> np.ndarray:
    """Region grown by a disk of radius d px, intersected with free space.

    Piece by piece: the map is cut into bands of tiles, and each run of neighbouring tiles that
    hold region pixels is dilated on its window (the run grown by d) and OR-ed into the result,
    so a thin diagonal corridor costs its length, not the square its bounding box spans. The
    union equals one dilation of the whole mask: every region pixel lies in some window, and
    dilating part of a mask adds no pixel that dilating all of it would not.
    """
    h, w = r.shape
    t = _DILATE_TILE_PX
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * d + 1, 2 * d + 1))
    out = np.zeros_like(r)
    for y0 in range(0, h, t):
        y1 = min(y0 + t, h)
        tiles = np.unique(np.flatnonzero(r[y0:y1].any(axis=0)) // t)
        if len(tiles) == 0:
            continue
        cut = np.flatnonzero(np.diff(tiles) > 1)  # runs of neighbouring occupied tiles
        for first, last in zip(tiles[np.r_[0, cut + 1]], tiles[np.r_[cut, len(tiles) - 1]]):
            sy, ey = max(y0 - d, 0), min(y1 + d, h)
            sx, ex = max(int(first) * t - d, 0), min((int(last) + 1) * t + d, w)
            grown = cv2.dilate(np.ascontiguousarray(r[sy:ey, sx:ex]).view(np.uint8), kernel).view(bool)
            out[sy:ey, sx:ex] |= grown & free[sy:ey, sx:ex]
    return out


def _paint_chain(r: np.ndarray, chain: np.ndarray) -> None:
    """Mark an 8-connected no-corner-cutting pixel chain in ``r``, with the orthogonal pixels of
    each diagonal step (free by the no-corner-cutting rule) so it is 4-connected."""
    cells = np.floor(np.asarray(chain)[:, ::-1] + 0.5).astype(np.int64)  # (row, col)
    r[cells[:, 0], cells[:, 1]] = True
    d = np.diff(cells, axis=0)
    diag = (np.abs(d) == 1).all(axis=1)
    a = cells[:-1][diag]
    b = cells[1:][diag]
    r[a[:, 0], b[:, 1]] = True
    r[b[:, 0], a[:, 1]] = True
