"""The exact any-angle reference for one query: A* on the obstacle-corner visibility graph,
built lazily inside the ellipse a Theta* path bounds, with a size bound and an honest label.

Why a second visibility-graph search beside :func:`cprpn.search.anyangle.visibility_graph_shortest`:
that one builds the whole graph of a map (O(M^2) line-of-sight tests for M convex corners: 0.6 s
on a dense 480 px forest, 28 s on Moving AI's random512-40-7 with 52,000 corners), which pays
off over many queries of one map; a benchmark asks one or two queries per map. Here:

- a Theta* path (valid under the same rule, so never shorter than the optimum) gives an upper
  bound U; every point of a path of length <= U lies in the ellipse ``|s p| + |p t| <= U``, so only
  the corners inside it are nodes (on a forest Theta* is within 1 % of the optimum and the
  ellipse is a thin band around the straight line);
- A* (Euclidean heuristic) expands corners from the start and stops when it pops the goal;
  an expanded corner's edges are found on expansion, skipping corners that cannot improve
  (``g + |uv| >= g(v)``), that the bound rules out (``g + |uv| + h(v) > U``), and edges that are not
  tangent at both ends (see anyangle's note on the reduced visibility graph), before the one
  costly test: :func:`cprpn.search.geometry.los`, the very check the validator runs;
- when the ellipse holds more than ``max_corners`` corners (cost O(corners^2) in the worst case)
  the reference is the Theta* path, labelled as such (:data:`THETA`), never called the optimum.

Corners, offsets and the closed-square rule are anyangle's: the optimum is exact to within
CORNER_OFFSET px per bend, and every returned path passes ``path_collision_free``.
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
THETA = "theta-star"        # the reference is a Lazy Theta* path: near-optimal, not the optimum
# Corners inside the bounding ellipse above which the exact search is not attempted: its worst
# case is this squared in line-of-sight tests (measured: see benchmarks/anyangle_optimality.py).
REFERENCE_MAX_CORNERS = 20_000
BOUND_SLACK_PX = 1e-3  # room above Theta*'s length for the offsets of the exact path's bends


@dataclass(frozen=True)
class AnyAngleReference:
    """The reference path of one query: ``result`` (a SearchResult), ``kind`` (:data:`EXACT` or
    :data:`THETA`), ``corners`` (nodes of the bounded graph; 0 when no search was needed) and
    ``theta_length`` (the Theta* bound, inf when none was found)."""

    result: SearchResult
    kind: str
    corners: int
    theta_length: float

    @property
    def exact(self) -> bool:
        return self.kind == EXACT

    @property
    def length(self) -> float:
        return float(self.result.length)


@nb.njit(cache=True)
def _astar_corners(free, corners, points, signs, sx, sy, gx, gy, bound):
    """A* from (sx, sy) to (gx, gy) over ``points`` (moved corners; tests on the exact
    ``corners``). Node m is the start, m + 1 the goal. Returns (parent, g, expansions)."""
    m = corners.shape[0]
    n = m + 2
    s, t = m, m + 1
    ex = np.empty(n)
    ey = np.empty(n)
    px = np.empty(n)
    py = np.empty(n)
    ex[:m] = corners[:, 0]
    ey[:m] = corners[:, 1]
    px[:m] = points[:, 0]
    py[:m] = points[:, 1]
    ex[s] = px[s] = sx
    ey[s] = py[s] = sy
    ex[t] = px[t] = gx
    ey[t] = py[t] = gy
    h = np.sqrt((px - gx) ** 2 + (py - gy) ** 2)
    sxy = np.zeros(n)  # tangent test at a corner v: an edge (dx, dy) cuts in when dx*dy*sxy > 0
    sxy[:m] = signs[:, 0] * signs[:, 1]
    g = np.full(n, np.inf)
    parent = np.full(n, -1, np.int64)
    closed = np.zeros(n, np.bool_)
    g[s] = 0.0
    heap = [(h[s], s)]
    expanded = 0
    while len(heap) > 0:
        _, u = heapq.heappop(heap)
        if closed[u]:
            continue  # a stale entry: u was queued again with a smaller g
        closed[u] = True
        expanded += 1
        if u == t:
            break
        gu, xu, yu, qu, ru, su = g[u], ex[u], ey[u], px[u], py[u], sxy[u]
        for v in range(n):
            if closed[v]:
                continue
            gv = gu + math.sqrt((px[v] - qu) ** 2 + (py[v] - ru) ** 2)
            if gv >= g[v] or gv + h[v] > bound:
                continue  # cannot improve v, or cannot lie on a path within the bound
            dxy = (ex[v] - xu) * (ey[v] - yu)
            if dxy * su > 0.0 or dxy * sxy[v] > 0.0:
                continue  # not tangent at u or at v: the line cuts into a blocked pixel
            if not los(free, qu, ru, px[v], py[v]):
                continue
            g[v] = gv
            parent[v] = u
            heapq.heappush(heap, (gv + h[v], v))
    return parent, g, expanded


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


def bounded_visibility_shortest(free: np.ndarray, start, goal, bound: float, *,
                                max_corners: int | None = None) -> tuple[SearchResult | None, int]:
    """The shortest any-angle path between the start and goal pixel centres among paths no longer
    than ``bound`` (exact within CORNER_OFFSET px per bend): ``(result, corners)``, result
    not-found when no path is that short, None when the ellipse holds more than ``max_corners``
    corners (nothing was searched)."""
    f = as_free_mask(free)
    w = f.shape[1]
    si, ti = _cell_index(f, start, "start"), _cell_index(f, goal, "goal")
    s, t = (float(si % w), float(si // w)), (float(ti % w), float(ti // w))
    d = math.hypot(t[0] - s[0], t[1] - s[1])
    if si == ti or los(f, s[0], s[1], t[0], t[1]):
        path = np.array([s, t]) if si != ti else np.array([s])
        return SearchResult(True, path, d, 1), 0
    if not bound >= d:  # also nan
        return SearchResult(False), 0
    corners, signs, (r0, r1, c0, c1) = ellipse_corners(f, s, t, bound)
    m = len(corners)
    if max_corners is not None and m > max_corners:
        return None, m
    points = corners - CORNER_OFFSET * signs
    crop = np.ascontiguousarray(f[r0:r1, c0:c1])
    parent, g, expanded = _astar_corners(crop, corners - (c0, r0), points - (c0, r0), signs,
                                         s[0] - c0, s[1] - r0, t[0] - c0, t[1] - r0, float(bound))
    if not np.isfinite(g[m + 1]):
        return SearchResult(False, expanded=int(expanded)), m
    nodes = [m + 1]
    while nodes[-1] != m:
        nodes.append(int(parent[nodes[-1]]))
    inner = points[np.array(nodes[-2:0:-1], dtype=np.int64)].reshape(-1, 2)
    path = np.vstack([[s], inner, [t]])
    return SearchResult(True, path, polyline_length(path), int(expanded)), m


def anyangle_reference(free: np.ndarray, start, goal, *,
                       max_corners: int = REFERENCE_MAX_CORNERS) -> AnyAngleReference:
    """The any-angle reference of one query: the exact optimum when the Theta* path's ellipse
    holds at most ``max_corners`` convex corners, else the Theta* path, and ``kind`` says which.
    ``result.found`` is False when start and goal are not connected."""
    theta = theta_star(free, start, goal)
    if not theta.found:
        return AnyAngleReference(theta, EXACT, 0, math.inf)  # no path exists: exactly known
    exact, m = bounded_visibility_shortest(free, start, goal, theta.length + BOUND_SLACK_PX,
                                           max_corners=max_corners)
    if exact is None or not exact.found:
        # too large, or (cannot happen: Theta*'s path is within the bound) nothing found
        return AnyAngleReference(theta, THETA, m, float(theta.length))
    # Theta* can tie the optimum and beat the exact path by its bends' offsets: keep the shorter
    best = exact if exact.length <= theta.length else theta
    return AnyAngleReference(best, EXACT, m, float(theta.length))
