"""The lazy 2-D obstacle heuristic of Hybrid-A* (issue 29): the exact 8-connected distance to
the goal through the C-space projection, computed only where the search asks for it.

What it replaces: :func:`cprpn.kinematics.collision.cspace_projection` (is there a heading bin
at which the footprint fits?) and then :func:`cprpn.search.astar.distance_field` over the whole
search crop, before the first expansion — O(crop) work, ~350 of 534 ms of a 1920² car query.
Here (as Nav2's Smac planner does it) the field is a resumable 2-D A* from the goal towards the
search's start (priority g + octile distance to the start); a query for a cell resumes it until
that cell is closed (its distance is then final, since the octile distance is a consistent
heuristic) or the open set is empty (the cell is unreachable: inf, as in the field). Each pixel's
passability (the test :func:`~cprpn.kinematics.collision.any_heading_valid` makes, or a free
pixel in the disks about the start and the goal that :func:`~cprpn.kinematics.collision.add_disks`
adds, inside the corridor when there is one) is evaluated when the 2-D search first touches it,
and remembered. The cost therefore follows the Hybrid-A* search, not the map: the cells closed
are those x with dist(goal, x) + octile(x, start) below the largest such value among the cells
the search asks about (an ellipse about the way from the goal to the start, fattened where the
way detours). Measured on the car queries of benchmarks/bench_stages.py (``car_problems``): 8.4 %,
1.2 % and 3.5 % of a 1920² crop closed; 0.5 to 32 % of a 480² one (a map's whole component
when the start cannot reach the goal: the eager field's cost, no more).

The bound kept: exactly the old field's value at every cell a query returns (tested bit for bit
against ``distance_field`` over the projection), so the planner's paths and costs do not change.
Floating point: the 2-D A* would close a cell with a label one rounding step above the field's
when two paths of equal real length round differently and the heuristic breaks the tie the other
way; the octile heuristic is scaled by H_SCALE = 1 - 1e-6, which keeps it strictly consistent by
a margin (1e-6 per unit of step cost) far above the rounding of any g below 1e9 px, so every cell
is closed with the same Bellman fixpoint Dial's buckets compute (both add 1 or sqrt(2) to a
neighbour's final label and take the least).

Tried and not kept:

- Smac's re-prioritisation (aim the 2-D A* at each cell asked about, re-keying the open set):
  on those queries it closed 2 to 34 % fewer cells, but re-keyed up to 600,000 heap entries a
  query to do it, about what the cells not closed cost (no clear gain in time); re-keying only
  as often as the pops since amortize it closed no fewer cells.
- A 2x downsampled grid (Smac's): a coarse cell passable when any of its 2 x 2 fine cells is, with
  distances doubled, is not a lower bound of the fine distance. Measured on two 480² and two
  1920² car queries: it overestimates at 40 to 83 % of the reachable cells, by up to 3.8 px
  (480²) and 6.9 px (1920²), and still at 0.06 to 2.4 % of them after subtracting the 2 sqrt(2)
  px two end cells can account for, so an admissible version needs a smaller factor than 2 (a
  far weaker heuristic) and would change the search's paths either way, to save at most three
  quarters of the 2-D search's share of a query, which laziness already made small: 3, 25 and
  104 ms of the three 1920² car queries (4 to 12 % of their 81, 267 and 858 ms).

Measured (2026-12-25, this 2-core machine, the three 1920² car queries of bench_stages.py, 3 runs
each, medians): hybrid-astar 721 ms before (the eager field: 477 ms heuristic stage) and 267 ms
after (5.5 ms set-up), 546 -> 81, 721 -> 267 and 1173 -> 858 ms query by query; at 480² 43 -> 17
ms. The private switch ``cprpn.planning.hybrid._EAGER_HEURISTIC`` computes the field eagerly
again, for such comparisons.

Why numba: the 2-D search pops, relaxes and tests passability per pixel (a heap operation and up
to 16 kernel-run lookups each), hundreds of thousands of times per query, called from the Hybrid-A*
kernel (:func:`cprpn.search.hybrid_astar.hybrid_core`) once per new successor pixel; in Python
it would cost more than the eager field it replaces.

Memory: two crop-sized arrays, ``dist`` (float64, allocated with np.empty: its pages are only
mapped where the search writes) and ``flags`` (uint8: known, passable, seen, closed; np.zeros,
mapped on first write) — 9 bytes a pixel against the eager 8-byte field, 1-byte projection and
Dial's ~2.5 bytes a pixel of work space — and a binary heap of (key, pixel) entries that starts
at START_HEAP and doubles when a step might not fit (the open set, not the map).

Deadline: the 2-D search polls the same cancel flag as the search kernel (an atomic load every
POLL_MASK + 1 = 256 pops, well under a millisecond of work), and stops with NaN; the Hybrid-A*
kernel then stops too (see hybrid_core), and :meth:`LazyObstacleHeuristic.query` raises
:class:`~cprpn.search.cancel.Interrupted`.
"""
from __future__ import annotations

