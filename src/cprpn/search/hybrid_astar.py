"""Hybrid-A* search in (x, y, θ): the kernel behind the ``hybrid-astar`` planner.

Dolgov et al.'s scheme on the project's grid: a node is a (pixel, heading bin) cell that keeps
one continuous pose (x, y, θ) — the best found for it; successors are short arcs of the minimum
turning radius (left, straight, right; forward, and reverse for a car), checked against the
conservative per-heading-bin pose-validity maps of :mod:`cprpn.kinematics.collision` at every
half pixel of travel; costs are arc length with reverse and direction-change penalties; the
heuristic is the larger of the Euclidean distance and a 2-D obstacle distance field (both
admissible). The exact goal pose is reached by analytic expansion (a Reeds–Shepp / Dubins curve),
which the planner tries between chunks of expansions (:class:`HybridSearch`), so the kernel is
resumable like :func:`cprpn.search.astar.astar`: all state lives in the caller's arrays.
"""
from __future__ import annotations

import math

import numba as nb
import numpy as np

from cprpn.search.lazyheap import heap_pop, heap_push

SAMPLE_PX = 0.5   # collision samples along a primitive, at most this far apart
_NEW, _RUNNING, _DONE, _FULL = 0, 1, 2, 3   # state[1]: phase of a resumable search
TWO_PI = 2.0 * math.pi


@nb.njit(cache=True, inline="always")
def _bin(th, n_bins):
    b = int(math.floor(th / (TWO_PI / n_bins) + 0.5)) % n_bins
    return b + n_bins if b < 0 else b


@nb.njit(cache=True, inline="always")
def _wrap(th):
    return math.atan2(math.sin(th), math.cos(th))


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


@nb.njit(cache=True, inline="always")
def _pose_ok(valid, x, y, th):
    n_bins, h, w = valid.shape
    c = int(math.floor(x + 0.5))
    r = int(math.floor(y + 0.5))
    if r < 0 or r >= h or c < 0 or c >= w:
        return False
    return valid[_bin(th, n_bins), r, c]


@nb.njit(cache=True, inline="always")
def _step_ok(valid, x0, y0, t0, x1, y1, t1):
    """A sub-step of at most half a pixel from (x0, y0, t0) to (x1, y1, t1) is certified when
    every pixel of the 2 x 2 block spanned by its ends is valid for both ends' heading bins: the
    reference point's segment touches no other pixel, and the heading stays between the two."""
    n_bins, h, w = valid.shape
    ca, cb = int(math.floor(x0 + 0.5)), int(math.floor(x1 + 0.5))
    ra, rb = int(math.floor(y0 + 0.5)), int(math.floor(y1 + 0.5))
    if min(ra, rb) < 0 or max(ra, rb) >= h or min(ca, cb) < 0 or max(ca, cb) >= w:
        return False
    ba, bb = _bin(t0, n_bins), _bin(t1, n_bins)
    for r in (ra, rb):
        for c in (ca, cb):
            if not (valid[ba, r, c] and valid[bb, r, c]):
                return False
    return True


@nb.njit(cache=True)
def poses_ok(valid, poses):
    """Whether every step between consecutive pose (x, y, θ) rows of ``poses`` (at most half a
    pixel apart) is certified by :func:`_step_ok`."""
    if poses.shape[0] == 1:
        return _pose_ok(valid, poses[0, 0], poses[0, 1], poses[0, 2])
    for i in range(1, poses.shape[0]):
        if not _step_ok(valid, poses[i - 1, 0], poses[i - 1, 1], poses[i - 1, 2],
                        poses[i, 0], poses[i, 1], poses[i, 2]):
            return False
    return True


