"""Exact grid search: 8-connected A* and Dijkstra distance fields.

The graph is the Moving AI one (DESIGN §2): pixel centres are nodes, straight moves cost 1,
diagonal moves sqrt(2), and a diagonal move needs both orthogonal neighbours free (no corner
cutting). Every move of this graph passes :func:`cprpn.search.geometry.line_of_sight`.
"""
from __future__ import annotations

import math

import threading
from collections.abc import Callable
from dataclasses import dataclass, field

import numba as nb
import numpy as np

from cprpn.errors import ConfigError
from cprpn.maps.grid import check_point, point_cell
from cprpn.search.cancel import NO_FLAG, POLL_MASK, flag_set, raise_if_set
from cprpn.search.geometry import as_free_mask

SQRT2 = float(np.sqrt(2.0))
CLOSED = -2  # heap-slot marker of an expanded node
STOP_CHECK_EXPANSIONS = 4096  # expansions between two should_stop() calls (A*: ~0.2 ms, Theta*: ~1 ms)
_UNLIMITED = np.iinfo(np.int64).max
_NEW, _RUNNING, _DONE = 0, 1, 2  # state[1] of a resumable search

# The 8 moves: straight first, then diagonal. (d_row, d_col)
_DR = np.array([-1, 1, 0, 0, -1, -1, 1, 1], dtype=np.int64)
_DC = np.array([0, 0, -1, 1, -1, 1, -1, 1], dtype=np.int64)


@dataclass
class SearchResult:
    """Outcome of an exact search. ``path`` is (N, 2) float (x, y) pixel centres from the start
    pixel to the goal pixel, (0, 2) when not found; ``length`` is inf when not found;
    ``expanded`` counts the nodes taken off the open list. ``stopped`` is True when the search
    was interrupted (``should_stop`` or ``max_expansions``) before it could decide: then
    ``found`` is False but nothing is proven about the goal."""

    found: bool
    path: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), dtype=float))
    length: float = float("inf")
    expanded: int = 0
    stopped: bool = False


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


class Workspace:
    """The per-node buffers of the exact searches, reused from query to query.

    Why: a search touches the nodes it expands, but clearing map-sized arrays (distances to inf,
    heap positions to -1) touches every node — at 3840² about 0.1 s before the first expansion,
    which a deadline or a small query should not pay. Instead each node carries the number of the
    search that last wrote it (``stamp``): a node whose stamp is not the current search's is
    unvisited, whatever its other entries hold. The buffers are allocated lazily (``np.empty``,
    zeroed stamps: pages are mapped when first written) and kept per thread (:func:`workspace`),
    since the HTTP service runs one planner on several worker threads.
    """

    def __init__(self) -> None:
        self.capacity = 0
        self.generation = 0

    def take(self, n: int):
        """(dist, parent, hf, hg, hn, pos, ns, nd, stamp, generation) for a search of ``n`` nodes."""
        if n > self.capacity:
            self.dist = np.empty(n, np.float64)
            self.parent = np.empty(n, np.int32)
            self.hf, self.hg = np.empty(n, np.float64), np.empty(n, np.float64)
            self.hn, self.pos = np.empty(n, np.int32), np.empty(n, np.int32)
            self.ns, self.nd = np.empty(n, np.int32), np.empty(n, np.int32)
            self.stamp = np.zeros(n, np.int32)
            self.capacity, self.generation = n, 0
        self.generation += 1
        if self.generation >= np.iinfo(np.int32).max:
            self.stamp[:] = 0
            self.generation = 1
        return (self.dist, self.parent, self.hf, self.hg, self.hn, self.pos, self.ns, self.nd,
                self.stamp, self.generation)


_LOCAL = threading.local()


def workspace() -> Workspace:
    """This thread's search buffers (see :class:`Workspace`)."""
    ws = getattr(_LOCAL, "workspace", None)
    if ws is None:
        ws = _LOCAL.workspace = Workspace()
    return ws


@nb.njit(cache=True, inline="always")
def _touch(stamp, gen, dist, pos, v) -> None:
    """Make node ``v`` a fresh node of search ``gen`` unless this search wrote it already."""
    if stamp[v] != gen:
        stamp[v] = gen
        dist[v] = np.inf
        pos[v] = -1


@nb.njit(cache=True, inline="always")
def _octile(r, c, gr, gc) -> float:
    dr = abs(r - gr)
    dc = abs(c - gc)
    return (dr + dc) + (SQRT2 - 2.0) * min(dr, dc)


