"""The exact any-angle reference for one query: A* on the obstacle-corner visibility graph whose
edges are found locally on expansion, inside the ellipse a Theta* path bounds, with an honest
label where a budget stops it.

Why a second visibility-graph search beside :func:`cprpn.search.anyangle.visibility_graph_shortest`:
that one builds the whole graph of a map (O(M^2) line-of-sight tests for M convex corners: 28 s
on Moving AI's random512-40-7 with 52,000 corners), which pays off over many queries of one map;
a benchmark asks one or two queries per map. Here:

- a Theta* path (valid under the same rule, so never shorter than the optimum) gives an upper
  bound U; only corners inside the ellipse ``|s p| + |p t| <= U`` are nodes;
- A* (Euclidean heuristic) expands corners from the start and stops when it pops the goal. The
  edges of an expanded point u are found by shadow casting from u over the grid: octant by
  octant, layer by layer, the slopes of rays not yet blocked by a pixel, clipped to the ellipse
  ``|u p| + |p t| <= U - g(u)``, so the scan costs what u sees within the bound, not the map's
  corner count (a 1 px corridor maze sees a few pixels, a forest a thin band). It only skips
  slopes a blocked pixel covers by more than a small margin, so it reports a superset of the
  pixels u sees; each corner in them (its moved point's pixel) must then pass the g and
  ``g + |uv| + h(v) <= U`` bounds, be tangent at both ends (see anyangle's note on the reduced
  visibility graph) and pass :func:`cprpn.search.geometry.los`, the very check the validator
  runs. Octants that could only hold non-tangent edges are not scanned;
- past ``max_corners`` corners (or :data:`REFERENCE_MAX_PIXELS` in the window) nothing is
  searched, past ``max_work`` the search stops: the reference is then the Theta* path, labelled
  as an upper bound (:data:`THETA`), with the lower bound known (the smallest open f of the
  stopped A*, Euclidean h being consistent; else the straight-line distance), never called
  the optimum.

Cell-centre Theta* cannot cut a 1 px staircase corridor's corners (a maze's optimum is 32 %
shorter than its path on Moving AI's maze512-1-0); the corner model can. Corners, offsets and
the closed-square rule are anyangle's: the optimum is exact to within CORNER_OFFSET px per bend,
and every returned path passes ``path_collision_free``.
"""
from __future__ import annotations

import heapq
import math
from dataclasses import dataclass

import numba as nb
import numpy as np

from cprpn.search.anyangle import CORNER_OFFSET, _convex_corners, theta_star
from cprpn.search.astar import SearchResult, _cell_index
from cprpn.search.geometry import as_free_mask, los, polyline_length

EXACT = "visibility-graph"  # the reference is the any-angle optimum
THETA = "theta-star"        # the reference is a Lazy Theta* path: an upper bound, not the optimum
# Memory guard: corners inside the bounding ellipse, and pixels of its window, above which the
# exact search is not attempted (about 60 bytes per corner and 9 per pixel).
REFERENCE_MAX_CORNERS = 4_000_000
REFERENCE_MAX_PIXELS = 64_000_000
# Work budget of one exact search (scanned pixels, line-of-sight steps, 100 per expansion; 30-40
# million a second here): past it the reference is Theta*, labelled with the lower bound the
# search reached. Measured: 0.2 s on a 512 px maze, 4 s on a 4000 px forest (146 M).
REFERENCE_MAX_WORK = 400_000_000
BOUND_SLACK_PX = 1e-3  # room above Theta*'s length for the offsets of the exact path's bends


