"""The skeleton roadmap of a region: one-pixel medial lines and shortest routes along them.

Why a skeleton: inside a corridor, the medial line keeps the most clearance from the corridor's
border and has few pixels, so a shortest route over it is cheap and runs down the middle of the
region instead of hugging its walls. :func:`skeleton_of` thins a mask (Guo-Hall by default);
:func:`graph_route` joins a start and a goal to the skeleton and runs Dijkstra over its
8-neighbour graph (Euclidean step costs). Used by :class:`cprpn.planning.region.RegionPlanner`.

Cost follows the region, not its bounding box: thinning visits only the region's pixels (given
as a cell list) and the skeleton graph is indexed by its sorted node list, so a long diagonal
corridor costs its length, not the square its bounding box spans.
"""
from __future__ import annotations

import numba as nb
import numpy as np

from cprpn.errors import ConfigError
from cprpn.planning.exact import pin_endpoints
from cprpn.search.astar import astar
from cprpn.search.cancel import NO_FLAG, flag_set, raise_if_set
from cprpn.search.lazyheap import heap_pop, heap_push
from cprpn.search.geometry import los

SQRT2 = float(np.sqrt(2.0))
HOOK_CANDIDATES = 12  # nearest skeleton pixels tried for a straight start/goal hook-up
SKELETONS = ("thin", "skeletonize", "medial_axis")


def skeleton_of(mask: np.ndarray, method: str = "thin") -> np.ndarray:
    """Topology-preserving one-pixel-wide skeleton of a bool mask: "thin" (Guo-Hall, the same
    result as skimage.morphology.thin), "skeletonize" (skimage, Zhang-Suen) or "medial_axis"."""
    m = np.ascontiguousarray(mask, dtype=bool)
    if method == "thin":
        out = np.zeros(m.size, dtype=bool)
        out[skeleton_nodes(m, "thin")] = True
        return out.reshape(m.shape)
    if method == "skeletonize":
        from skimage.morphology import skeletonize  # here: only the two skimage methods need it

        return skeletonize(m)
    if method == "medial_axis":
        from skimage.morphology import medial_axis

        return medial_axis(m, rng=0)  # its ties are broken at random: fix them (same input, same path)
    raise ConfigError(f"skeleton must be one of {', '.join(SKELETONS)}, got {method!r}")