import math

import numba as nb
import numpy as np

from cprpn.errors import InvalidPointError
from cprpn.kinematics.collision import _kernel_fits
from cprpn.maps.grid import point_cell, point_pixels
from cprpn.search.astar import SQRT2
from cprpn.search.cancel import NO_FLAG, flag_set, raise_if_set
from cprpn.search.lazyheap import heap_pop, heap_push

KNOWN, PASSABLE, SEEN, CLOSED = 1, 2, 4, 8   # flags: passability decided, passable, has a label, final
H_SCALE = 1.0 - 1e-6   # the octile heuristic, scaled: strictly consistent above float rounding
START_HEAP = 1 << 12   # heap entries at first (it doubles when an expansion might not fit)
HEAP_ROOM = 8          # entries one expansion may push (8 neighbours)
POLL_MASK = 255        # the cancel flag is read every POLL_MASK + 1 pops
HEAP_ENTRY_BYTES = 16  # float64 key + int64 pixel
CROP_BYTES_PER_PX = 9  # dist (float64) and flags (uint8)
GROW = -1.0            # _resume's answer when the heap needs room first
# state[]: heap size, pixels closed, target row, target column, exhausted (0/1), pops, height, width
_SIZE, _SETTLED, _TR, _TC, _EXHAUSTED, _POPS, _H, _W = range(8)


@nb.njit(cache=True, inline="always")
def _octile(r, c, tr, tc):
    dr, dc = abs(r - tr), abs(c - tc)
    lo, hi = min(dr, dc), max(dr, dc)
    return ((hi - lo) + SQRT2 * lo) * H_SCALE


@nb.njit(cache=True, inline="always")
def _passable(flags, runlen, offsets, runs, kh, inside, disks, w, i):
    """Whether pixel ``i`` (row * W + col) is in the projection: inside the corridor and free,
    and in a disk about the start or the goal or valid at some heading bin (the test of
    :func:`~cprpn.kinematics.collision.cspace_projection` plus ``add_disks``); decided on first
    use and remembered in the flags. (For a query's own pixel: :func:`_resume` has the same
    test written out in its loop.)"""
    f = flags[i]
    if f & KNOWN:
        return (f & PASSABLE) != 0
    r = i // w
    c = i - r * w
    ok = False
    if inside[r, c] and runlen[r, c] > 0:
        rad2 = disks[4] * disks[4]
        for e in range(2):
            dx, dy = c - disks[2 * e], r - disks[2 * e + 1]
            if dx * dx + dy * dy <= rad2:
                ok = True
        if not ok:
            for b in range(offsets.shape[0] - 1):
                if _kernel_fits(runlen, offsets, runs, kh, r, c, b):
                    ok = True
                    break
    flags[i] = f | KNOWN | (PASSABLE if ok else 0)
    return ok


@nb.njit(cache=True)
def passable(lz, i):
    """:func:`_passable` on the state tuple ``lz``."""
    return _passable(lz[1], lz[3], lz[4], lz[5], lz[6], lz[7], lz[8], lz[7].shape[1], i)