@nb.njit(cache=True)
def hybrid_core(valid, h2d, goal, params, slot_of, nx, ny, nth, ng, nparent, ndir, nclosed,
                hk, hv, state, budget, cancel):
    """Run at most ``budget`` expansions; returns their number. ``state`` = [heap size, phase,
    nodes used, goal slot (-1), last expanded slot, expansions in all].

    ``params`` = [R_px, arc_px, n_bins, reverse (0/1), reverse_penalty, change_penalty,
    steer_penalty, heuristic_weight, goal_tol_px, goal_tol_rad]. ``slot_of`` (H*W*n_bins, int32)
    holds slot + 1 of each (pixel, bin) node (0: unseen; np.zeros: pages are mapped on first
    write). Slots keep the continuous pose, g, parent slot, direction and closed flag."""
    n_bins, h, w = valid.shape
    R, L = params[0], params[1]
    nb_ = int(params[2])
    rev = params[3] > 0.5
    rev_pen, chg_pen, steer_pen, wgt = params[4], params[5], params[6], params[7]
    tol_px, tol_rad = params[8], params[9]
    gx, gy, gth = goal[0], goal[1], goal[2]
    size = state[0]
    used = state[2]
    cap = nx.shape[0]
    n_sub = int(math.ceil(L / SAMPLE_PX))
    ds = L / n_sub
    expanded = 0
    while size > 0 and expanded < budget:
        if (expanded & 255) == 0 and cancel[0]:
            break
        s = hv[0]
        size = heap_pop(hk, hv, size)
        if nclosed[s]:
            continue
        nclosed[s] = 1
        expanded += 1
        x, y, th = nx[s], ny[s], nth[s]
        if math.hypot(x - gx, y - gy) <= tol_px and abs(_wrap(th - gth)) <= tol_rad:
            state[3] = s
            state[1] = _DONE
            break
        state[4] = s  # the last expanded node: where the planner tries its analytic expansion
        for d in (1, -1):
            if d < 0 and not rev:
                continue
            for steer in (-1, 0, 1):
                # simulate the arc: heading moves (cos θ, −sin θ) in pixels; left (+1) turns CCW
                cx, cy, ct = x, y, th
                ok = True
                for k in range(n_sub):
                    px, py, pt = cx, cy, ct
                    cx, cy, ct = _arc_step(cx, cy, ct, d, steer, ds, R)
                    if not _step_ok(valid, px, py, pt, cx, cy, ct):
                        ok = False
                        break
                if not ok:
                    continue
                ct = _wrap(ct)
                c2 = int(math.floor(cx + 0.5))
                r2 = int(math.floor(cy + 0.5))
                node = (r2 * w + c2) * nb_ + _bin(ct, nb_)
                cost = L * (rev_pen if d < 0 else 1.0) * (1.0 + steer_pen if steer != 0 else 1.0)
                if s != 0 and ndir[s] != d:
                    cost += chg_pen
                g2 = ng[s] + cost
                idx = slot_of[node] - 1
                if idx >= 0:
                    if nclosed[idx] or g2 >= ng[idx]:
                        continue
                else:
                    if used >= cap:
                        state[1] = _FULL
                        state[0] = size
                        state[2] = used
                        state[5] += expanded
                        return expanded
                    idx = used
                    used += 1
                    slot_of[node] = idx + 1
                    nclosed[idx] = 0
                nx[idx], ny[idx], nth[idx] = cx, cy, ct
                ng[idx] = g2
                nparent[idx] = s
                ndir[idx] = d
                hh = max(math.hypot(cx - gx, cy - gy), h2d[r2 * w + c2])
                if size >= hk.shape[0]:
                    state[1] = _FULL
                    state[0] = size
                    state[2] = used
                    state[5] += expanded
                    return expanded
                size = heap_push(hk, hv, size, g2 + wgt * hh, idx)
    if size == 0 and state[1] != _DONE:
        state[1] = _DONE
    state[0] = size
    state[2] = used
    state[5] += expanded
    return expanded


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
    n_sub = int(math.ceil(L / SAMPLE_PX))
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
            err = math.hypot(ex - nx[b], ey - ny[b]) + abs(_wrap(ct - nth[b]))
            if err < best:
                best = err
                best_steer = steer
        cx, cy, ct = nx[a], ny[a], nth[a]
        for k in range(n_sub):
            cx, cy, ct = _arc_step(cx, cy, ct, d, best_steer, ds, R)
            out[m, 0], out[m, 1], out[m, 2], out[m, 3] = cx, cy, _wrap(ct), d
            m += 1
    return out[:m]
