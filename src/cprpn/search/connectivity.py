"""Connectivity of free space: the one breadth-first search, reachability and component labels.

Why 4-connectivity everywhere: two free pixels are joined by an 8-connected no-corner-cutting
path (and so by supercover segments, DESIGN §2) exactly when they are joined by a 4-connected
one, because a diagonal move is allowed only when both orthogonal pixels beside it are free. So
the cheapest search, 4-neighbour BFS, answers the planners' question exactly.
"""
from __future__ import annotations

import threading

import numba as nb
import numpy as np

from cprpn.maps.grid import check_point, point_cell
from cprpn.search.cancel import NO_FLAG, POLL_MASK, flag_set, raise_if_set
from cprpn.search.geometry import as_free_mask


class _BFSBuffers(threading.local):
    """This thread's BFS queue and unvisited set, reused from search to search.

    Why: allocating (and, worse, freeing the touched pages of) a map-sized queue cost 10-30 ms per
    flood of a 3840² map — after a deadline as much as before it. The unvisited set is a copy of
    the mask (one memcpy, ~2 ms at 3840²) that the search clears as it goes: bytes read faster
    than visit stamps would (reachability on a 3840² forest: 115 ms vs 230 ms).
    """

    def __init__(self) -> None:
        self.capacity = 0

    def take(self, mask_flat: np.ndarray):
        n = mask_flat.size
        if n > self.capacity:
            self.queue = np.empty(n, np.int64)
            self.open = np.empty(n, np.bool_)
            self.capacity = n
        work = self.open[:n]
        np.copyto(work, mask_flat)
        return self.queue, work


_BUFFERS = _BFSBuffers()


@nb.njit(cache=True, nogil=True)
def _bfs(open_: np.ndarray, h: int, w: int, src: int, target: int, stop_at_target: bool,
         queue: np.ndarray, cancel: np.ndarray, want_cells: bool = True):
    """4-neighbour BFS over the True cells of the flat bool array ``open_`` (an (h, w) grid),
    from ``src``, clearing each cell of ``open_`` as it is queued (the unvisited set).
    Returns (queued cells, whether ``target`` was queued); with ``stop_at_target`` it returns as
    soon as the target is queued; it returns early (the caller looks at the flag) when
    ``cancel[0]`` is set. ``want_cells`` False returns no cells (a reachability question)."""
    if not open_[src]:
        return np.zeros(0, np.int64), False
    queue[0] = src
    open_[src] = False
    head, tail = 0, 1
    reached = src == target
    while head < tail and not (reached and stop_at_target):
        if (head & POLL_MASK) == 0 and flag_set(cancel):
            return queue[:0].copy(), False  # the caller raises; the cells are not wanted
        u = queue[head]
        head += 1
        ur = u // w
        uc = u - ur * w
        for k in range(4):
            if k == 0:
                if ur == 0:
                    continue
                v = u - w
            elif k == 1:
                if ur == h - 1:
                    continue
                v = u + w
            elif k == 2:
                if uc == 0:
                    continue
                v = u - 1
            else:
                if uc == w - 1:
                    continue
                v = u + 1
            if open_[v]:
                open_[v] = False
                queue[tail] = v
                tail += 1
                if v == target:
                    reached = True
    if not want_cells:
        return queue[:0].copy(), reached
    out = np.empty(tail, np.int64)  # a whole-map component: ~80 MB, written and polled in slices
    for i in range(0, tail, 1 << 16):
        if flag_set(cancel):
            return queue[:0].copy(), False
        out[i:min(i + (1 << 16), tail)] = queue[i:min(i + (1 << 16), tail)]
    return out, reached


def flood(mask: np.ndarray, src: int, target: int = -1, *, stop_at_target: bool = False,
          cancel: np.ndarray = NO_FLAG, want_cells: bool = True) -> tuple[np.ndarray, bool]:
    """The 4-connected component of a bool (H, W) ``mask`` holding the flat index ``src``.

    Returns (flat indices of the component in BFS order, empty when ``src`` is not in the mask;
    whether it holds the flat index ``target``, -1: none). With ``stop_at_target`` the search ends
    once the target is found (the cells are then only part of the component). The mask is only
    read; the search's buffers are this thread's (:class:`_BFSBuffers`). ``cancel``: a flag (:mod:`cprpn.search.cancel`); when it is
    set mid-search Interrupted is raised at once.
    """
    h, w = mask.shape
    queue, work = _BUFFERS.take(np.asarray(mask, dtype=bool).reshape(-1))
    cells, reached = _bfs(work, h, w, int(src), int(target), bool(stop_at_target), queue, cancel,
                          bool(want_cells))
    raise_if_set(cancel, "a connectivity search")
    return cells, bool(reached)