@dataclass(frozen=True)
class AnyAngleReference:
    """The reference path of one query: ``result`` (a SearchResult), ``kind`` (:data:`EXACT` or
    :data:`THETA`), ``corners`` (nodes of the bounded graph; 0 when no search was needed),
    ``theta_length`` (the Theta* bound, inf when none was found) and ``lower_bound`` (no valid
    path is shorter: the length itself when exact, else what the stopped search proved, at
    least the straight-line distance)."""

    result: SearchResult
    kind: str
    corners: int
    theta_length: float
    lower_bound: float

    @property
    def exact(self) -> bool:
        return self.kind == EXACT

    @property
    def length(self) -> float:
        return float(self.result.length)

    @property
    def found(self) -> bool:
        return bool(self.result.found)

    @property
    def length_px(self) -> float:
        """The length, inf when no path exists (what a ratio divides by)."""
        return self.length if self.found else math.inf

    @property
    def method(self) -> str:
        return self.kind

    @property
    def label(self) -> str:
        """What to call it in a printout: a Theta* reference is named an upper bound, with the
        optimum's bracket, never "optimal"."""
        if self.exact:
            return "exact any-angle optimum (visibility graph)"
        return (f"Lazy Theta* (upper bound, not the optimum; the optimum is in "
                f"[{self.lower_bound:.3f}, {self.length:.3f}] px)")

    def to_dict(self) -> dict:
        """The fields a JSON report stores."""
        found = self.result.found
        return {"length_px": self.length if found else None, "method": self.kind,
                "exact": self.exact, "lower_bound_px": self.lower_bound if found else None,
                "corners": self.corners}


_SLOPE_EPS = 1e-5  # slope margin of the visibility scan: it may report a few cells too many, never too few


@nb.njit(cache=True, inline="always")
def _span_lo(x0, x1, y0):
    """Smallest slope y/x of a ray from the origin (x > 0) through the box [x0, x1] x [y0, ...]."""
    if y0 >= 0.0:
        return y0 / x1
    return y0 / x0 if x0 > 0.0 else -np.inf


@nb.njit(cache=True, inline="always")
def _span_hi(x0, x1, y1):
    """Largest slope y/x of a ray from the origin (x > 0) through the box [x0, x1] x [..., y1]."""
    if y1 > 0.0:
        return y1 / x0 if x0 > 0.0 else np.inf
    return y1 / x1


