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
   kept;
5. line-of-sight shortcutting with taut-string tightening (optional smoothing), then a final
   collision check with the shared line of sight.

Fallback ladder when R does not join start and goal; ``rung`` in the result:
  0  inside the region (hook-ups, hole filling and refinements included);
  1  the region dilated by each of ``dilation_steps`` px (∩ free) and retried;
  2  the gap between the start's and the goal's components bridged by an A* in free space
     limited to a window around the gap, then around both components (``bridge_margin_px``);
  3  full-map any-angle search (only with ``allow_full_map``).
An empty region, or a start/goal that cannot be hooked onto it (farther than ``hookup_max_px``
or walled off locally), goes straight to rung 3. NO_PATH is returned only when start and goal are
disconnected in free space (the full-map search or astar.reachable proves it); with
``allow_full_map=False`` rungs 0-2 failing on a connected query is also NO_PATH, and
``info["reason"]`` says so. Everything is deterministic: same inputs, same path.
"""
from __future__ import annotations

import time
from collections import defaultdict
from contextlib import contextmanager

import cv2
import numba as nb
import numpy as np
from scipy.spatial import cKDTree
from skimage.morphology import medial_axis, skeletonize

from cprpn.errors import ConfigError, InvalidPointError
from cprpn.maps.grid import point_cell
from cprpn.planning.base import INVALID, NO_PATH, OK, PlanResult
from cprpn.planning.exact import check_query, pin_endpoints
from cprpn.planning.smooth import shortcut as shortcut_path
from cprpn.planning.smooth import simplify
from cprpn.planning.smooth import smooth as smooth_path
from cprpn.search.astar import astar, reachable
from cprpn.search.geometry import as_free_mask, first_blocked_segment, los

SQRT2 = float(np.sqrt(2.0))
_HOOK_CANDIDATES = 12     # nearest skeleton pixels tried for a straight start/goal hook-up
_REFINE_MARGIN_PX = 4     # window margin of the local A* that repairs a blocked waypoint pair
_MAX_REFINEMENTS = 64     # more repairs than this means the skeleton is unusable: next rung


class RegionPlanner:
    """Skeleton ("Voronoi") planner inside a region, with the dilate / bridge / full-map ladder.

    skeleton: "thin" (Guo-Hall thinning visiting only border pixels, numba; the default: the same
        result as skimage.morphology.thin and several times faster than skimage's skeletonize on
        corridor crops), "skeletonize" (skimage, Zhang-Suen) or "medial_axis" (skimage; slowest).
    dilation_steps: rung-1 dilation radii in px, tried in order.
    bridge_margin_px: margin of the rung-2 bridging windows.
    hookup_max_px: a start/goal farther than this from the region is not hooked onto it.
    fill_holes_px: holes of the region's component up to this many px are filled with their free
        pixels before skeletonising (0: off); obstacles stay out, so only noise is removed.
    shortcut / smooth: post-processing of the skeleton path (smoothing after shortcutting).
    allow_full_map: allow rung 3; full_map_planner: "anyangle" (Theta*) or "astar".
    """

    name = "region"

    def __init__(self, skeleton: str = "thin", dilation_steps: tuple[int, ...] = (2, 4, 8),
                 bridge_margin_px: int = 16, hookup_max_px: float = 48.0, fill_holes_px: int = 64,
                 shortcut: bool = True, smooth: bool = False, allow_full_map: bool = True,
                 full_map_planner: str = "anyangle") -> None:
        if skeleton not in SKELETONS:
            raise ConfigError(f"skeleton must be one of {', '.join(SKELETONS)}, got {skeleton!r}")
        steps = tuple(int(d) for d in dilation_steps)
        if any(d < 1 for d in steps):
            raise ConfigError(f"dilation_steps must be positive pixel radii, got {dilation_steps!r}")
        if bridge_margin_px < 0 or hookup_max_px < 0 or fill_holes_px < 0:
            raise ConfigError("bridge_margin_px, hookup_max_px and fill_holes_px must be >= 0")
        if full_map_planner not in ("anyangle", "astar"):
            raise ConfigError(f"full_map_planner must be 'anyangle' or 'astar', got {full_map_planner!r}")
        self.skeleton = skeleton
        self.dilation_steps = steps
        self.bridge_margin_px = int(bridge_margin_px)
        self.hookup_max_px = float(hookup_max_px)
        self.fill_holes_px = int(fill_holes_px)
        self.shortcut = bool(shortcut)
        self.smooth = bool(smooth)
        self.allow_full_map = bool(allow_full_map)
        self.full_map_planner = full_map_planner

    # ------------------------------------------------------------------ entry point
    def plan(self, free: np.ndarray, start, goal, region: np.ndarray | None = None) -> PlanResult:
        """Plan from ``start`` to ``goal`` inside ``region``.

        ``region=None`` plans on the skeleton of the whole free map: a classic Voronoi-roadmap
        planner, about 80 ms on a 480 px forest and up to ~20 % longer than any-angle where the
        roadmap picks another way round the obstacles (use "anyangle" for the full-map optimum).
        """
        t0 = time.perf_counter()
        tm: dict[str, float] = defaultdict(float)
        free = as_free_mask(free)
        try:
            start, goal = check_query(free, start, goal)
            if region is not None:
                region = _as_region(region, free.shape)
        except InvalidPointError as e:
            return PlanResult(INVALID, planner=self.name, timings={"total": time.perf_counter() - t0},
                              info={"error": str(e)})
        with _stage(tm, "components"):
            r = free.copy() if region is None else region & free
            region_px = int(np.count_nonzero(r))
        info: dict = {"skeleton": self.skeleton, "rungs_tried": [0]}

        def done(status: str, path: np.ndarray | None, rung: int | None) -> PlanResult:
            tm["total"] = time.perf_counter() - t0
            if rung is not None and rung > 0:
                tm["ladder"] = time.perf_counter() - t_ladder
            return PlanResult(status, path if path is not None else np.zeros((0, 2)), planner=self.name,
                              rung=rung, region_px=region_px, timings=dict(tm), info=info)

        # rung 0: the region itself, with the start and goal hooked onto it
        hooked = region_px > 0
        if hooked:
            with _stage(tm, "hookup"):
                for name, p in (("start", start), ("goal", goal)):
                    how = self._hookup(free, r, p)
                    info[f"hookup_{name}"] = how
                    hooked = hooked and how != "failed"
        if hooked:  # (without a region every hole is an obstacle: nothing to fill)
            path = self._attempt(free, r, start, goal, tm, info, fill_holes=region is not None)
            if path is not None:
                return done(OK, path, 0)
        t_ladder = time.perf_counter()
        if hooked:
            # rung 1: dilate the region
            for d in self.dilation_steps:
                info["rungs_tried"].append(1)
                with _stage(tm, "dilate"):
                    rd = _dilate(r, free, d, start, goal)
                path = self._attempt(free, rd, start, goal, tm, info)
                if path is not None:
                    info["dilation_px"] = d
                    return done(OK, path, 1)
            # rung 2: bridge the gap between the start's and the goal's components
            info["rungs_tried"].append(2)
            with _stage(tm, "bridge"):
                rb = self._bridge(free, r, start, goal, info)
            if rb is not None:
                path = self._attempt(free, rb, start, goal, tm, info)
                if path is not None:
                    return done(OK, path, 2)
        if not self.allow_full_map:
            with _stage(tm, "reachable"):
                connected = reachable(free, start, goal)
            info["reason"] = ("region ladder (rungs 0-2) found no path and full-map search is disabled"
                              if connected else "start and goal are not connected in free space")
            return done(NO_PATH, None, None)
        # rung 3: full-map search; it also proves disconnection
        info["rungs_tried"].append(3)
        with _stage(tm, "search"):
            path = self._full_map(free, start, goal)
        if path is None:
            info["reason"] = "start and goal are not connected in free space"
            return done(NO_PATH, None, None)
        short = self._postprocess(free, path, tm, info)
        return done(OK, path if short is None else short, 3)

    # ------------------------------------------------------------------ rung 0 work
    def _attempt(self, free, r, start, goal, tm, info, fill_holes: bool = True) -> np.ndarray | None:
        """Path inside region ``r`` (start and goal already in it), or None when the region does
        not join them."""
        h, w = free.shape
        (sr, sc), (gr, gc) = point_cell(start), point_cell(goal)
        with _stage(tm, "components"):
            cells, reached = _flood(r, sr * w + sc, gr * w + gc)
            if not reached:
                return None
            rows, cols = cells // w, cells % w
            r0, r1 = max(int(rows.min()) - 1, 0), min(int(rows.max()) + 2, h)
            c0, c1 = max(int(cols.min()) - 1, 0), min(int(cols.max()) + 2, w)
            comp = np.zeros((r1 - r0, c1 - c0), dtype=bool)
            comp[rows - r0, cols - c0] = True
            if self.fill_holes_px and fill_holes:
                comp = _fill_holes(comp, free[r0:r1, c0:c1], self.fill_holes_px)
            info["region_used_px"] = int(np.count_nonzero(comp))
        if los(free, start[0], start[1], goal[0], goal[1]):
            info["direct"] = True
            return self._postprocess(free, np.array([start, goal], dtype=float), tm, info)
        off = np.array([c0, r0], dtype=float)
        s_loc, g_loc = np.array(start) - off, np.array(goal) - off
        with _stage(tm, "skeleton"):
            skel = skeleton_of(comp, self.skeleton)
            if not skel.any():
                skel = comp
        with _stage(tm, "graph"):
            nodes = np.flatnonzero(skel)
            xy = np.stack([nodes % skel.shape[1], nodes // skel.shape[1]], axis=1).astype(float)
            info["skeleton_nodes"] = int(len(nodes))
        with _stage(tm, "search"):
            chain = _graph_route(comp, skel, nodes, xy, s_loc, g_loc)
            if chain is None:  # skeleton gap (not expected for one component): A* in the component
                info["skeleton_gap"] = True
                res = astar(comp, s_loc, g_loc)
                chain = pin_endpoints(comp, res.path, s_loc, g_loc)
        with _stage(tm, "refine"):
            path, n_fixed = _refine(free, chain + off, (r0, r1, c0, c1))
            info["refined_segments"] = n_fixed
            if path is None:
                return None
        return self._postprocess(free, path, tm, info)

    def _postprocess(self, free, path, tm, info) -> np.ndarray | None:
        with _stage(tm, "shortcut"):
            path = simplify(path)
            info["raw_length_px"] = _length(path)
            if self.shortcut:
                path = shortcut_path(free, path)
                info["shortcut_length_px"] = _length(path)
        if self.smooth:
            with _stage(tm, "smooth"):
                path = smooth_path(free, path)
                info["smooth_length_px"] = _length(path)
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
        ps = _border_cells(r, _flood(r, sr * w + sc, -1)[0])
        pg = _border_cells(r, _flood(r, gr * w + gc, -1)[0])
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
            chain = _astar_in_window(free, (a[1], a[0]), (b[1], b[0]), window)
        if chain is None:
            info["bridge"] = "failed"
            return None
        info["bridge"] = "ok"
        info["bridge_length_px"] = _length(chain)
        rb = r.copy()
        _paint_chain(rb, chain)
        return rb

    def _full_map(self, free, start, goal) -> np.ndarray | None:
        if self.full_map_planner == "anyangle":
            from cprpn.search.anyangle import theta_star
            res = theta_star(free, start, goal)
        else:
            res = astar(free, start, goal)
        return pin_endpoints(free, res.path, start, goal) if res.found else None


# ---------------------------------------------------------------------- skeletons
SKELETONS = ("thin", "skeletonize", "medial_axis")


def skeleton_of(mask: np.ndarray, method: str = "thin") -> np.ndarray:
    """Topology-preserving one-pixel-wide skeleton of a bool mask (see RegionPlanner)."""
    if method == "thin":
        return _thin(np.ascontiguousarray(mask, dtype=bool))
    if method == "skeletonize":
        return skeletonize(mask)
    if method == "medial_axis":
        return medial_axis(mask)
    raise ConfigError(f"skeleton must be one of {', '.join(SKELETONS)}, got {method!r}")


def _guo_hall_luts() -> tuple[np.ndarray, np.ndarray]:
    """Deletion tables of the two sub-iterations of Guo & Hall's parallel thinning (CACM 1989,
    algorithm A1), indexed by the 8-neighbour code: bit k-1 is neighbour x_k, counter-clockwise
    from x1 = east (x2 north-east, x3 north, ..., x8 south-east)."""
    lut = np.zeros((2, 256), dtype=np.bool_)
    for code in range(256):
        x = [bool(code >> k & 1) for k in range(8)]  # x[0] = x1 ... x[7] = x8
        xh = sum(1 for i in (0, 2, 4, 6) if not x[i] and (x[i + 1] or x[(i + 2) % 8]))
        n1 = sum(1 for k in (0, 2, 4, 6) if x[k] or x[k + 1])
        n2 = sum(1 for k in (1, 3, 5, 7) if x[k] or x[(k + 1) % 8])
        g12 = xh == 1 and 2 <= min(n1, n2) <= 3
        lut[0, code] = g12 and not ((x[1] or x[2] or not x[7]) and x[0])
        lut[1, code] = g12 and not ((x[5] or x[6] or not x[3]) and x[4])
    return lut[0], lut[1]


_LUT_A, _LUT_B = _guo_hall_luts()


@nb.njit(cache=True)
def _thin_core(flat: np.ndarray, stride: int, lut_a: np.ndarray, lut_b: np.ndarray) -> None:
    """Guo-Hall thinning in place on a zero-padded flat uint8 image. Only pixels with a
    background 4-neighbour can ever be deleted (condition G1), so each sub-iteration visits just
    the current border list, which is updated from the deleted pixels' 4-neighbours."""
    off = np.array([1, 1 - stride, -stride, -stride - 1, -1, stride - 1, stride, stride + 1])
    size = flat.size
    inlist = np.zeros(size, dtype=np.bool_)
    lst = np.empty(size, dtype=np.int64)
    dels = np.empty(size, dtype=np.int64)
    n = 0
    for p in range(stride, size - stride):
        if flat[p] and (flat[p + 1] == 0 or flat[p - 1] == 0 or flat[p + stride] == 0 or flat[p - stride] == 0):
            lst[n] = p
            inlist[p] = True
            n += 1
    changed = True
    while changed:
        changed = False
        for sub in range(2):
            lut = lut_a if sub == 0 else lut_b
            nd = 0
            for k in range(n):  # decide on the unchanged image: parallel semantics
                p = lst[k]
                code = 0
                for b in range(8):
                    if flat[p + off[b]]:
                        code |= 1 << b
                if lut[code]:
                    dels[nd] = p
                    nd += 1
            if nd == 0:
                continue
            changed = True
            for k in range(nd):
                flat[dels[k]] = 0
            m = 0
            for k in range(n):
                p = lst[k]
                if flat[p]:
                    lst[m] = p
                    m += 1
                else:
                    inlist[p] = False
            for k in range(nd):
                for b in range(0, 8, 2):
                    q = dels[k] + off[b]
                    if flat[q] and not inlist[q]:
                        inlist[q] = True
                        lst[m] = q
                        m += 1
            n = m


