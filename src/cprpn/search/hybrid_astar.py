"""Hybrid-A* search in (x, y, θ): the kernel behind the ``hybrid-astar`` planner.

Dolgov et al.'s scheme on the project's grid: a node is a (pixel, heading bin) cell that keeps
one continuous pose (x, y, θ) — the best found for it; successors are short arcs of the minimum
turning radius (left, straight, right; forward, and reverse for a car), checked against the
conservative per-heading-bin pose-validity maps of :mod:`cprpn.kinematics.collision` at every
half pixel of travel; costs are arc length with reverse and direction-change penalties; the
heuristic is the largest of the Euclidean distance, the obstacle-free curve length and a 2-D
obstacle distance (all admissible), the last computed lazily for the pixels the search reaches
(:mod:`cprpn.search.lazy_heuristic`). The exact goal pose is reached by analytic expansion (a
Reeds–Shepp / Dubins curve), which the planner tries between chunks of expansions
(:class:`HybridSearch`), so the kernel is resumable like :func:`cprpn.search.astar.astar`: all
state lives in the caller's arrays.
"""
from __future__ import annotations

import math

import numba as nb
import numpy as np

from cprpn.kinematics.collision import grown_footprint_hits, lazy_valid, memo_get
from cprpn.kinematics.space import SAMPLE_STEP_PX, TWO_PI, heading_bin, wrap_angle_atan2
from cprpn.search.lazyheap import heap_pop, heap_push
from cprpn.search.lazy_heuristic import CLOSED, lazy_h

# collision samples along a primitive at most SAMPLE_STEP_PX apart; headings binned by
# heading_bin and wrapped to (-pi, pi] by wrap_angle_atan2 (cprpn.kinematics.space)
_NEW, _RUNNING, _DONE, _FULL = 0, 1, 2, 3   # state[1]: phase of a resumable search
ROOM = 8  # free node slots and heap entries an expansion needs (6 successors at most)
_EMPTY = 0  # a node table key: node + 1, 0 for an empty entry


@nb.njit(cache=True, inline="always")
def _arc_step(x, y, th, d, steer, ds, R):
    """One step of ``ds`` px along a primitive: straight (steer 0) or an arc of radius R turning
    left (+1, counter-clockwise) or right (−1), forward (d = 1) or reverse (d = −1); moves along
    the exact chord, heading θ moving (cos θ, −sin θ) in pixels."""
    if steer == 0:
        return x + d * ds * math.cos(th), y - d * ds * math.sin(th), th
    dth = d * steer * ds / R
    mid = th + 0.5 * dth
    chord = 2.0 * R * math.sin(0.5 * abs(dth))
    return x + d * chord * math.cos(mid), y - d * chord * math.sin(mid), th + dth


# The collision context ``col`` every check below reads, one tuple so the kernels stay readable:
# (index, pool, used, runlen, offsets, runs, kh, allowed, free, shape, ends)
#   index, pool, used (the tiled memo of new_memo), runlen, offsets, runs, kh: the lazy
#       per-(cell, bin) validity of cprpn.kinematics.collision (lazy_valid), the same answers as
#       pose_valid_maps;
#   allowed: bool (H, W), where the reference point may go (the grown corridor, or all True);
#   free, shape: the map and the footprint (footprint_shape_px) for the exact check;
#   ends: [start x, y, goal x, y, near_px, R_px]: within near_px of the start or the goal a step
#       the conservative maps reject is checked exactly (a tight start or goal stays reachable).
EXACT_PIECE = 0.2  # px: a step checked exactly is cut into pieces of at most this much travel


@nb.njit(cache=True, inline="always")
def _cell_ok(index, pool, used, runlen, offsets, runs, kh, allowed, r, c, b):
    """Whether the reference point may sit in pixel (r, c) with heading bin b: inside
    ``allowed`` and valid for the footprint (the memo, else :func:`lazy_valid`). The hot checks
    take the context's arrays one by one: reading them out of the ``col`` tuple in a loop costs
    an atomic reference count per read, more than the lookup itself."""
    if r < 0 or r >= allowed.shape[0] or c < 0 or c >= allowed.shape[1] or not allowed[r, c]:
        return False
    m = memo_get(index, pool, r, c, b)
    if m != 0:
        return m == 1
    return lazy_valid(index, pool, used, runlen, offsets, runs, kh, r, c, b)