@nb.njit(cache=True, nogil=True)
def _resume(dist, flags, st, runlen, offsets, runs, kh, inside, disks, hk, hv, q, cancel):
    """Resume the 2-D A* until pixel ``q`` is closed: its distance; inf when the open set runs
    out first; GROW when the heap might not hold the next expansion's pushes (nothing popped);
    NaN when ``cancel`` is set (the state stays resumable).

    One loop body for the 8 steps, with the passability test and the relaxation written out in
    it: helper functions taking the arrays (even inlined) cost atomic reference counts per call,
    measured 4x the whole search."""
    h, w = st[_H], st[_W]
    tr, tc = st[_TR], st[_TC]
    size = st[_SIZE]
    pops = st[_POPS]
    settled = st[_SETTLED]
    n_bins = offsets.shape[0] - 1
    rad2 = disks[4] * disks[4]
    out = math.inf
    while size > 0:
        if size + HEAP_ROOM > hk.shape[0]:
            out = GROW
            break
        if (pops & POLL_MASK) == 0 and flag_set(cancel):
            out = math.nan
            break
        pops += 1
        u = hv[0]
        size = heap_pop(hk, hv, size)
        fu = flags[u]
        if fu & CLOSED:
            continue  # a stale entry: u was closed with a lower label
        flags[u] = fu | CLOSED
        settled += 1
        du = dist[u]
        ur = u // w
        uc = u - ur * w
        orth = 0  # bits N, S, W, E: the straight neighbours that are passable
        for k in range(8):  # the steps of distance_field: N, S, W, E, then diagonals (no corner cutting)
            if k == 0:
                dr, dc = -1, 0
            elif k == 1:
                dr, dc = 1, 0
            elif k == 2:
                dr, dc = 0, -1
            elif k == 3:
                dr, dc = 0, 1
            else:
                dr = -1 if k < 6 else 1
                dc = -1 if k % 2 == 0 else 1
                need = (1 if dr < 0 else 2) | (4 if dc < 0 else 8)
                if orth & need != need:
                    continue
            vr, vc = ur + dr, uc + dc
            if vr < 0 or vr >= h or vc < 0 or vc >= w:
                continue
            v = u + dr * w + dc
            fv = flags[v]
            if (fv & KNOWN) == 0:  # passability, decided on first touch (see passable)
                ok = False
                if inside[vr, vc] and runlen[vr, vc] > 0:
                    for e in range(2):
                        ex, ey = vc - disks[2 * e], vr - disks[2 * e + 1]
                        if ex * ex + ey * ey <= rad2:
                            ok = True
                    b = 0
                    while not ok and b < n_bins:  # _kernel_fits for bin b, written out (see the docstring)
                        ok = True
                        for j in range(offsets[b], offsets[b + 1]):
                            rr, cc = vr + runs[j, 0] - kh, vc + runs[j, 1] - kh
                            if rr < 0 or rr >= h or cc < 0 or cc >= w or runlen[rr, cc] < runs[j, 2]:
                                ok = False
                                break
                        b += 1
                fv |= KNOWN | (PASSABLE if ok else 0)
                flags[v] = fv
            if (fv & PASSABLE) == 0:
                continue
            if k < 4:
                orth |= 1 << k
            if fv & CLOSED:
                continue
            d = du + (1.0 if k < 4 else SQRT2)
            if (fv & SEEN) == 0 or d < dist[v]:
                dist[v] = d
                flags[v] = fv | SEEN
                size = heap_push(hk, hv, size, d + _octile(vr, vc, tr, tc), v)
        if u == q:
            out = du
            break
    st[_SIZE] = size
    st[_POPS] = pops
    st[_SETTLED] = settled
    if size == 0:
        st[_EXHAUSTED] = 1
    return out


@nb.njit(cache=True)
def _grown_heap(hk, hv, size):
    nk, nv = np.empty(2 * hk.shape[0]), np.empty(2 * hk.shape[0], np.int64)
    nk[:size] = hk[:size]
    nv[:size] = hv[:size]
    return nk, nv


@nb.njit(cache=True, nogil=True)
def lazy_h(lz, hk, hv, q, cancel):
    """(distance from the goal to pixel ``q`` through the projection, inf when none; the heap's
    arrays, new when it grew): the slow path of a query, for a pixel not yet closed (the caller
    reads a closed pixel's ``dist`` itself). NaN when ``cancel`` stopped the 2-D search."""
    dist, flags, st, runlen, offsets, runs, kh, inside, disks = lz
    if flags[q] & CLOSED:
        return dist[q], hk, hv
    if st[_EXHAUSTED] != 0 or not _passable(flags, runlen, offsets, runs, kh, inside, disks, st[_W], q):
        return math.inf, hk, hv
    while True:
        v = _resume(dist, flags, st, runlen, offsets, runs, kh, inside, disks, hk, hv, q, cancel)
        if v == GROW:
            hk, hv = _grown_heap(hk, hv, st[_SIZE])
            continue
        return v, hk, hv


