"""Any-angle search: Lazy Theta* on pixel centres, with the supercover line of sight.

Lazy Theta* (Nash, Koenig and Tovey, AAAI 2010) searches the same 8-connected grid as A*
but lets a node take its parent's parent as its own parent when the two see each other, so
paths bend only where obstacles force them. Line of sight is checked lazily, once per
expansion, with the same supercover rule as :func:`cprpn.search.geometry.los` (its exact
integer form for pixel centres), so every returned path passes
:func:`cprpn.search.geometry.path_collision_free`. One change to the published algorithm: a
node whose optimistic key proves wrong on expansion is queued again when another node now
comes first. With that, every expanded node's g is at most its 8-connected grid distance (the
A* argument goes through: Euclidean h is consistent and open keys never exceed grid distance
plus h), so Theta* paths are never longer than the A* optimum; plain Lazy Theta* can be
(tests/test_search_anyangle.py has such a map).
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numba as nb
import numpy as np

from cprpn.search.astar import (
    _DC, _DONE, _DR, _NEW, _RUNNING, CLOSED, SQRT2, SearchResult, _before, _cell_index, _heap_pop,
    _heap_update, _touch, _trace, run_search, workspace,
)
from cprpn.search.geometry import as_free_mask, los, los_centres, polyline_length

if TYPE_CHECKING:  # scipy.sparse (~0.15 s of start-up) is imported where the graph is built
    from scipy import sparse


@nb.njit(cache=True, inline="always")
def _euclid(a, b, w) -> float:
    dr = a // w - b // w
    dc = a % w - b % w
    return np.sqrt(dr * dr + dc * dc)


@nb.njit(cache=True, inline="always")
def _sees(free, a, b, w) -> bool:
    return los_centres(free, a % w, a // w, b % w, b // w)


@nb.njit(cache=True)
def _lazy_theta_core(free, start, goal, g, parent, hf, hg, hn, pos, stamp, gen, state, budget):
    """Fill ``g`` and ``parent`` (flat arrays, valid where ``stamp`` == ``gen``, see
    astar.Workspace); resumable like astar._astar_core (heap and ``state`` = [heap size, phase]
    in the caller's arrays, at most ``budget`` expansions per call). Returns the number of
    expansions of this call."""
    h, w = free.shape
    size = state[0]
    if state[1] == _NEW:
        _touch(stamp, gen, g, pos, start)
        g[start] = 0.0
        parent[start] = start
        size = _heap_update(hf, hg, hn, pos, 0, start, _euclid(start, goal, w), 0.0)
        state[1] = _RUNNING
    expanded = 0
    while size > 0 and expanded < budget:
        u = hn[0]
        size = _heap_pop(hf, hg, hn, pos, size)
        ur = u // w
        uc = u % w
        p = parent[u]
        if p != u and not _sees(free, p, u, w):
            # The assumed shortcut is blocked: fall back to the best closed grid neighbour.
            best = np.inf
            bp = -1
            for k in range(8):
                vr = ur + _DR[k]
                vc = uc + _DC[k]
                if vr < 0 or vr >= h or vc < 0 or vc >= w or not free[vr, vc]:
                    continue
                if k >= 4:
                    if not (free[vr, uc] and free[ur, vc]):
                        continue
                    step = SQRT2
                else:
                    step = 1.0
                v = vr * w + vc
                if stamp[v] == gen and pos[v] == CLOSED and g[v] + step < best:
                    best = g[v] + step
                    bp = v
            g[u] = best
            parent[u] = bp
            # Its key was optimistic; if another node now comes first, queue it again with
            # the true key. This keeps every expanded g within the grid distance (so Theta*
            # never returns a path longer than A*'s), which plain Lazy Theta* does not.
            fu = best + _euclid(u, goal, w)
            if size > 0 and _before(hf[0], hg[0], fu, best):
                pos[u] = -1
                size = _heap_update(hf, hg, hn, pos, size, u, fu, best)
                continue
        expanded += 1
        if u == goal:
            state[1] = _DONE
            break
        pu = parent[u]
        gp = g[pu]
        for k in range(8):
            vr = ur + _DR[k]
            vc = uc + _DC[k]
            if vr < 0 or vr >= h or vc < 0 or vc >= w or not free[vr, vc]:
                continue
            if k >= 4 and not (free[vr, uc] and free[ur, vc]):
                continue
            v = vr * w + vc
            _touch(stamp, gen, g, pos, v)
            if pos[v] == CLOSED:
                continue
            gv = gp + _euclid(pu, v, w)  # optimistic: assumes pu sees v, checked on expansion
            if gv < g[v]:
                g[v] = gv
                parent[v] = pu
                size = _heap_update(hf, hg, hn, pos, size, v, gv + _euclid(v, goal, w), gv)
    if size == 0:
        state[1] = _DONE
    state[0] = size
    return expanded


# String pulling looks at most this many vertices ahead: every path of fewer vertices gets the
# full greedy pass, and a maze path of 67,000 vertices takes 0.3 s instead of 45 s (quadratic).
SHORTCUT_WINDOW = 256


@nb.njit(cache=True)
def _shortcut(free, path):
    """Greedy string pulling over pixel-centre vertices: from each kept vertex jump to the
    farthest vertex it sees among the next SHORTCUT_WINDOW."""
    n = path.shape[0]
    keep = np.empty(n, np.int64)
    m = 0
    i = 0
    keep[m] = 0
    m += 1
    while i < n - 1:
        j = min(n - 1, i + SHORTCUT_WINDOW)
        while j > i + 1 and not los_centres(free, int(path[i, 0]), int(path[i, 1]),
                                            int(path[j, 0]), int(path[j, 1])):
            j -= 1
        keep[m] = j
        m += 1
        i = j
    return path[keep[:m]].copy()


@nb.njit(cache=True)
def _compress(path):
    """Drop path vertices that lie exactly on the straight line between their neighbours."""
    n = path.shape[0]
    if n <= 2:
        return path.copy()
    keep = np.ones(n, np.bool_)
    last = 0
    for i in range(1, n - 1):
        ax = path[i, 0] - path[last, 0]
        ay = path[i, 1] - path[last, 1]
        bx = path[i + 1, 0] - path[i, 0]
        by = path[i + 1, 1] - path[i, 1]
        if ax * by - ay * bx == 0.0 and ax * bx + ay * by > 0.0:
            keep[i] = False
        else:
            last = i
    return path[keep].copy()


def theta_star(free: np.ndarray, start, goal, *, shortcut: bool = True,
               should_stop: Callable[[], bool] | None = None,
               max_expansions: int | None = None) -> SearchResult:
    """Any-angle path between the start and goal pixel centres (Lazy Theta*).

    Vertices are pixel centres; every segment has supercover line of sight. The length is
    within 1 % of the continuous optimum on forests but not in general (benchmarks/
    anyangle_optimality.py: 18 % longer on random512-40-7, 32 % on a 1 px corridor maze, whose
    staircase corners only corner points can cut) and never above the 8-connected grid optimum. ``shortcut`` runs a final greedy string-pulling pass,
    which can only shorten the path. Same validation, not-found and interruption behaviour
    (``should_stop``, ``max_expansions``, ``stopped``) as astar().
    """
    f = as_free_mask(free)
    s = _cell_index(f, start, "start")
    t = _cell_index(f, goal, "goal")
    g, parent, hf, hg, hn, pos, _, _, stamp, gen = workspace().take(f.size)
    state = np.zeros(2, np.int64)
    expanded, stopped = run_search(
        lambda budget: _lazy_theta_core(f, s, t, g, parent, hf, hg, hn, pos, stamp, gen, state, budget),
        state, should_stop, max_expansions)
    if stopped:
        return SearchResult(False, expanded=expanded, stopped=True)
    if stamp[t] != gen or not np.isfinite(g[t]):
        return SearchResult(False, expanded=expanded)
    path = _trace(parent, s, t, f.shape[1])
    if shortcut and len(path) > 2:
        path = _shortcut(f, path)
    path = _compress(path)
    return SearchResult(True, path, polyline_length(path), expanded)


# --- the exact any-angle optimum: visibility graph over convex obstacle corners ---------------
#
# With obstacles the closed squares of blocked pixels, a shortest path bends only at convex
# obstacle corners: lattice points (x, y half-integers) with exactly one blocked pixel among the
# four around them (out-of-map counts as blocked, so map borders add none). A path through the
# corner itself touches the blocked pixel, so it is the infimum, not an allowed path; we move
# each corner CORNER_OFFSET px diagonally away from its blocked pixel, check the moved segments
# with the same supercover line of sight, and get allowed paths whose length is the infimum to
# within CORNER_OFFSET per bend. Only bitangent edges can be on a shortest path (the reduced
# visibility graph): at a corner whose blocked pixel lies in quadrant (sx, sy), the line of the
# edge must not cut into that quadrant, i.e. (dx * sx) * (dy * sy) <= 0.

CORNER_OFFSET = 1e-6  # px


@dataclass(frozen=True)
class CornerGraph:
    """Reduced visibility graph of one free mask: ``corners`` (M, 2) exact corner points,
    ``points`` (M, 2) the moved points paths use, ``signs`` (M, 2) the quadrant (sx, sy) of each
    corner's blocked pixel, ``edges`` an (M, M) CSR matrix of segment lengths (both ways)."""

    free: np.ndarray
    corners: np.ndarray
    points: np.ndarray
    signs: np.ndarray
    edges: sparse.csr_matrix


def _convex_corners(free: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    blocked = np.pad(~free, 1, constant_values=True)
    tl, tr = blocked[:-1, :-1], blocked[:-1, 1:]   # corner (i, j) sits at x = j - 0.5, y = i - 0.5
    bl, br = blocked[1:, :-1], blocked[1:, 1:]
    one = (tl.astype(np.int8) + tr + bl + br) == 1
    i, j = np.nonzero(one)
    corners = np.stack([j - 0.5, i - 0.5], axis=1)
    signs = np.stack([np.where(tr[i, j] | br[i, j], 1, -1), np.where(bl[i, j] | br[i, j], 1, -1)], axis=1)
    return corners.astype(float), signs.astype(np.int64)


@nb.njit(cache=True)
def _corner_edges(free, corners, points, signs):
    m = corners.shape[0]
    cap = 1024
    ea = np.empty(cap, np.int64)
    eb = np.empty(cap, np.int64)
    n = 0
    for a in range(m):
        for b in range(a + 1, m):
            dx = corners[b, 0] - corners[a, 0]
            dy = corners[b, 1] - corners[a, 1]
            if dx * signs[a, 0] * dy * signs[a, 1] > 0.0 or dx * signs[b, 0] * dy * signs[b, 1] > 0.0:
                continue
            if los(free, points[a, 0], points[a, 1], points[b, 0], points[b, 1]):
                if n == cap:
                    cap *= 2
                    na = np.empty(cap, np.int64)
                    nb_ = np.empty(cap, np.int64)
                    na[:n] = ea[:n]
                    nb_[:n] = eb[:n]
                    ea, eb = na, nb_
                ea[n] = a
                eb[n] = b
                n += 1
    return ea[:n].copy(), eb[:n].copy()


@nb.njit(cache=True)
def _point_edges(free, x, y, corners, points, signs):
    """Corners a pixel-centre point (x, y) sees along a tangent at the corner end."""
    m = corners.shape[0]
    keep = np.zeros(m, np.bool_)
    for a in range(m):
        dx = x - corners[a, 0]
        dy = y - corners[a, 1]
        if dx * signs[a, 0] * dy * signs[a, 1] > 0.0:
            continue
        keep[a] = los(free, x, y, points[a, 0], points[a, 1])
    return np.nonzero(keep)[0]


def corner_count(free: np.ndarray) -> int:
    """Number of convex obstacle corners M of a free mask: the visibility graph costs O(M^2)
    line-of-sight tests, so callers use this to decide whether the exact optimum is affordable."""
    return len(_convex_corners(as_free_mask(free))[0])


def corner_graph(free: np.ndarray) -> CornerGraph:
    """Build the reduced visibility graph of a free mask (O(M^2) line-of-sight tests for M
    corners; about a second on a dense 480 x 480 forest). Reuse it across queries."""
    from scipy import sparse

    f = as_free_mask(free)
    corners, signs = _convex_corners(f)
    points = corners - CORNER_OFFSET * signs
    ea, eb = _corner_edges(f, corners, points, signs)
    lengths = np.hypot(*(points[eb] - points[ea]).T)
    m = len(corners)
    edges = sparse.coo_matrix((np.concatenate([lengths, lengths]),
                               (np.concatenate([ea, eb]), np.concatenate([eb, ea]))), shape=(m, m)).tocsr()
    return CornerGraph(f.copy(), corners, points, signs, edges)


def visibility_graph_shortest(free: np.ndarray, start, goal, *,
                              graph: CornerGraph | None = None) -> SearchResult:
    """The shortest collision-free path between the start and goal pixel centres over all
    any-angle paths (the continuous optimum of the pixel world, to within CORNER_OFFSET px per
    bend). A slow exact reference for Theta* and for ground truth; pass ``graph`` (from
    :func:`corner_graph` on the same mask) to amortise its build over many queries.
    ``expanded`` reports the number of graph nodes. Same validation as astar()."""
    from scipy import sparse
    from scipy.sparse import csgraph

    f = as_free_mask(free)
    s = _cell_index(f, start, "start")
    t = _cell_index(f, goal, "goal")
    w = f.shape[1]
    sx, sy, gx, gy = float(s % w), float(s // w), float(t % w), float(t // w)
    if graph is None:
        graph = corner_graph(f)
    elif graph.free.shape != f.shape or not np.array_equal(graph.free, f):
        raise ValueError("the corner graph was built for a different free mask")
    m = len(graph.corners)
    if s == t or los(f, sx, sy, gx, gy):
        path = np.array([[sx, sy], [gx, gy]]) if s != t else np.array([[sx, sy]])
        return SearchResult(True, path, float(np.hypot(gx - sx, gy - sy)), m + 2)
    ns = _point_edges(f, sx, sy, graph.corners, graph.points, graph.signs)
    nt = _point_edges(f, gx, gy, graph.corners, graph.points, graph.signs)
    if len(ns) == 0 or len(nt) == 0:
        return SearchResult(False, expanded=m + 2)
    ds = np.hypot(graph.points[ns, 0] - sx, graph.points[ns, 1] - sy)
    dt = np.hypot(graph.points[nt, 0] - gx, graph.points[nt, 1] - gy)
    link = sparse.coo_matrix((np.concatenate([ds, dt]),
                              (np.concatenate([np.full(len(ns), m), np.full(len(nt), m + 1)]),
                               np.concatenate([ns, nt]))), shape=(m + 2, m + 2))
    full = sparse.bmat([[graph.edges, None], [None, sparse.csr_matrix((2, 2))]]).tocsr() + link + link.T
    dist, pred = csgraph.dijkstra(full, directed=True, indices=m, return_predecessors=True)
    if not np.isfinite(dist[m + 1]):
        return SearchResult(False, expanded=m + 2)
    nodes = [m + 1]
    while nodes[-1] != m:
        nodes.append(int(pred[nodes[-1]]))
    pts = np.vstack([[[sx, sy]], graph.points[nodes[-2:0:-1]], [[gx, gy]]])
    return SearchResult(True, pts, polyline_length(pts), m + 2)