@nb.njit(cache=True, inline="always")
def _cells_ok(index, pool, used, runlen, offsets, runs, kh, allowed, x0, y0, t0, x1, y1, t1):
    """The conservative certificate of a sub-step of at most half a pixel from (x0, y0, t0) to
    (x1, y1, t1): every pixel of the 2 x 2 block spanned by its ends is valid for both ends'
    heading bins (the reference point's segment touches no other pixel, and the heading stays
    between the two)."""
    n_bins = offsets.shape[0] - 1
    ca, cb = int(math.floor(x0 + 0.5)), int(math.floor(x1 + 0.5))
    ra, rb = int(math.floor(y0 + 0.5)), int(math.floor(y1 + 0.5))
    ba, bb = heading_bin(t0, n_bins), heading_bin(t1, n_bins)
    for r in (ra, rb):
        for c in (ca, cb):
            if not _cell_ok(index, pool, used, runlen, offsets, runs, kh, allowed, r, c, ba):
                return False
            if bb != ba and not _cell_ok(index, pool, used, runlen, offsets, runs, kh, allowed, r, c, bb):
                return False
    return True


@nb.njit(cache=True, inline="always")
def _near_ends(ends, x, y):
    return (x - ends[0]) ** 2 + (y - ends[1]) ** 2 <= ends[4] ** 2 or \
        (x - ends[2]) ** 2 + (y - ends[3]) ** 2 <= ends[4] ** 2


@nb.njit(cache=True)
def _exact_step_ok(col, x0, y0, t0, x1, y1, t1):
    """Exact check of the motion from (x0, y0, t0) to (x1, y1, t1) (at most half a pixel, one
    direction, curvature <= 1/R): pieces of at most EXACT_PIECE of footprint travel, each
    certified by the footprint at its middle grown by half its travel (a point of the body moves
    at most |reference travel| + rho x |turn|; the turn is bounded by the arc over R, which also
    covers a junction of two arcs inside the step)."""
    allowed, free, shape, ends = col[7], col[8], col[9], col[10]
    for x, y in ((x0, y0), (x1, y1)):
        r, c = int(math.floor(y + 0.5)), int(math.floor(x + 0.5))
        if r < 0 or r >= allowed.shape[0] or c < 0 or c >= allowed.shape[1] or not allowed[r, c]:
            return False
    travel = 1.01 * math.hypot(x1 - x0, y1 - y0) + 1e-6   # arc >= chord, by < 1 % at <= R / 2
    turn = max(abs(t1 - t0), travel / ends[5])
    reach = travel + shape[4] * turn
    n = max(1, int(math.ceil(reach / EXACT_PIECE)))
    for k in range(n):
        f = (k + 0.5) / n
        if grown_footprint_hits(free, shape, x0 + f * (x1 - x0), y0 + f * (y1 - y0), t0 + f * (t1 - t0),
                                0.5 * reach / n + 0.01):
            return False
    return True


@nb.njit(cache=True)
def _pose_ok(col, x, y, th):
    offsets = col[4]
    if _cell_ok(col[0], col[1], col[2], col[3], offsets, col[5], col[6], col[7], int(math.floor(y + 0.5)),
                int(math.floor(x + 0.5)), heading_bin(th, offsets.shape[0] - 1)):
        return True
    return _near_ends(col[10], x, y) and _exact_step_ok(col, x, y, th, x, y, th)


@nb.njit(cache=True)
def _step_ok(col, x0, y0, t0, x1, y1, t1):
    """A sub-step certified by :func:`_cells_ok`, or next to the start or the goal by the exact
    check."""
    if _cells_ok(col[0], col[1], col[2], col[3], col[4], col[5], col[6], col[7], x0, y0, t0, x1, y1, t1):
        return True
    return _step_near_ends(col, x0, y0, t0, x1, y1, t1)