@nb.njit(cache=True)
def _seed(lz, hk, hv, g):
    dist, flags, st = lz[0], lz[1], lz[2]
    w = st[_W]
    dist[g] = 0.0
    flags[g] |= SEEN
    hk[0] = _octile(g // w, g % w, st[_TR], st[_TC])
    hv[0] = g
    st[_SIZE] = 1


def _as(a: np.ndarray, dtype) -> np.ndarray:
    """``a`` itself when it is a C-contiguous array of ``dtype`` (np.ascontiguousarray copies
    numba's int32 results), else a converted copy: the crop-sized arrays are shared, not copied."""
    a = np.asarray(a)
    return a if a.dtype == dtype and a.flags.c_contiguous else np.ascontiguousarray(a, dtype)


class LazyObstacleHeuristic:
    """The resumable 2-D obstacle heuristic of one search crop (see the module's docstring).

    ``runlen``: the crop's free run lengths (:func:`~cprpn.kinematics.collision.free_run_lengths`);
    ``offsets, runs, kh``: the projection's heading-bin kernels
    (:func:`~cprpn.kinematics.collision.kernel_run_table`); ``inside``: bool (H, W), where the
    search may go; ``start``, ``goal``: (x, y) in the crop's pixels; ``disk_px``: the radius of the
    disks about them that count as passable (where the search checks exactly); ``cancel``: the
    deadline's flag. InvalidPointError("source", ...) when the goal's pixels are not passable, as
    :func:`~cprpn.search.astar.distance_field` raises it.
    """

    def __init__(self, runlen: np.ndarray, offsets: np.ndarray, runs: np.ndarray, kh: int, inside: np.ndarray,
                 start, goal, disk_px: float, cancel: np.ndarray = NO_FLAG) -> None:
        h, w = inside.shape
        self.dist = np.empty(h * w)            # only read where flags say SEEN
        self.flags = np.zeros(h * w, np.uint8)
        tr, tc = point_cell(start)
        self.state = np.array([0, 0, tr, tc, 0, 0, h, w], np.int64)
        disks = np.array([start[0], start[1], goal[0], goal[1], disk_px], np.float64)
        self.lz = (self.dist, self.flags, self.state, _as(runlen, np.int32), offsets, runs, int(kh),
                   _as(inside, np.bool_), disks)
        self.hk, self.hv = np.empty(START_HEAP), np.empty(START_HEAP, np.int64)
        self.cancel = cancel
        rows, cols = point_pixels(goal)
        for r in rows:
            for c in cols:
                if not (0 <= r < h and 0 <= c < w):
                    raise InvalidPointError("source", goal, f"outside the {w}x{h} map")
                if not passable(self.lz, r * w + c):
                    raise InvalidPointError("source", goal, "inside or touching an obstacle")
        gr, gc = point_cell(goal)
        _seed(self.lz, self.hk, self.hv, gr * w + gc)

    @property
    def shape(self) -> tuple[int, int]:
        return int(self.state[_H]), int(self.state[_W])

    @property
    def settled(self) -> int:
        """Pixels closed so far (their distances are final)."""
        return int(self.state[_SETTLED])

    def query(self, r: int, c: int) -> float:
        """The distance from the goal to pixel (r, c) (inf: blocked or unreachable), resuming
        the 2-D search as far as it needs; Interrupted when the cancel flag stopped it."""
        q = int(r) * self.shape[1] + int(c)
        if self.flags[q] & CLOSED:
            return float(self.dist[q])
        v, self.hk, self.hv = lazy_h(self.lz, self.hk, self.hv, q, self.cancel)
        if v != v:
            raise_if_set(self.cancel, "the obstacle heuristic")
        return float(v)

    def settle_all(self, field: np.ndarray) -> LazyObstacleHeuristic:
        """Every pixel closed with ``field``'s value (the eager heuristic: the crop's whole
        distance field computed up front, kept for comparison and measurement)."""
        self.dist = np.ascontiguousarray(np.asarray(field, np.float64).reshape(-1))
        if self.dist.shape != self.flags.shape:
            raise ValueError(f"a field of {self.dist.size} pixels for a {self.shape} crop")
        self.flags[:] = KNOWN | CLOSED | SEEN
        self.lz = (self.dist, *self.lz[1:])
        self.state[_SIZE] = 0
        self.state[_EXHAUSTED] = 1
        self.state[_SETTLED] = self.flags.size
        return self

    def nbytes(self) -> int:
        """Bytes of its arrays (the crop-sized two as address space, and the heap)."""
        return int(self.dist.nbytes + self.flags.nbytes + self.hk.nbytes + self.hv.nbytes)
