"""A binary min-heap of (key, value) pairs in two caller-owned arrays, for numba kernels.

"Lazy": there is no decrease-key; a better key is pushed again and stale entries are skipped
when popped (the caller compares the key with its own best). Used by the skeleton route's
Dijkstra and by Hybrid-A*; the exact grid searches use the indexed heap in search.astar.
"""
from __future__ import annotations

import numba as nb


@nb.njit(cache=True, inline="always")
def heap_push(hk, hv, size, key, val):
    """Insert (key, val); returns the new size (the arrays must have room)."""
    j = size
    while j > 0:
        p = (j - 1) >> 1
        if hk[p] <= key:
            break
        hk[j] = hk[p]
        hv[j] = hv[p]
        j = p
    hk[j] = key
    hv[j] = val
    return size + 1


@nb.njit(cache=True, inline="always")
def heap_pop(hk, hv, size):
    """Remove the root (read hk[0], hv[0] first); returns the new size."""
    size -= 1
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
        hk[i] = hk[c]
        hv[i] = hv[c]
        i = c
    if size > 0:
        hk[i] = lk
        hv[i] = lv
    return size