@nb.njit(cache=True)
def _step_near_ends(col, x0, y0, t0, x1, y1, t1):
    """A step the conservative maps reject: checked exactly when it is next to the start or the
    goal, rejected elsewhere (out of line: the rare path)."""
    ends = col[10]
    if not (_near_ends(ends, x0, y0) or _near_ends(ends, x1, y1)):
        return False
    return _exact_step_ok(col, x0, y0, t0, x1, y1, t1)


@nb.njit(cache=True)
def each_pose_ok(col, poses):
    """Whether every pose (x, y, θ) row of ``poses`` is valid on its own (no step between):
    the cheap first pass over a curve sampled coarsely."""
    for i in range(poses.shape[0]):
        if not _pose_ok(col, poses[i, 0], poses[i, 1], poses[i, 2]):
            return False
    return True


@nb.njit(cache=True)
def poses_ok(col, poses):
    """Whether every step between consecutive pose (x, y, θ) rows of ``poses`` (at most half a
    pixel apart) is certified by :func:`_step_ok` (a single pose: by :func:`_pose_ok`)."""
    if poses.shape[0] == 1:
        return _pose_ok(col, poses[0, 0], poses[0, 1], poses[0, 2])
    for i in range(1, poses.shape[0]):
        if not _step_ok(col, poses[i - 1, 0], poses[i - 1, 1], poses[i - 1, 2],
                        poses[i, 0], poses[i, 1], poses[i, 2]):
            return False
    return True


@nb.njit(cache=True, inline="always")
def _curve_h(table, x, y, th, gx, gy, gth):
    """Obstacle-free Reeds–Shepp / Dubins length to the goal from the table of
    :func:`cprpn.kinematics.curves.curve_length_table` (goal in the node's frame: u ahead, v
    left, y up), the least of the 8 table entries around it; 0 off the table (the Euclidean
    part of the heuristic covers far goals)."""
    e = (table.shape[0] - 1) // 2
    if e == 0:
        return 0.0
    n_bins = table.shape[2]
    dx, dy = gx - x, y - gy
    c, s = math.cos(th), math.sin(th)
    u, v = c * dx + s * dy, -s * dx + c * dy
    if abs(u) >= e or abs(v) >= e:
        return 0.0
    phi = (gth - th) / (TWO_PI / n_bins)
    u0, v0, p0 = int(math.floor(u)) + e, int(math.floor(v)) + e, int(math.floor(phi))
    best = math.inf
    for du in range(2):
        for dv in range(2):
            for dp in range(2):
                best = min(best, table[u0 + du, v0 + dv, (p0 + dp) % n_bins])
    return best


@nb.njit(cache=True, inline="always")
def _home(node, mask):
    """First entry of ``node`` in a node table of mask + 1 entries: runs of 64 consecutive
    nodes (a pixel's heading bins) stay together, as in a map-sized index (they share cache
    lines), and the runs are spread by Fibonacci hashing (the high bits of run x 2^64/φ)."""
    h = np.uint64(node >> 6) * np.uint64(0x9E3779B97F4A7C15)
    return ((np.int64(h >> np.uint64(32)) << 6) | (node & 63)) & mask


@nb.njit(cache=True, inline="always")
def _find(keys, node):
    """Index of ``node``'s entry in the open-addressing table ``keys`` (node + 1; 0 empty):
    where it is, or the empty entry where it would go."""
    mask = keys.shape[0] - 1
    i = _home(node, mask)
    while keys[i] != _EMPTY and keys[i] != node + 1:
        i = (i + 1) & mask
    return i


@nb.njit(cache=True)
def rehash(keys, vals, new_keys, new_vals):
    """Move every entry of the node table (keys, vals) into the larger empty (new_keys, new_vals)."""
    for i in range(keys.shape[0]):
        if keys[i] != _EMPTY:
            j = _find(new_keys, keys[i] - 1)
            new_keys[j] = keys[i]
            new_vals[j] = vals[i]