def _thin(mask: np.ndarray) -> np.ndarray:
    h, w = mask.shape
    img = np.zeros((h + 2, w + 2), dtype=np.uint8)
    img[1:-1, 1:-1] = mask
    _thin_core(img.ravel(), w + 2, _LUT_A, _LUT_B)
    return img[1:-1, 1:-1].astype(bool)


# ---------------------------------------------------------------------- components and routes
@nb.njit(cache=True)
def _flood(mask: np.ndarray, src: int, target: int) -> tuple[np.ndarray, bool]:
    """Flat indices of the 4-connected component of ``mask`` holding flat index ``src`` (empty if
    src is not in the mask) and whether it holds ``target`` (-1: none)."""
    h, w = mask.shape
    flat = mask.ravel()
    if not flat[src]:
        return np.zeros(0, dtype=np.int64), False
    seen = np.zeros(h * w, dtype=np.bool_)
    queue = np.empty(h * w, dtype=np.int64)
    queue[0] = src
    seen[src] = True
    head, tail = 0, 1
    while head < tail:
        u = queue[head]
        head += 1
        ur, uc = u // w, u % w
        for k in range(4):
            vr = ur + (-1, 1, 0, 0)[k]
            vc = uc + (0, 0, -1, 1)[k]
            if 0 <= vr < h and 0 <= vc < w:
                v = vr * w + vc
                if flat[v] and not seen[v]:
                    seen[v] = True
                    queue[tail] = v
                    tail += 1
    return queue[:tail].copy(), target >= 0 and seen[target]


