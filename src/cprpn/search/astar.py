"""Exact grid search: 8-connected A*, Dijkstra distance fields and reachability.

The graph is the Moving AI one (DESIGN §2): pixel centres are nodes, straight moves cost 1,
diagonal moves sqrt(2), and a diagonal move needs both orthogonal neighbours free (no corner
cutting). Every move of this graph passes :func:`cprpn.search.geometry.line_of_sight`.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numba as nb
import numpy as np
from scipy import ndimage

from cprpn.errors import ConfigError
from cprpn.maps.grid import check_point, point_cell
from cprpn.search.geometry import as_free_mask

SQRT2 = float(np.sqrt(2.0))
CLOSED = -2  # heap-slot marker of an expanded node

# The 8 moves: straight first, then diagonal. (d_row, d_col)
_DR = np.array([-1, 1, 0, 0, -1, -1, 1, 1], dtype=np.int64)
_DC = np.array([0, 0, -1, 1, -1, 1, -1, 1], dtype=np.int64)


@dataclass
class SearchResult:
    """Outcome of an exact search. ``path`` is (N, 2) float (x, y) pixel centres from the start
    pixel to the goal pixel, (0, 2) when not found; ``length`` is inf when not found;
    ``expanded`` counts the nodes taken off the open list."""

    found: bool
    path: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), dtype=float))
    length: float = float("inf")
    expanded: int = 0


# --- indexed binary min-heap with decrease-key ----------------------------------------------
# Slot i holds node hn[i] with keys (hf[i], hg[i]); pos[node] is its slot (-1: not in the heap,
# CLOSED: expanded). Keys live in slot order, not node order: sifting then reads contiguous
# memory, which measured about 3x faster than keys indexed by node. Order: smaller f, then
# larger g (the deeper node) among equal f.

@nb.njit(cache=True, inline="always")
def _before(fa, ga, fb, gb) -> bool:
    return fa < fb or (fa == fb and ga > gb)


@nb.njit(cache=True, inline="always")
def _heap_update(hf, hg, hn, pos, size, v, f, g) -> int:
    """Insert node v with keys (f, g), or lower its keys if it is queued; return the new size."""
    i = pos[v]
    if i == -1:
        i = size
        size += 1
    while i > 0:
        p = (i - 1) >> 1
        if not _before(f, g, hf[p], hg[p]):
            break
        hf[i] = hf[p]
        hg[i] = hg[p]
        hn[i] = hn[p]
        pos[hn[i]] = i
        i = p
    hf[i] = f
    hg[i] = g
    hn[i] = v
    pos[v] = i
    return size


@nb.njit(cache=True, inline="always")
def _heap_pop(hf, hg, hn, pos, size) -> int:
    """Remove the root (the caller reads hn[0] first) and mark it CLOSED; return the new size."""
    pos[hn[0]] = CLOSED
    size -= 1
    if size == 0:
        return 0
    vf = hf[size]
    vg = hg[size]
    vn = hn[size]
    i = 0
    while True:
        l = 2 * i + 1
        if l >= size:
            break
        m = l
        if l + 1 < size and _before(hf[l + 1], hg[l + 1], hf[l], hg[l]):
            m = l + 1
        if not _before(hf[m], hg[m], vf, vg):
            break
        hf[i] = hf[m]
        hg[i] = hg[m]
        hn[i] = hn[m]
        pos[hn[i]] = i
        i = m
    hf[i] = vf
    hg[i] = vg
    hn[i] = vn
    pos[vn] = i
    return size


@nb.njit(cache=True)
def _new_heap(n):
    return (np.empty(n, np.float64), np.empty(n, np.float64), np.empty(n, np.int32),
            np.full(n, -1, np.int32))


@nb.njit(cache=True, inline="always")
def _octile(r, c, gr, gc) -> float:
    dr = abs(r - gr)
    dc = abs(c - gc)
    return (dr + dc) + (SQRT2 - 2.0) * min(dr, dc)


@nb.njit(cache=True)
def _astar_core(free, start, goal, weight, dist, parent):
    """Best-first search on the 8-connected no-corner-cutting grid.

    ``dist`` (H*W, inf) and ``parent`` (H*W) are filled in place. goal < 0 means no goal
    (full Dijkstra when weight is 0). Returns the number of expansions.

    Costs are kept as exact integer pairs (straight moves, diagonal moves) and turned into a
    float by one fixed formula, so equal costs are bit-identical floats (a + b*sqrt(2) is
    never equal for different integer pairs, and distinct values differ by far more than
    rounding). Ties in f are then real ties, broken towards the larger g.
    """
    h, w = free.shape
    n = h * w
    hf, hg, hn, pos = _new_heap(n)
    ns = np.empty(n, np.int32)  # straight moves on the best known path (valid where dist < inf)
    nd = np.empty(n, np.int32)  # diagonal moves on it
    ns[start] = 0
    nd[start] = 0
    gr = goal // w if goal >= 0 else 0
    gc = goal % w if goal >= 0 else 0
    use_h = goal >= 0 and weight > 0.0
    exact_f = use_h and weight == 1.0
    dist[start] = 0.0
    f0 = weight * _octile(start // w, start % w, gr, gc) if use_h else 0.0
    size = _heap_update(hf, hg, hn, pos, 0, start, f0, 0.0)
    expanded = 0
    while size > 0:
        u = hn[0]
        size = _heap_pop(hf, hg, hn, pos, size)
        expanded += 1
        if u == goal:
            break
        ur = u // w
        uc = u % w
        for k in range(8):
            vr = ur + _DR[k]
            vc = uc + _DC[k]
            if vr < 0 or vr >= h or vc < 0 or vc >= w or not free[vr, vc]:
                continue
            sv = ns[u]
            dv = nd[u]
            if k >= 4:
                if not (free[vr, uc] and free[ur, vc]):
                    continue
                dv += 1
            else:
                sv += 1
            v = vr * w + vc
            if pos[v] == CLOSED:
                continue
            gv = sv + dv * SQRT2
            if gv < dist[v]:
                dist[v] = gv
                parent[v] = u
                ns[v] = sv
                nd[v] = dv
                if exact_f:
                    er = abs(vr - gr)
                    ec = abs(vc - gc)
                    hd = min(er, ec)
                    fv = (sv + er + ec - 2 * hd) + (dv + hd) * SQRT2
                elif use_h:
                    fv = gv + weight * _octile(vr, vc, gr, gc)
                else:
                    fv = gv
                size = _heap_update(hf, hg, hn, pos, size, v, fv, gv)
    return expanded


@nb.njit(cache=True)
def _trace(parent, start, goal, w):
    """(N, 2) float (x, y) pixel centres from start to goal following ``parent``."""
    n = 1
    v = goal
    while v != start:
        v = parent[v]
        n += 1
    out = np.empty((n, 2), np.float64)
    v = goal
    for i in range(n - 1, -1, -1):
        out[i, 0] = v % w
        out[i, 1] = v // w
        if i > 0:
            v = parent[v]
    return out


@nb.njit(cache=True)
def _reachable_core(free, start, goal) -> bool:
    # 4-connected BFS: the 8-connected no-corner-cutting graph has the same components.
    h, w = free.shape
    seen = np.zeros(h * w, np.bool_)
    queue = np.empty(h * w, np.int64)
    queue[0] = start
    seen[start] = True
    head, tail = 0, 1
    while head < tail:
        u = queue[head]
        head += 1
        if u == goal:
            return True
        ur = u // w
        uc = u % w
        for k in range(4):
            vr = ur + _DR[k]
            vc = uc + _DC[k]
            if 0 <= vr < h and 0 <= vc < w and free[vr, vc]:
                v = vr * w + vc
                if not seen[v]:
                    seen[v] = True
                    queue[tail] = v
                    tail += 1
    return False


def _cell_index(free: np.ndarray, p, name: str) -> int:
    r, c = point_cell(check_point(free, p, name))
    return r * free.shape[1] + c


def astar(free: np.ndarray, start, goal, *, heuristic_weight: float = 1.0) -> SearchResult:
    """Shortest 8-connected grid path (Moving AI rules) from the start pixel to the goal pixel.

    Optimal for heuristic_weight = 1 (consistent octile heuristic, closed set); a weight w > 1
    trades optimality for speed with length <= w * optimum. Start and goal are (x, y) points,
    rounded to their pixels; InvalidPointError names "start"/"goal" when outside the map or
    blocked. An unreachable goal gives found=False.
    """
    f = as_free_mask(free)
    if not np.isfinite(heuristic_weight) or heuristic_weight < 1.0:
        raise ConfigError(f"heuristic_weight must be a number >= 1, got {heuristic_weight!r}")
    s = _cell_index(f, start, "start")
    g = _cell_index(f, goal, "goal")
    n = f.size
    dist = np.full(n, np.inf)
    parent = np.empty(n, dtype=np.int32)  # read only along the found path
    expanded = int(_astar_core(f, s, g, float(heuristic_weight), dist, parent))
    if not np.isfinite(dist[g]):
        return SearchResult(False, expanded=expanded)
    return SearchResult(True, _trace(parent, s, g, f.shape[1]), float(dist[g]), expanded)


def distance_field(free: np.ndarray, source) -> np.ndarray:
    """(H, W) float64 exact 8-connected (no corner cutting) distance from the source pixel to
    every pixel; inf where blocked or unreachable. Raises InvalidPointError("source", ...)."""
    f = as_free_mask(free)
    s = _cell_index(f, source, "source")
    dist = np.full(f.size, np.inf)
    parent = np.empty(f.size, dtype=np.int32)
    _astar_core(f, s, -1, 0.0, dist, parent)
    return dist.reshape(f.shape)


def reachable(free: np.ndarray, start, goal) -> bool:
    """True iff a grid (and hence any collision-free) path joins the start and goal pixels."""
    f = as_free_mask(free)
    return bool(_reachable_core(f, _cell_index(f, start, "start"), _cell_index(f, goal, "goal")))


def free_components(free: np.ndarray) -> tuple[np.ndarray, int]:
    """Label the connected components of free space: ((H, W) int32 labels, count), 0 = blocked.

    4-connectivity, which for the no-corner-cutting 8-connected graph (and for supercover
    segments) gives exactly the same components.
    """
    f = as_free_mask(free)
    labels, n = ndimage.label(f)
    return labels.astype(np.int32, copy=False), int(n)