@nb.njit(cache=True, nogil=True)
def hybrid_core(col, lz, lhk, lhv, table, goal, params, keys, vals, nx, ny, nth, ng, nparent, ndir, nclosed,
                hk, hv, state, budget, cancel):
    """Run at most ``budget`` expansions; returns (their number, the 2-D heuristic's heap arrays:
    new ones when it grew). ``state`` = [heap size, phase, nodes used, goal slot (-1), last
    expanded slot, expansions in all].

    ``params`` = [R_px, arc_px, n_bins, reverse (0/1), reverse_penalty, change_penalty,
    steer_penalty, heuristic_weight, goal_tol_px, goal_tol_rad]. A node is a (pixel, bin) cell,
    numbered (row * W + col) * n_bins + bin; the node table (``keys``: node + 1, 0 empty;
    ``vals``: its slot; a power-of-two size at least twice the slots) maps the nodes seen to
    slots, which keep the continuous pose, g, parent slot, direction and closed flag. Memory
    follows the search: when fewer than ROOM slots or heap entries are left the kernel stops
    before the next expansion with phase _FULL, and the caller grows the arrays (or gives up).
    ``col``: the collision context (above); ``lz``, ``lhk``, ``lhv``: the lazy 2-D obstacle
    heuristic's state and heap (:class:`cprpn.search.lazy_heuristic.LazyObstacleHeuristic`): a
    successor pixel's distance is read when it is closed there, else the 2-D search resumes until
    it is (inf: no way to the goal, the successor is dropped); ``table``: the curve-length table
    (1 x 1 x 1: none); ``cancel``: a deadline's flag, looked at every 256 expansions (a plain
    read, as an atomic load measured 15 % slower here: the caller's budget of CHUNK expansions
    bounds the time between its own deadline checks anyway) and by the 2-D search every 256 of
    its pops (atomic): when that stops it, the expansion under way is undone (the node goes back
    on the heap, open) and the kernel returns."""
    index, pool, used_tiles, runlen, offsets, runs, kh = col[0], col[1], col[2], col[3], col[4], col[5], col[6]
    allowed, ends = col[7], col[10]
    ldist, lflags = lz[0], lz[1]
    h, w = allowed.shape
    R, L = params[0], params[1]
    nb_ = int(params[2])
    rev = params[3] > 0.5
    rev_pen, chg_pen, steer_pen, wgt = params[4], params[5], params[6], params[7]
    tol_px, tol_rad = params[8], params[9]
    gx, gy, gth = goal[0], goal[1], goal[2]
    size = state[0]
    used = state[2]
    cap = nx.shape[0]
    n_sub = int(math.ceil(L / SAMPLE_STEP_PX))
    ds = L / n_sub
    expanded = 0
    state[1] = _RUNNING
    while size > 0 and expanded < budget:
        if (expanded & 255) == 0 and cancel[0]:  # (chunks bound the time between the caller's checks)
            break
        if used + ROOM > cap or size + ROOM > hk.shape[0]:
            state[1] = _FULL
            break
        s = hv[0]
        key_s = hk[0]
        size = heap_pop(hk, hv, size)
        if nclosed[s]:
            continue
        nclosed[s] = 1
        expanded += 1
        x, y, th = nx[s], ny[s], nth[s]
        if math.hypot(x - gx, y - gy) <= tol_px and abs(wrap_angle_atan2(th - gth)) <= tol_rad:
            state[3] = s
            state[1] = _DONE
            break
        state[4] = s  # the last expanded node: where the planner tries its analytic expansion
        interrupted = False
        for d in (1, -1):
            if d < 0 and not rev:
                continue
            if interrupted:
                break
            for steer in (-1, 0, 1):
                # simulate the arc: heading moves (cos θ, −sin θ) in pixels; left (+1) turns CCW
                cx, cy, ct = x, y, th
                ok = True
                for k in range(n_sub):
                    px, py, pt = cx, cy, ct
                    cx, cy, ct = _arc_step(cx, cy, ct, d, steer, ds, R)
                    if _cells_ok(index, pool, used_tiles, runlen, offsets, runs, kh, allowed, px, py, pt,
                                 cx, cy, ct):
                        continue
                    if not ((_near_ends(ends, px, py) or _near_ends(ends, cx, cy))
                            and _exact_step_ok(col, px, py, pt, cx, cy, ct)):
                        ok = False
                        break
                if not ok:
                    continue
                ct = wrap_angle_atan2(ct)
                c2 = int(math.floor(cx + 0.5))
                r2 = int(math.floor(cy + 0.5))
                q = r2 * w + c2
                if lflags[q] & CLOSED:
                    h2 = ldist[q]
                else:
                    h2, lhk, lhv = lazy_h(lz, lhk, lhv, q, cancel)
                    if h2 != h2:  # NaN: the deadline's flag stopped the 2-D search
                        interrupted = True
                        break
                if h2 == math.inf:
                    continue  # no way to the goal from this pixel's component of the C-space
                node = (r2 * w + c2) * nb_ + heading_bin(ct, nb_)
                cost = L * (rev_pen if d < 0 else 1.0) * (1.0 + steer_pen if steer != 0 else 1.0)
                if s != 0 and ndir[s] != d:
                    cost += chg_pen
                g2 = ng[s] + cost
                e = _find(keys, node)
                if keys[e] != _EMPTY:
                    idx = vals[e]
                    if nclosed[idx] or g2 >= ng[idx]:
                        continue
                else:
                    idx = used
                    used += 1
                    keys[e] = node + 1
                    vals[e] = idx
                    nclosed[idx] = 0
                nx[idx], ny[idx], nth[idx] = cx, cy, ct
                ng[idx] = g2
                nparent[idx] = s
                ndir[idx] = d
                hh = max(math.hypot(cx - gx, cy - gy), h2, _curve_h(table, cx, cy, ct, gx, gy, gth))
                size = heap_push(hk, hv, size, g2 + wgt * hh, idx)
        if interrupted:  # undo the expansion: s is open again (its successors so far stay queued)
            nclosed[s] = 0
            size = heap_push(hk, hv, size, key_s, s)
            expanded -= 1
            break
    if size == 0 and state[1] != _DONE:
        state[1] = _DONE
    state[0] = size
    state[2] = used
    state[5] += expanded
    return expanded, lhk, lhv