def _border_cells(mask: np.ndarray, cells: np.ndarray) -> np.ndarray:
    """The cells (flat indices) of a component with a 4-neighbour outside ``mask``."""
    h, w = mask.shape
    padded = np.pad(mask, 1)
    rr, cc = cells // w + 1, cells % w + 1
    inner = padded[rr - 1, cc] & padded[rr + 1, cc] & padded[rr, cc - 1] & padded[rr, cc + 1]
    return cells[~inner]


def _fill_holes(comp: np.ndarray, free: np.ndarray, max_px: int) -> np.ndarray:
    """Fill holes of ``comp`` (8-connected background pieces not touching the crop's edge) of at
    most ``max_px`` pixels with their free pixels."""
    n, labels, stats, _ = cv2.connectedComponentsWithStats((~comp).view(np.uint8), connectivity=8)
    if n <= 2:
        return comp
    h, w = comp.shape
    x, y, bw, bh, area = stats.T
    hole = (area <= max_px) & (x > 0) & (y > 0) & (x + bw < w) & (y + bh < h)
    hole[0] = False  # label 0 is comp itself
    if not hole.any():
        return comp
    return comp | (hole[labels] & free)


@nb.njit(cache=True)
def _skeleton_route(skel: np.ndarray, a: int, b: int) -> np.ndarray:
    """Flat indices of a shortest path over skeleton pixels (8-neighbour steps costing 1 or
    sqrt 2) from flat index a to b; empty when b is unreachable. Dijkstra with a lazy binary heap."""
    h, w = skel.shape
    flat = skel.ravel()
    dist = np.full(h * w, np.inf)
    parent = np.full(h * w, -1, dtype=np.int64)
    cap = 8 * h * w + 1
    cap = min(cap, 8 * int(flat.sum()) + 8)
    hk = np.empty(cap)
    hv = np.empty(cap, dtype=np.int64)
    size = 0
    dist[a] = 0.0
    hk[0], hv[0], size = 0.0, a, 1
    while size > 0:
        k, u = hk[0], hv[0]
        size -= 1  # pop: move the last item to the root and sift it down
        lk, lv = hk[size], hv[size]
        i = 0
        while True:
            c = 2 * i + 1
            if c >= size:
                break
            if c + 1 < size and hk[c + 1] < hk[c]:
                c += 1
            if hk[c] >= lk:
                break
            hk[i], hv[i] = hk[c], hv[c]
            i = c
        if size > 0:
            hk[i], hv[i] = lk, lv
        if k > dist[u]:
            continue
        if u == b:
            break
        ur, uc = u // w, u % w
        for dr in range(-1, 2):
            for dc in range(-1, 2):
                vr, vc = ur + dr, uc + dc
                if (dr == 0 and dc == 0) or vr < 0 or vr >= h or vc < 0 or vc >= w:
                    continue
                v = vr * w + vc
                if not flat[v]:
                    continue
                nd = k + (SQRT2 if dr != 0 and dc != 0 else 1.0)
                if nd < dist[v]:
                    dist[v] = nd
                    parent[v] = u
                    j = size  # push: sift up
                    size += 1
                    while j > 0:
                        p = (j - 1) >> 1
                        if hk[p] <= nd:
                            break
                        hk[j], hv[j] = hk[p], hv[p]
                        j = p
                    hk[j], hv[j] = nd, v
    if not np.isfinite(dist[b]):
        return np.zeros(0, dtype=np.int64)
    n = 1
    v = b
    while v != a:
        v = parent[v]
        n += 1
    out = np.empty(n, dtype=np.int64)
    v = b
    for i in range(n - 1, -1, -1):
        out[i] = v
        v = parent[v]
    return out