@nb.njit(cache=True)
def _astar_core(free, start, goal, weight, dist, parent, hf, hg, hn, pos, ns, nd, stamp, gen, state, budget):
    """Best-first search on the 8-connected no-corner-cutting grid, resumable.

    ``dist`` and ``parent`` (H*W) are filled in place; a node's entries count only where
    ``stamp`` holds this search's ``gen`` (see :class:`Workspace`). goal < 0 means no goal
    (full Dijkstra when weight is 0). All search state lives in the caller's arrays (the heap
    hf/hg/hn/pos of a Workspace, the move counts ns/nd, ``state`` = [heap size, phase]), so a
    call runs at most ``budget`` expansions and the next call goes on exactly where it stopped;
    phase becomes _DONE when the goal is expanded or the open list is empty. Returns the number
    of expansions of this call.

    Costs are kept as exact integer pairs (straight moves, diagonal moves) and turned into a
    float by one fixed formula, so equal costs are bit-identical floats (a + b*sqrt(2) is
    never equal for different integer pairs, and distinct values differ by far more than
    rounding). Ties in f are then real ties, broken towards the larger g.
    """
    h, w = free.shape
    gr = goal // w if goal >= 0 else 0
    gc = goal % w if goal >= 0 else 0
    use_h = goal >= 0 and weight > 0.0
    exact_f = use_h and weight == 1.0
    size = state[0]
    if state[1] == _NEW:
        _touch(stamp, gen, dist, pos, start)
        ns[start] = 0  # ns / nd: straight and diagonal moves on the best known path
        nd[start] = 0
        dist[start] = 0.0
        f0 = weight * _octile(start // w, start % w, gr, gc) if use_h else 0.0
        size = _heap_update(hf, hg, hn, pos, 0, start, f0, 0.0)
        state[1] = _RUNNING
    expanded = 0
    while size > 0 and expanded < budget:
        u = hn[0]
        size = _heap_pop(hf, hg, hn, pos, size)
        expanded += 1
        if u == goal:
            state[1] = _DONE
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
            _touch(stamp, gen, dist, pos, v)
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
    if size == 0:
        state[1] = _DONE
    state[0] = size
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


def _cell_index(free: np.ndarray, p, name: str) -> int:
    r, c = point_cell(check_point(free, p, name))
    return r * free.shape[1] + c


def run_search(step: Callable[[int], int], state: np.ndarray,
               should_stop: Callable[[], bool] | None = None,
               max_expansions: int | None = None) -> tuple[int, bool]:
    """Drive a resumable search kernel to its end; returns (expansions, stopped).

    ``step(budget)`` runs at most ``budget`` expansions and returns how many it ran; ``state[1]``
    says when the search is finished. Without ``should_stop`` and ``max_expansions`` the kernel
    runs in one call (no overhead); otherwise in chunks of STOP_CHECK_EXPANSIONS, asking
    ``should_stop()`` between chunks (never before the first one, so a search that ends within
    one chunk is not stopped), and stopping at ``max_expansions`` expansions in all.
    """
    if max_expansions is not None and (isinstance(max_expansions, bool) or not isinstance(max_expansions, int)
                                       or max_expansions < 1):
        raise ConfigError(f"max_expansions must be a positive integer, got {max_expansions!r}")
    chunk = _UNLIMITED if should_stop is None else STOP_CHECK_EXPANSIONS
    total = 0
    while True:
        budget = chunk if max_expansions is None else min(chunk, max_expansions - total)
        total += int(step(budget))
        if state[1] == _DONE:
            return total, False
        if (max_expansions is not None and total >= max_expansions) or (should_stop is not None and should_stop()):
            return total, True


def check_heuristic_weight(value, name: str = "heuristic_weight") -> float:
    """A heuristic weight: a finite number >= 1 (length <= weight x optimum), else ConfigError
    naming ``name``; the one check behind ``--heuristic-weight``, HTTP and the planners."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ConfigError(f"{name} must be a number >= 1, got {value!r}")
    w = float(value)
    if not (math.isfinite(w) and w >= 1.0):
        raise ConfigError(f"{name} must be a number >= 1, got {w:g}")
    return w


def astar(free: np.ndarray, start, goal, *, heuristic_weight: float = 1.0,
          should_stop: Callable[[], bool] | None = None, max_expansions: int | None = None) -> SearchResult:
    """Shortest 8-connected grid path (Moving AI rules) from the start pixel to the goal pixel.

    Optimal for heuristic_weight = 1 (consistent octile heuristic, closed set); a weight w > 1
    trades optimality for speed with length <= w * optimum. Start and goal are (x, y) points,
    rounded to their pixels; InvalidPointError names "start"/"goal" when outside the map or
    blocked. An unreachable goal gives found=False. ``should_stop`` (asked every
    STOP_CHECK_EXPANSIONS expansions) and ``max_expansions`` interrupt the search: the result
    then has found=False and stopped=True.
    """
    f = as_free_mask(free)
    check_heuristic_weight(heuristic_weight)
    s = _cell_index(f, start, "start")
    g = _cell_index(f, goal, "goal")
    dist, parent, hf, hg, hn, pos, ns, nd, stamp, gen = workspace().take(f.size)
    state = np.zeros(2, np.int64)
    weight = float(heuristic_weight)
    expanded, stopped = run_search(
        lambda budget: _astar_core(f, s, g, weight, dist, parent, hf, hg, hn, pos, ns, nd, stamp, gen,
                                   state, budget),
        state, should_stop, max_expansions)
    if stopped:
        return SearchResult(False, expanded=expanded, stopped=True)
    if stamp[g] != gen or not np.isfinite(dist[g]):
        return SearchResult(False, expanded=expanded)
    return SearchResult(True, _trace(parent, s, g, f.shape[1]), float(dist[g]), expanded)


def distance_field(free: np.ndarray, source, cancel: np.ndarray = NO_FLAG) -> np.ndarray:
    """(H, W) float64 exact 8-connected (no corner cutting) distance from the source pixel to
    every pixel; inf where blocked or unreachable. Raises InvalidPointError("source", ...).
    ``cancel``: a deadline's flag (:mod:`cprpn.search.cancel`), polled while the field grows;
    Interrupted when it stopped it."""
    f = as_free_mask(free)
    s = _cell_index(f, source, "source")
    out = _dial_field(f, s, cancel).reshape(f.shape)
    raise_if_set(cancel, "the distance field")
    return out


@nb.njit(cache=True, nogil=True)
def _dial_field(free, src, cancel):
    """Dijkstra with Dial's buckets of width 1 (the smallest step cost): a label in bucket
    [b, b+1) can only be lowered by a node at least one step closer, i.e. from an earlier bucket,
    so a bucket's nodes are final in any order and no heap is needed. Steps cost 1 or sqrt(2) < 2,
    so a relaxation lands one or two buckets ahead: three rotating buckets suffice. Measured
    2.5x faster than the heap search on a 256² forest view (the corridor hint's two fields); the
    eight neighbours written out (no tuple indexed by the loop counter, which numba compiles to
    a lookup per step) made it another 3-7x faster (0.2 ms at 120², 1.4 ms at 240², 14 ms at
    640²; same distances bit for bit)."""
    h, w = free.shape
    n = h * w
    fr = free.ravel()
    dist = np.empty(n)
    for i in range(0, n, 1 << 16):  # filled in slices, polled: a large map's field is abandoned at once
        if flag_set(cancel):
            return dist
        dist[i:min(i + (1 << 16), n)] = np.inf
    done = np.zeros(n, np.bool_)
    cap = max(64, n // 8)
    cur, nxt, nxt2 = np.empty(cap, np.int32), np.empty(cap, np.int32), np.empty(cap, np.int32)
    n_cur, n_nxt, n_nxt2 = 1, 0, 0
    cur[0] = src
    dist[src] = 0.0
    level = 0.0  # the current bucket is [level, level + 1)
    while n_cur + n_nxt + n_nxt2 > 0:
        # room for every push this bucket can make (8 a node ahead, 4 diagonals two ahead), so
        # the inner loop has no bound checks (per node they halved its speed)
        while n_nxt + 8 * n_cur > nxt.shape[0]:
            nxt = _grown(nxt)
        while n_nxt2 + 4 * n_cur > nxt2.shape[0]:
            nxt2 = _grown(nxt2)
        for j in range(n_cur):
            if (j & POLL_MASK) == 0 and flag_set(cancel):
                return dist
            u = cur[j]
            if done[u]:  # a stale entry: u was lowered into an earlier bucket
                continue
            done[u] = True
            du = dist[u]
            ur = u // w
            uc = u - ur * w
            fn = ur > 0 and fr[u - w]
            fs = ur < h - 1 and fr[u + w]
            fw = uc > 0 and fr[u - 1]
            fe = uc < w - 1 and fr[u + 1]
            d1 = du + 1.0  # a straight step lands in the next bucket
            if fn and d1 < dist[u - w]:
                dist[u - w] = d1
                nxt[n_nxt] = u - w
                n_nxt += 1
            if fs and d1 < dist[u + w]:
                dist[u + w] = d1
                nxt[n_nxt] = u + w
                n_nxt += 1
            if fw and d1 < dist[u - 1]:
                dist[u - 1] = d1
                nxt[n_nxt] = u - 1
                n_nxt += 1
            if fe and d1 < dist[u + 1]:
                dist[u + 1] = d1
                nxt[n_nxt] = u + 1
                n_nxt += 1
            d2 = du + SQRT2  # a diagonal (both orthogonal neighbours free: no corner cutting)
            far = d2 >= level + 2.0  # ... lands one or two buckets ahead
            for v, ok in ((u - w - 1, fn and fw), (u - w + 1, fn and fe),
                          (u + w - 1, fs and fw), (u + w + 1, fs and fe)):
                if ok and fr[v] and d2 < dist[v]:
                    dist[v] = d2
                    if far:
                        nxt2[n_nxt2] = v
                        n_nxt2 += 1
                    else:
                        nxt[n_nxt] = v
                        n_nxt += 1
        cur, nxt, nxt2 = nxt, nxt2, cur
        n_cur, n_nxt, n_nxt2 = n_nxt, n_nxt2, 0
        level += 1.0
    return dist


@nb.njit(cache=True)
def _grown(a):
    out = np.empty(2 * a.shape[0], a.dtype)
    out[:a.shape[0]] = a
    return out
