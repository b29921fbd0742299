"""The corridor hint: a coarse cost-to-go channel that tells the network where short routes run.

Why: a network shown only the map and the start/goal squares learns the prior of its training
forests, where the optimal path hugs the start-goal line; on maps with long walls (office floors,
mazes, game maps) the path leaves that ellipse and the region misses it (session-3 bench: rung 0
in 15 % of maze and 30 % of indoor queries). An exact search on a grid a few times coarser than
the network's view costs a few milliseconds and knows which way round each wall is shorter, so
the network's job becomes refining a coarse route into a tight corridor, which transfers across
map families. The third input channel (``ModelConfig.in_chans == 3``) carries

    hint = exp(-excess / HINT_TAU),  excess = (d_s + d_g - d*) / d*,

where d_s, d_g are 8-connected distances from start and goal on the hint grid and d* = d_s(goal):
1 on the coarse optimal route, e^-0.5 at 5 % detour, ~0 far off it and 0 where blocked or
unreachable (all 0 when the coarse grid does not join start and goal, so the network falls back
to what the map alone says).

The hint is computed on the network's view itself (numba, Dial's buckets; ~0.7 ms per distance
field at the shipped model's 120² view, ~3 ms at 240²):
a coarser grid would be 4x cheaper but cannot keep both thin walls and narrow doors (a 2-px wall
vanishes under any occupancy rule that keeps a 2-px door open, and the other way round), and a
hint that routes through a vanished wall teaches the network to distrust it.

Known limit: walls thinner than the view's factor vanish from the view itself (a view pixel is
free when half the map under it is), so on a map seen coarser than its pixels the hint can run
through walls (a Moving AI maze with 1-px walls under the plain 320 px cap, factor 1.6; the
shipped weights' ``max_coarsening`` now shows such 1 m/cell maps at their own pixels). The
region rule judges connectivity on the strict view first (cprpn.planning.region_rule), which
keeps such regions honest; a hint computed on the strict
view was measured worse with weights trained on this one (MODEL.md) and needs its own training.
"""
from __future__ import annotations

import numpy as np

HINT_TAU = 0.1  # relative detour at which the hint falls to 1/e
_SNAP_PX = 2    # a start/goal on a blocked view pixel moves to a free one this close


def _snap(free: np.ndarray, p: tuple[float, float]) -> tuple[float, float] | None:
    """Nearest free cell centre to ``p`` within _SNAP_PX (None when there is none)."""
    h, w = free.shape
    c, r = int(round(p[0])), int(round(p[1]))
    best, best_d = None, np.inf
    for rr in range(max(r - _SNAP_PX, 0), min(r + _SNAP_PX + 1, h)):
        for cc in range(max(c - _SNAP_PX, 0), min(c + _SNAP_PX + 1, w)):
            d = (rr - r) ** 2 + (cc - c) ** 2
            if free[rr, cc] and d < best_d:
                best, best_d = (float(cc), float(rr)), d
    return best


def corridor_hint(free: np.ndarray, start, goal) -> np.ndarray:
    """(H, W) float32 hint in [0, 1] for a network view ``free`` (bool) and points in its pixels;
    all zero when the view does not join start and goal."""
    from cprpn.search.astar import distance_field

    free = np.asarray(free, dtype=bool)
    none = np.zeros(free.shape, np.float32)
    s, g = _snap(free, (float(start[0]), float(start[1]))), _snap(free, (float(goal[0]), float(goal[1])))
    if s is None or g is None:
        return none
    d_s = distance_field(free, s)
    d_star = d_s[int(g[1]), int(g[0])]
    if not np.isfinite(d_star):
        return none
    d_g = distance_field(free, g)
    excess = (d_s + d_g - d_star) / max(float(d_star), 1.0)
    hint = np.exp(-np.maximum(excess, 0.0) / HINT_TAU)  # inf -> 0
    return hint.astype(np.float32)