def _hook(comp: np.ndarray, nodes: np.ndarray, xy: np.ndarray, p: np.ndarray) -> tuple[int, np.ndarray]:
    """Skeleton node (flat index) to join point p to, and the chain p -> node inside comp."""
    d2 = ((xy - p) ** 2).sum(axis=1)
    k = min(_HOOK_CANDIDATES, len(nodes))
    cand = np.argpartition(d2, k - 1)[:k] if k < len(nodes) else np.arange(len(nodes))
    cand = cand[np.lexsort((cand, d2[cand]))]  # nearest first, ties by index: deterministic
    for i in cand:
        if los(comp, p[0], p[1], xy[i, 0], xy[i, 1]):
            return int(nodes[i]), np.array([p, xy[i]])
    i = int(cand[0])
    res = astar(comp, p, xy[i])
    return int(nodes[i]), pin_endpoints(comp, res.path, p, xy[i])


def _graph_route(comp, skel, nodes, xy, s: np.ndarray, g: np.ndarray) -> np.ndarray | None:
    """start -> hook -> skeleton shortest path -> hook -> goal, as (x, y) crop points."""
    a, head = _hook(comp, nodes, xy, s)
    b, tail = _hook(comp, nodes, xy, g)
    if a == b:
        return np.concatenate([head, tail[::-1][1:]])
    route = _skeleton_route(skel, a, b)
    if len(route) == 0:
        return None
    w = skel.shape[1]
    pts = np.stack([route % w, route // w], axis=1).astype(float)
    return np.concatenate([head, pts[1:-1], tail[::-1]])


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
            chain = _astar_in_window(free, a, b, box)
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


def _as_region(region, shape) -> np.ndarray:
    """Bool mask from a region array; float arrays are probabilities cut at 0.5."""
    a = np.asarray(region)
    if a.shape != tuple(shape):
        raise ConfigError(f"region mask shape {a.shape} does not match the map {tuple(shape)}")
    if a.dtype == bool:
        return a
    if np.issubdtype(a.dtype, np.floating):
        return a > 0.5
    return a != 0


def _length(p: np.ndarray) -> float:
    return float(np.sqrt((np.diff(p, axis=0) ** 2).sum(axis=1)).sum()) if len(p) > 1 else 0.0


def _bbox(mask: np.ndarray, points, pad: int, shape) -> tuple[int, int, int, int]:
    """(r0, r1, c0, c1) slice bounds of the mask's pixels and the points' cells, grown by pad."""
    rows = np.flatnonzero(mask.any(axis=1))
    cols = np.flatnonzero(mask.any(axis=0))
    cells = [point_cell(p) for p in points]
    rmin = min([c[0] for c in cells] + ([int(rows[0])] if len(rows) else []))
    rmax = max([c[0] for c in cells] + ([int(rows[-1])] if len(rows) else []))
    cmin = min([c[1] for c in cells] + ([int(cols[0])] if len(cols) else []))
    cmax = max([c[1] for c in cells] + ([int(cols[-1])] if len(cols) else []))
    return (max(rmin - pad, 0), min(rmax + pad + 1, shape[0]),
            max(cmin - pad, 0), min(cmax + pad + 1, shape[1]))


def _dilate(r: np.ndarray, free: np.ndarray, d: int, start, goal) -> np.ndarray:
    """Region grown by a disk of radius d px, intersected with free space (on its crop)."""
    r0, r1, c0, c1 = _bbox(r, (start, goal), d + 1, r.shape)
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * d + 1, 2 * d + 1))
    out = np.zeros_like(r)
    grown = cv2.dilate(np.ascontiguousarray(r[r0:r1, c0:c1]).view(np.uint8), kernel).view(bool)
    out[r0:r1, c0:c1] = grown & free[r0:r1, c0:c1]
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


def _astar_in_window(free: np.ndarray, a, b, window) -> np.ndarray | None:
    """A* pixel chain (global (x, y) centres) from point a to point b inside the window, or None."""
    r0, r1, c0, c1 = window
    sub = np.ascontiguousarray(free[r0:r1, c0:c1])
    off = np.array([c0, r0], dtype=float)
    try:
        res = astar(sub, np.asarray(a, dtype=float) - off, np.asarray(b, dtype=float) - off)
    except InvalidPointError:
        return None
    return res.path + off if res.found else None


def local_astar(free: np.ndarray, a, b, margin: int) -> np.ndarray | None:
    """A* chain between two points in the bounding box of their pixels grown by ``margin``."""
    (ar, ac), (br, bc) = point_cell(a), point_cell(b)
    window = (max(min(ar, br) - margin, 0), min(max(ar, br) + margin + 1, free.shape[0]),
              max(min(ac, bc) - margin, 0), min(max(ac, bc) + margin + 1, free.shape[1]))
    return _astar_in_window(free, a, b, window)