_MASK, _OPEN, _HOLE, _QUEUED = 1, 2, 3, 4  # cell states of _holes (0: unvisited background)


@nb.njit(cache=True)
def _holes(h: int, w: int, cells: np.ndarray, max_px: int):
    """Small holes of the cell set ``cells`` (flat indices of an (h, w) grid): see small_holes."""
    state = np.zeros(h * w, np.uint8)
    for k in range(cells.size):
        state[cells[k]] = _MASK
    queue = np.empty(max_px, np.int64)
    out = np.empty(h * w, np.int64)  # lazily mapped: only the written part costs (a growing
    # array would be reassigned in the loop, which measured 7x slower in numba)
    n_out = 0
    for k in range(cells.size):
        cr = cells[k] // w
        cc = cells[k] - cr * w
        for dr in range(-1, 2):
            for dc in range(-1, 2):
                qr, qc = cr + dr, cc + dc
                if qr < 0 or qr >= h or qc < 0 or qc >= w or state[qr * w + qc] != 0:
                    continue
                # bounded BFS of the 8-connected background piece holding q: a hole unless it
                # touches the grid's edge, exceeds max_px or meets a piece already known open
                ok = 0 < qr < h - 1 and 0 < qc < w - 1
                queue[0] = qr * w + qc
                state[queue[0]] = _QUEUED
                head, tail = 0, 1
                while ok and head < tail:
                    u = queue[head]
                    head += 1
                    ur = u // w
                    uc = u - ur * w
                    for vr in range(ur - 1, ur + 2):
                        for vc in range(uc - 1, uc + 2):
                            v = vr * w + vc  # in the grid: u is not on its edge
                            if state[v] == _OPEN:
                                ok = False
                            elif state[v] == 0:
                                if tail == max_px or vr == 0 or vr == h - 1 or vc == 0 or vc == w - 1:
                                    ok = False
                                else:
                                    state[v] = _QUEUED
                                    queue[tail] = v
                                    tail += 1
                            if not ok:
                                break
                        if not ok:
                            break
                mark = _HOLE if ok else _OPEN
                for i in range(tail):
                    state[queue[i]] = mark
                if not ok:
                    continue
                out[n_out:n_out + tail] = queue[:tail]
                n_out += tail
    return out[:n_out].copy()


def small_holes(shape: tuple[int, int], cells: np.ndarray, max_px: int) -> np.ndarray:
    """Holes of a set of cells: the 8-connected background pieces of the grid that do not touch
    its edge and have at most ``max_px`` pixels (8-connected background is the counterpart of
    4-connected foreground: a hole is what a 4-connected component cannot leak into).

    ``cells`` are the set's flat indices; every background piece touches the set, so the search
    starts next to it and each piece is explored only up to ``max_px`` pixels: the cost follows
    the set's border, not the grid. Returns the flat indices of the hole pixels.
    """
    h, w = shape
    if max_px < 1 or len(cells) == 0:
        return np.zeros(0, np.int64)
    return _holes(int(h), int(w), np.asarray(cells, dtype=np.int64), int(max_px))


def reachable(free: np.ndarray, start, goal, cancel: np.ndarray = NO_FLAG) -> bool:
    """True iff a grid (and hence any collision-free) path joins the start and goal pixels.

    Start and goal are (x, y) points, validated like astar()'s (InvalidPointError naming which).
    ``cancel``: see :func:`flood`.
    """
    f = as_free_mask(free)
    w = f.shape[1]
    (sr, sc) = point_cell(check_point(f, start, "start"))
    (gr, gc) = point_cell(check_point(f, goal, "goal"))
    return flood(f, sr * w + sc, gr * w + gc, stop_at_target=True, cancel=cancel, want_cells=False)[1]


def free_components(free: np.ndarray) -> tuple[np.ndarray, int]:
    """Label the connected components of free space: ((H, W) int32 labels, count), 0 = blocked.

    4-connectivity, which for the no-corner-cutting 8-connected graph (and for supercover
    segments) gives exactly the same components.
    """
    from scipy import ndimage  # here: scipy.ndimage costs ~0.2 s of start-up that searches never need

    f = as_free_mask(free)
    labels, n = ndimage.label(f)
    return labels.astype(np.int32, copy=False), int(n)