@nb.njit(cache=True)
def _lazy_astar(free, ex, ey, px, py, sxy, home_start, home_ids, bound, max_work):
    """A* over the visibility graph of ``n - 2`` corners plus start (n - 2) and goal (n - 1), edges
    found on expansion by an angular scan of the grid around the expanded point (shadow casting in
    its octants, a superset of the cells it sees), then confirmed by ``los`` on the moved points.

    ``ex, ey``: exact points (lattice corners; the start and goal pixel centres), ``px, py``: the
    points paths use, ``sxy``: sx * sy of each corner's blocked quadrant (0 for start and goal);
    ``home_ids[home_start[c]:home_start[c + 1]]``: the corners whose moved point lies in pixel c.
    Returns (parent, g, expansions, work, lower): ``work`` counts scanned cells and line-of-sight
    steps; past ``max_work`` the search stops with ``lower`` the smallest open f (a lower bound of
    the optimum), else ``lower`` is -1."""
    hh, ww = free.shape
    n = ex.shape[0]
    s, t = n - 2, n - 1
    tcell = int(round(ey[t])) * ww + int(round(ex[t]))
    h = np.sqrt((px - px[t]) ** 2 + (py - py[t]) ** 2)
    g = np.full(n, np.inf)
    parent = np.full(n, -1, np.int64)
    closed = np.zeros(n, np.bool_)
    mark = np.zeros(hh * ww, np.int32)  # expansion number + 1 of the last scan that saw a cell
    cap = 64
    lo = np.empty(cap)
    hi = np.empty(cap)
    nlo = np.empty(cap)
    nhi = np.empty(cap)
    blo = np.empty(cap)
    bhi = np.empty(cap)
    g[s] = 0.0
    heap = [(h[s], s)]
    expanded = 0
    work = 0
    lower = -1.0
    while len(heap) > 0:
        fu, u = heapq.heappop(heap)
        if closed[u]:
            continue  # a stale entry: u was queued again with a smaller g
        if work > max_work:
            lower = fu  # consistent h: no path is shorter than the smallest open f
            break
        closed[u] = True
        expanded += 1
        work += 100  # the heap and the set-up of one expansion, in scanned-pixel units
        if u == t:
            break
        gu, ou, vu, qu, ru, su = g[u], ex[u], ey[u], px[u], py[u], sxy[u]
        radius = (bound - gu + h[u]) / 2.0 + 1.0  # |u p| + |p t| >= 2 |u p| - h(u)
        # A successor p lies in the ellipse |u p| + |p t| <= bound - g(u) (foci u and t, semi-axes
        # ea, eb; centre u + (cx, cy), axis (ux_, uy_)); a ray from u that has left that convex set
        # never comes back, so each layer keeps only the slopes still inside it.
        ea = (bound - gu + 1e-4) / 2.0
        cx = (ex[t] - ou) / 2.0
        cy = (ey[t] - vu) / 2.0
        fc = np.sqrt(cx * cx + cy * cy)
        eb2 = max(ea * ea - fc * fc, 1e-12)
        ux_, uy_ = (cx / fc, cy / fc) if fc > 0.0 else (1.0, 0.0)
        clip = ea < 1e300
        stamp = expanded
        for octant in range(8):
            axis = octant >> 2           # 0: major axis x (scan columns), 1: major axis y (rows)
            d = 1 if (octant >> 1) & 1 else -1
            half = octant & 1            # 0: minor coordinate <= 0, 1: >= 0
            qmaj = d
            qmin = 1 if half else -1
            if su != 0.0 and qmaj * qmin * su > 0.0:
                continue  # into the blocked quadrant or the opposite one: no tangent edge there
            omaj, omin = (ou, vu) if axis == 0 else (vu, ou)
            nmaj, nmin = (ww, hh) if axis == 0 else (hh, ww)
            lo[0], hi[0] = (-_SLOPE_EPS, 1.0 + _SLOPE_EPS) if half else (-1.0 - _SLOPE_EPS, _SLOPE_EPS)
            nint = 1
            j = int(np.floor(omaj + 0.5)) if d > 0 else int(np.ceil(omaj - 0.5))
            while nint > 0 and 0 <= j < nmaj:
                mid = d * (j - omaj)
                x0 = max(mid - 0.5, 0.0)
                x1 = mid + 0.5
                if x0 > radius:
                    break
                if x0 > 0.0 and clip:  # the slopes to the ellipse's chord at major coordinate x0
                    if axis == 0:
                        xm, ym, ax_, ay_, cm, cn = d * x0, 0.0, ux_, uy_, cx, cy
                    else:
                        xm, ym, ax_, ay_, cm, cn = d * x0, 0.0, uy_, ux_, cy, cx
                    # points (major offset xm, minor offset y): alpha = X ax + Y ay, beta = Y ax - X ay
                    X = xm - cm
                    qa = ay_ * ay_ / (ea * ea) + ax_ * ax_ / eb2
                    qb = 2.0 * X * ax_ * ay_ * (1.0 / (ea * ea) - 1.0 / eb2)
                    qc = X * X * (ax_ * ax_ / (ea * ea) + ay_ * ay_ / eb2) - 1.0
                    disc = qb * qb - 4.0 * qa * qc
                    if disc < 0.0:
                        break  # the layer misses the ellipse: so do all after it
                    root = np.sqrt(disc)
                    slo = ((-qb - root) / (2.0 * qa) + cn) / x0 - _SLOPE_EPS
                    shi = ((-qb + root) / (2.0 * qa) + cn) / x0 + _SLOPE_EPS
                    m = 0
                    for k in range(nint):
                        a = max(lo[k], slo)
                        b = min(hi[k], shi)
                        if a <= b:
                            lo[m] = a
                            hi[m] = b
                            m += 1
                    nint = m
                    if nint == 0:
                        break
                nb_ = 0
                last = -(1 << 40)
                for k in range(nint):
                    y0 = min(lo[k] * x0, lo[k] * x1) - 1e-9
                    y1 = max(hi[k] * x0, hi[k] * x1) + 1e-9
                    ra = max(int(np.ceil(omin + y0 - 0.5)), last + 1)
                    rb = int(np.floor(omin + y1 + 0.5))
                    for r in range(ra, rb + 1):
                        work += 1
                        c = (r * ww + j if axis == 0 else j * ww + r) if 0 <= r < nmin else -1
                        if c >= 0 and free[c // ww, c % ww]:
                            if mark[c] == stamp:
                                continue
                            mark[c] = stamp
                            for e in range(home_start[c], home_start[c + 1] + (1 if c == tcell else 0)):
                                v = home_ids[e] if e < home_start[c + 1] else t
                                if closed[v]:
                                    continue
                                gv = gu + np.sqrt((px[v] - qu) ** 2 + (py[v] - ru) ** 2)
                                if gv >= g[v] or gv + h[v] > bound:
                                    continue  # cannot improve v, or cannot lie on a path within the bound
                                dxy = (ex[v] - ou) * (ey[v] - vu)
                                if dxy * su > 0.0 or dxy * sxy[v] > 0.0:
                                    continue  # not tangent at u or at v: the line cuts into a blocked pixel
                                work += int(gv - gu) + 1
                                if not los(free, qu, ru, px[v], py[v]):
                                    continue
                                g[v] = gv
                                parent[v] = u
                                heapq.heappush(heap, (gv + h[v], v))
                            continue
                        # blocked or off the map: the slopes whose ray meets this pixel end here
                        a = _span_lo(x0, x1, r - 0.5 - omin)
                        b = _span_hi(x0, x1, r + 0.5 - omin)
                        if nb_ > 0 and a <= bhi[nb_ - 1]:
                            bhi[nb_ - 1] = max(bhi[nb_ - 1], b)
                        else:
                            if nb_ == blo.shape[0]:
                                blo = np.concatenate((blo, np.empty(nb_)))
                                bhi = np.concatenate((bhi, np.empty(nb_)))
                            blo[nb_] = a
                            bhi[nb_] = b
                            nb_ += 1
                    last = max(last, rb)
                # the visible slopes that go on: the intervals minus the (slightly shrunk) spans
                m = 0
                p = 0
                for k in range(nint):
                    cur = lo[k]
                    while p < nb_ and bhi[p] - _SLOPE_EPS < cur:
                        p += 1
                    q = p
                    while q < nb_ and blo[q] + _SLOPE_EPS <= hi[k]:
                        a = blo[q] + _SLOPE_EPS
                        b = bhi[q] - _SLOPE_EPS
                        if a < b:
                            if a > cur:
                                if m + 1 >= nlo.shape[0]:
                                    nlo = np.concatenate((nlo, np.empty(nlo.shape[0])))
                                    nhi = np.concatenate((nhi, np.empty(nhi.shape[0])))
                                nlo[m] = cur
                                nhi[m] = a
                                m += 1
                            cur = max(cur, b)
                        q += 1
                    if cur < hi[k]:
                        if m + 1 >= nlo.shape[0]:
                            nlo = np.concatenate((nlo, np.empty(nlo.shape[0])))
                            nhi = np.concatenate((nhi, np.empty(nhi.shape[0])))
                        nlo[m] = cur
                        nhi[m] = hi[k]
                        m += 1
                if m > lo.shape[0]:
                    lo = np.empty(nlo.shape[0])
                    hi = np.empty(nlo.shape[0])
                lo[:m] = nlo[:m]
                hi[:m] = nhi[:m]
                nint = m
                j += d
    return parent, g, expanded, work, lower


def _window(shape: tuple[int, int], s: tuple[float, float], t: tuple[float, float],
            bound: float) -> tuple[int, int, int, int]:
    """Rows r0:r1, cols c0:c1 holding the ellipse |s p| + |p t| <= bound, plus 2 px (a path of
    that length never leaves it, so the crop changes no answer)."""
    cx, cy = (s[0] + t[0]) / 2, (s[1] + t[1]) / 2
    a = bound / 2  # semi-major axis; the ellipse lies in the disc of radius a around the centre
    d = math.hypot(t[0] - s[0], t[1] - s[1]) / 2
    b = math.sqrt(max(a * a - d * d, 0.0))
    ux, uy = ((t[0] - s[0]) / (2 * d), (t[1] - s[1]) / (2 * d)) if d > 0 else (1.0, 0.0)
    hx = math.sqrt((a * ux) ** 2 + (b * uy) ** 2)  # half extents of the rotated ellipse
    hy = math.sqrt((a * uy) ** 2 + (b * ux) ** 2)
    h, w = shape
    r0, r1 = max(int(math.floor(cy - hy)) - 2, 0), min(int(math.ceil(cy + hy)) + 3, h)
    c0, c1 = max(int(math.floor(cx - hx)) - 2, 0), min(int(math.ceil(cx + hx)) + 3, w)
    return r0, r1, c0, c1


def ellipse_corners(free: np.ndarray, s: tuple[float, float], t: tuple[float, float],
                    bound: float) -> tuple[np.ndarray, np.ndarray, tuple[int, int, int, int]]:
    """The convex corners (M, 2) and their blocked-pixel quadrants (M, 2) that can lie on a path
    from ``s`` to ``t`` no longer than ``bound`` (all of them for an infinite bound), and the
    window (r0, r1, c0, c1) of the map they were found in; corner coordinates are the map's."""
    f = as_free_mask(free)
    window = _window(f.shape, s, t, bound) if math.isfinite(bound) else (0, f.shape[0], 0, f.shape[1])
    r0, r1, c0, c1 = window
    corners, signs = _convex_corners(f[r0:r1, c0:c1])  # off the window counts as blocked: harmless
    corners += (c0, r0)
    if math.isfinite(bound):
        inside = (np.hypot(corners[:, 0] - s[0], corners[:, 1] - s[1])
                  + np.hypot(corners[:, 0] - t[0], corners[:, 1] - t[1])) <= bound
        corners, signs = corners[inside], signs[inside]
    return corners, signs, window


def _search(free: np.ndarray, start, goal, bound: float, max_corners: int | None,
            max_work: int | None) -> tuple[SearchResult | None, int, float]:
    """:func:`bounded_visibility_shortest` plus a lower bound of the optimum: ``(result, corners,
    lower)``; result None when not searched (too many corners) or stopped (work budget), and then
    ``lower`` is what is known (at least the straight-line distance); else ``lower`` is the
    result's length (inf when no path is that short)."""
    f = as_free_mask(free)
    w = f.shape[1]
    si, ti = _cell_index(f, start, "start"), _cell_index(f, goal, "goal")
    s, t = (float(si % w), float(si // w)), (float(ti % w), float(ti // w))
    d = math.hypot(t[0] - s[0], t[1] - s[1])
    if si == ti or los(f, s[0], s[1], t[0], t[1]):
        path = np.array([s, t]) if si != ti else np.array([s])
        return SearchResult(True, path, d, 1), 0, d
    if not bound >= d:  # also nan
        return SearchResult(False), 0, math.inf
    corners, signs, (r0, r1, c0, c1) = ellipse_corners(f, s, t, bound)
    m = len(corners)
    if max_corners is not None and (m > max_corners or (r1 - r0) * (c1 - c0) > REFERENCE_MAX_PIXELS):
        return None, m, d
    points = corners - CORNER_OFFSET * signs
    crop = np.ascontiguousarray(f[r0:r1, c0:c1])
    ch, cw = crop.shape
    # each corner's moved point lies in the free pixel diagonally opposite its blocked one
    home = ((corners[:, 1] - r0 - 0.5 * signs[:, 1]).astype(np.int64) * cw
            + (corners[:, 0] - c0 - 0.5 * signs[:, 0]).astype(np.int64))
    order = np.argsort(home, kind="stable")
    home_start = np.zeros(ch * cw + 1, np.int64 if m >= 2**31 else np.int32)
    np.cumsum(np.bincount(home, minlength=ch * cw), out=home_start[1:])
    ex = np.concatenate([corners[:, 0], [s[0], t[0]]]) - c0
    ey = np.concatenate([corners[:, 1], [s[1], t[1]]]) - r0
    px = np.concatenate([points[:, 0], [s[0], t[0]]]) - c0
    py = np.concatenate([points[:, 1], [s[1], t[1]]]) - r0
    sxy = np.concatenate([(signs[:, 0] * signs[:, 1]).astype(float), [0.0, 0.0]])
    budget = np.iinfo(np.int64).max if max_work is None else int(max_work)
    parent, g, expanded, _, lower = _lazy_astar(crop, ex, ey, px, py, sxy, home_start,
                                                order.astype(np.int64), float(bound), budget)
    if lower >= 0:
        return None, m, max(float(lower), d)
    if not np.isfinite(g[m + 1]):
        return SearchResult(False, expanded=int(expanded)), m, math.inf
    nodes = [m + 1]
    while nodes[-1] != m:
        nodes.append(int(parent[nodes[-1]]))
    inner = points[np.array(nodes[-2:0:-1], dtype=np.int64)].reshape(-1, 2)
    path = np.vstack([[s], inner, [t]])
    length = polyline_length(path)
    return SearchResult(True, path, length, int(expanded)), m, length


def bounded_visibility_shortest(free: np.ndarray, start, goal, bound: float, *,
                                max_corners: int | None = None,
                                max_work: int | None = None) -> tuple[SearchResult | None, int]:
    """The shortest any-angle path between the start and goal pixel centres among paths no longer
    than ``bound`` (exact within CORNER_OFFSET px per bend): ``(result, corners)``, result
    not-found when no path is that short, None when the ellipse holds more than ``max_corners``
    corners (nothing was searched) or the search ran past ``max_work`` (scanned cells plus
    line-of-sight steps; None: no limit)."""
    result, m, _ = _search(free, start, goal, bound, max_corners, max_work)
    return result, m


def anyangle_reference(free: np.ndarray, start, goal, *,
                       max_corners: int = REFERENCE_MAX_CORNERS,
                       max_work: int | None = REFERENCE_MAX_WORK) -> AnyAngleReference:
    """The any-angle reference of one query: the exact optimum unless the Theta* path's ellipse
    holds more than ``max_corners`` convex corners or the search needs more than ``max_work``;
    then the Theta* path, an upper bound, with the lower bound the search proved (``kind`` says
    which). ``result.found`` is False when start and goal are not connected."""
    theta = theta_star(free, start, goal)
    if not theta.found:
        return AnyAngleReference(theta, EXACT, 0, math.inf, math.inf)  # no path: exactly known
    exact, m, lower = _search(free, start, goal, theta.length + BOUND_SLACK_PX, max_corners, max_work)
    if exact is None or not exact.found:
        # too large, or (cannot happen: Theta*'s path is within the bound) nothing found
        low = min(lower, float(theta.length)) if exact is None else float(np.hypot(*np.subtract(goal, start)))
        return AnyAngleReference(theta, THETA, m, float(theta.length), low)
    # Theta* can tie the optimum and beat the exact path by its bends' offsets: keep the shorter
    best = exact if exact.length <= theta.length else theta
    return AnyAngleReference(best, EXACT, m, float(theta.length), float(best.length))