@nb.njit(cache=True)
def trace(nx, ny, nth, ndir, nparent, slot, params, n_out_max):
    """Poses [x, y, θ, direction] from the start to node ``slot``, re-simulating each node's arc
    at half-pixel steps (the node keeps its pose and direction; the arc is found again from its
    parent by the one primitive that lands on it)."""
    chain = np.empty(n_out_max, np.int64)
    n = 0
    s = slot
    while True:
        chain[n] = s
        n += 1
        if s == 0:
            break
        s = nparent[s]
    R, L = params[0], params[1]
    n_sub = int(math.ceil(L / SAMPLE_STEP_PX))
    ds = L / n_sub
    out = np.empty((n * n_sub + 1, 4), np.float64)
    out[0, 0], out[0, 1], out[0, 2], out[0, 3] = nx[0], ny[0], nth[0], 1.0
    m = 1
    for i in range(n - 2, -1, -1):
        a = chain[i + 1]
        b = chain[i]
        d = ndir[b]
        best = math.inf
        best_steer = 0
        for steer in (-1, 0, 1):  # which primitive lands on b
            ex, ey, ct = nx[a], ny[a], nth[a]
            for k in range(n_sub):
                ex, ey, ct = _arc_step(ex, ey, ct, d, steer, ds, R)
            err = math.hypot(ex - nx[b], ey - ny[b]) + abs(wrap_angle_atan2(ct - nth[b]))
            if err < best:
                best = err
                best_steer = steer
        cx, cy, ct = nx[a], ny[a], nth[a]
        for k in range(n_sub):
            cx, cy, ct = _arc_step(cx, cy, ct, d, best_steer, ds, R)
            out[m, 0], out[m, 1], out[m, 2], out[m, 3] = cx, cy, wrap_angle_atan2(ct), d
            m += 1
    return out[:m]