def skeleton_nodes(mask: np.ndarray, method: str = "thin", cells: np.ndarray | None = None,
                   cancel: np.ndarray = NO_FLAG) -> np.ndarray:
    """Sorted flat indices of the skeleton pixels of a bool (H, W) mask.

    ``cells`` (the flat indices of the mask's pixels, any order) lets "thin" work on those pixels
    alone instead of scanning the mask; the other methods always work on the whole mask.
    ``cancel``: a flag "thin" polls between passes (:mod:`cprpn.search.cancel`; Interrupted).
    """
    m = np.ascontiguousarray(mask, dtype=bool)
    if method != "thin":
        return np.flatnonzero(skeleton_of(m, method))
    h, w = m.shape
    if cells is None:
        cells = np.flatnonzero(m)
    cells = np.asarray(cells, dtype=np.int64)
    img = np.zeros((h + 2) * (w + 2), dtype=np.uint8)  # zero-padded: neighbour reads never leave it
    padded = cells + (cells // w) * 2 + (w + 3)      # (r, c) -> (r + 1, c + 1) in the padded image
    img[padded] = 1
    _thin_core(img, w + 2, padded, _LUT_A, _LUT_B, cancel)
    raise_if_set(cancel, "the region's skeleton")
    kept = np.sort(padded[img[padded] != 0])
    return kept - (kept // (w + 2) - 1) * 2 - (w + 3)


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
_LISTED = 2  # bit set on a foreground pixel of the thinning image while it is on the border list


@nb.njit(cache=True, nogil=True)
def _thin_core(flat: np.ndarray, stride: int, cells: np.ndarray, lut_a: np.ndarray,
               lut_b: np.ndarray, cancel: np.ndarray) -> None:
    """Guo-Hall thinning in place on a zero-padded flat uint8 image whose foreground pixels are
    ``cells``. Only pixels with a background 4-neighbour can ever be deleted (condition G1), so
    each sub-iteration visits just the current border list, which is updated from the deleted
    pixels' 4-neighbours; a pixel's list membership is a bit of its own value, so no image-sized
    array is needed. Deletions are decided on the unchanged image (parallel semantics), so the
    result does not depend on the order of the list."""
    off = np.array([1, 1 - stride, -stride, -stride - 1, -1, stride - 1, stride, stride + 1])
    lst = np.empty(cells.size, dtype=np.int64)
    dels = np.empty(cells.size, dtype=np.int64)
    n = 0
    for k in range(cells.size):
        p = cells[k]
        if flat[p + 1] == 0 or flat[p - 1] == 0 or flat[p + stride] == 0 or flat[p - stride] == 0:
            lst[n] = p
            flat[p] |= _LISTED
            n += 1
    changed = True
    while changed and not flag_set(cancel):  # a pass is at most one sweep of the border list
        changed = False
        for sub in range(2):
            lut = lut_a if sub == 0 else lut_b
            nd = 0
            for k in range(n):
                if (k & 65535) == 0 and flag_set(cancel):
                    return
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
            for k in range(nd):
                for b in range(0, 8, 2):
                    q = dels[k] + off[b]
                    if flat[q] and not flat[q] & _LISTED:
                        flat[q] |= _LISTED
                        lst[m] = q
                        m += 1
            n = m


def skeleton_route(nodes: np.ndarray, w: int, h: int, a: int, b: int,
                   cancel: np.ndarray = NO_FLAG) -> np.ndarray:
    """Indices into ``nodes`` of a shortest path over skeleton pixels from node a to node b
    (see :func:`_skeleton_route`); ``cancel``: a flag it polls (empty result when set)."""
    return _skeleton_route(nodes, int(w), int(h), int(a), int(b), cancel)


@nb.njit(cache=True, nogil=True)
def _skeleton_route(nodes: np.ndarray, w: int, h: int, a: int, b: int, cancel: np.ndarray) -> np.ndarray:
    """Indices into ``nodes`` of a shortest path over skeleton pixels (8-neighbour steps costing
    1 or sqrt 2) from node a to node b; empty when b is unreachable (or when ``cancel`` was set).

    ``nodes`` are the sorted flat indices of the skeleton pixels of an (h, w) crop; neighbours
    are found by binary search in it, so the cost follows the skeleton, not the crop. Dijkstra
    with a lazy binary heap."""
    m = nodes.size
    dist = np.full(m, np.inf)
    parent = np.full(m, -1, dtype=np.int64)
    cap = 8 * m + 8
    hk = np.empty(cap)
    hv = np.empty(cap, dtype=np.int64)
    dist[a] = 0.0
    hk[0], hv[0], size = 0.0, a, 1
    pops = 0
    while size > 0:
        pops += 1
        if (pops & 4095) == 0 and flag_set(cancel):
            return np.zeros(0, dtype=np.int64)
        k, u = hk[0], hv[0]
        size = heap_pop(hk, hv, size)
        if k > dist[u]:
            continue
        if u == b:
            break
        ur, uc = nodes[u] // w, nodes[u] % w
        for dr in range(-1, 2):
            for dc in range(-1, 2):
                vr, vc = ur + dr, uc + dc
                if (dr == 0 and dc == 0) or vr < 0 or vr >= h or vc < 0 or vc >= w:
                    continue
                fv = vr * w + vc
                v = np.searchsorted(nodes, fv)
                if v >= m or nodes[v] != fv:
                    continue
                nd = k + (SQRT2 if dr != 0 and dc != 0 else 1.0)
                if nd < dist[v]:
                    dist[v] = nd
                    parent[v] = u
                    size = heap_push(hk, hv, size, nd, v)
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


def _hook(comp: np.ndarray, xy: np.ndarray, p: np.ndarray) -> tuple[int, np.ndarray]:
    """Skeleton node (index into xy) to join point p to, and the chain p -> node inside comp."""
    d2 = ((xy - p) ** 2).sum(axis=1)
    k = min(HOOK_CANDIDATES, len(xy))
    cand = np.argpartition(d2, k - 1)[:k] if k < len(xy) else np.arange(len(xy))
    cand = cand[np.lexsort((cand, d2[cand]))]  # nearest first, ties by index: deterministic
    for i in cand:
        if los(comp, p[0], p[1], xy[i, 0], xy[i, 1]):
            return int(i), np.array([p, xy[i]])
    i = int(cand[0])
    res = astar(comp, p, xy[i])
    return i, pin_endpoints(comp, res.path, p, xy[i])


def graph_route(comp: np.ndarray, nodes: np.ndarray, xy: np.ndarray, s: np.ndarray,
                g: np.ndarray, cancel: np.ndarray = NO_FLAG) -> np.ndarray | None:
    """start -> hook -> skeleton shortest path -> hook -> goal, as (x, y) points of the crop
    ``comp`` (the region component the skeleton belongs to; ``nodes`` are the skeleton's sorted
    flat indices in it, ``xy`` the same pixels as (x, y) points); None when the skeleton does
    not join the two hooks."""
    h, w = comp.shape
    a, head = _hook(comp, xy, s)
    b, tail = _hook(comp, xy, g)
    if a == b:
        return np.concatenate([head, tail[::-1][1:]])
    route = skeleton_route(nodes, w, h, a, b, cancel)
    raise_if_set(cancel, "the skeleton route")
    if len(route) == 0:
        return None
    return np.concatenate([head, xy[route[1:-1]], tail[::-1]])
