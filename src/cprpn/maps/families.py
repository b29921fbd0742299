"""Procedural map families beside the paper's forests: training data that looks like user maps.

The shipped model saw only random forests and fails on offices, mazes, caves and cities (issue
11). Each family here draws one kind of map people plan on; all share these rules:

- ``generate(family, seed, (height, width))`` or ``FAMILIES[family](seed, height, width)``
  returns an ``OccupancyGrid`` at 0.05 m/px, NOT inflated (the robot radius, 2 px, is the
  separate ``grid.inflate()`` step, as for forests). Any height and width of at least
  ``MIN_SIDE_PX`` work, aspect ratios 1:3 included.
- Sizes are metric: a wall, a door or a street has the same width in px on every map size, and a
  larger map holds more of them (a 960 px floor has more rooms, not bigger ones).
- Deterministic: the random stream is NumPy's PCG64 ``default_rng`` seeded with
  ``SeedSequence(seed, spawn_key=(crc32(family),))``, so the same environment seed gives unrelated
  maps in different families (and never a forest density's stream, whose keys are 0 and 1), and
  the disjoint seed ranges of the dataset splits stay disjoint in every family. The maps use
  Generator methods, whose streams NumPy may in principle change between versions (forest.py
  avoids them for the paper's maps); the tests pin hashes, and ``FAMILIES_VERSION`` is bumped
  when a change here alters the map a seed gives.
- Every family keeps the planning map usable: after inflation the largest free component spans
  the map, so far-apart start/goal pairs exist (the tests check each family).

The families and what they draw per map (pixel sizes at 0.05 m/px):

- ``forest-continuous``: the paper's circles and turned squares (forest.py's drawing rule) at a
  density drawn uniformly between 21 and 130 obstacles per 480 x 480 px (sparse is 35, dense 100),
  7 : 3 circles to squares, so the network sees every density between and beyond the two.
- ``indoor``: an office floor: outer walls, corridors (20-50 px) that run along the building and
  branch, rooms by recursive partitioning, walls 2-6 px, doors 12-30 px (>= 8 px open after
  inflation; every partition wall has one, so every room is reachable), some furniture kept
  10 px off the walls, sometimes unknown space around the building (blocked; ``meta["unknown"]``).
- ``maze``: a perfect maze (depth-first, long winding corridors, or Kruskal, many short dead ends),
  sometimes braided (walls removed at random to make loops); corridor width 5-36 px, log-uniform,
  so 1-32 px stay open after the 2 px inflation (a corridor of w px keeps w - 4 px); walls 1-8 px.
- ``cave``: cellular automata (random fill, the 4-5 rule) on a coarse grid of 3-8 px cells,
  upsampled and smoothed to organic walls; only the free space that reaches the largest component
  after inflation is kept, the rest is blocked (as games fill unreachable pockets).
- ``city``: rectangular blocks of 50-160 px (at most half the shorter side) between streets of
  12-40 px (avenues 40-64 px), buildings set back 2-8 px from the street on lots split by alleys,
  some parks with trees, and sometimes a diagonal avenue cut through the grid.
- ``random-cells``: Moving AI "random" maps: square cells of 1-8 px, each blocked independently.
  A 1 px cell at 40 % would leave nothing after inflation, so the density drawn (10-40 %) is the
  expected blocked share of the planning map *after* the 2 px inflation, and the per-cell
  probability is solved from it (lower for small cells): passages survive at every cell size.
"""
from __future__ import annotations

import itertools
import math
import numbers
import zlib
from collections.abc import Callable

import numpy as np

from cprpn.errors import ConfigError
from cprpn.maps.forest import (
    CIRCLE_RADIUS_M,
    MAP_SIZE_PX,
    RESOLUTION_M,
    SQUARE_SIDE_M,
    draw_forest,
)
from cprpn.maps.grid import ROBOT_RADIUS_M, OccupancyGrid, inflate_mask

FAMILIES_VERSION = 1   # bump when any change alters the maps a seed produces
MIN_SIDE_PX = 32       # shortest map side a family draws
INFLATE_PX = ROBOT_RADIUS_M / RESOLUTION_M  # 2 px: what the planning map loses at every wall

Family = Callable[[int, int, int], OccupancyGrid]
FAMILIES: dict[str, Family] = {}  # name -> family(seed, height, width), in registration order


def _rng(family: str, seed: int) -> np.random.Generator:
    key = zlib.crc32(family.encode())
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(key,)))


def _family(name: str):
    """Register ``draw(rng, height, width) -> (occupied, params)`` as family ``name``; the
    registered function checks its arguments and wraps the result in an OccupancyGrid."""
    def deco(draw):
        def make(seed: int, height: int, width: int) -> OccupancyGrid:
            seed, height, width = _check(name, seed, height, width)
            occupied, params = draw(_rng(name, seed), height, width)
            unknown = params.pop("unknown", None)
            meta = {"source": f"generate({name!r}, seed={seed}, shape=({height}, {width}))",
                    "format": "family", "family": name, "seed": seed,
                    "families_version": FAMILIES_VERSION, "params": params, "yaw": 0.0,
                    "unknown": np.zeros((height, width), bool) if unknown is None else unknown}
            return OccupancyGrid(occupied, RESOLUTION_M, (0.0, 0.0), meta)
        make.__name__ = make.__qualname__ = draw.__name__.lstrip("_")
        make.__doc__ = draw.__doc__
        FAMILIES[name] = make
        return make
    return deco


def _check(name: str, seed, height, width) -> tuple[int, int, int]:
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or seed < 0:
        raise ConfigError(f"{name} map seed must be a non-negative integer, got {seed!r}")
    for side in (height, width):
        if isinstance(side, bool) or not isinstance(side, numbers.Integral) or side < MIN_SIDE_PX:
            raise ConfigError(f"{name} map sides must be integers of at least {MIN_SIDE_PX} px, "
                              f"got {(height, width)!r}")
    return int(seed), int(height), int(width)


def generate(family: str, seed: int,
             shape: tuple[int, int] = (MAP_SIZE_PX, MAP_SIZE_PX)) -> OccupancyGrid:
    """Map ``seed`` of ``family`` with ``shape`` = (height, width) px; see the module docstring."""
    if family not in FAMILIES:
        raise ConfigError(f"unknown map family {family!r}; choose from {', '.join(FAMILIES)}")
    try:
        height, width = shape
    except (TypeError, ValueError):
        raise ConfigError(f"map shape must be (height, width), got {shape!r}") from None
    return FAMILIES[family](seed, height, width)


# ---------------------------------------------------------------------------------- helpers

def _box_sum(a: np.ndarray, k: int) -> np.ndarray:
    """Exact sums over the centred k x k window (k odd, zero outside) of an integer array."""
    p = k // 2
    c = np.pad(a.astype(np.int32), ((p + 1, p), (p + 1, p))).cumsum(0).cumsum(1)
    return c[k:, k:] - c[:-k, k:] - c[k:, :-k] + c[:-k, :-k]


def _keep_reachable(occupied: np.ndarray) -> np.ndarray:
    """Block the free space that does not reach the largest free component after inflation.

    Keeps the raw free pixels within the inflation radius of that component, so inflating the
    result gives back (up to a few stray pixels) just that component.
    """
    from cprpn.search.connectivity import free_components

    labels, n = free_components(~inflate_mask(occupied, INFLATE_PX))
    if n == 0:
        return occupied
    keep = labels == np.bincount(labels.ravel())[1:].argmax() + 1
    return occupied | ~inflate_mask(keep, INFLATE_PX)


def _disk(occupied: np.ndarray, cy: float, cx: float, r: float) -> None:
    """Block the pixels whose centres lie within ``r`` of (cx, cy) (pixel-centre coordinates)."""
    h, w = occupied.shape
    r0, r1 = max(0, int(cy - r)), min(h, int(cy + r) + 1)
    c0, c1 = max(0, int(cx - r)), min(w, int(cx + r) + 1)
    yy, xx = np.ogrid[r0:r1, c0:c1]
    occupied[r0:r1, c0:c1] |= (yy - cy) ** 2 + (xx - cx) ** 2 <= r * r


# ---------------------------------------------------------------------------------- families

FOREST_COUNT_RANGE = (21.0, 130.0)  # obstacles per 480 x 480 px (sparse 35, dense 100)


@_family("forest-continuous")
def _forest_continuous(rng: np.random.Generator, h: int, w: int):
    """Random forest at a density drawn from a continuous range (forest.py's obstacles)."""
    per_ref = rng.uniform(*FOREST_COUNT_RANGE)
    n = per_ref * h * w / MAP_SIZE_PX ** 2
    n_c, n_s = round(0.7 * n), round(0.3 * n)
    margin = 0.5 / RESOLUTION_M  # centres 0.5 m inside the border, as in forest.py
    lo, hi = np.array([margin, margin]), np.array([w - margin, h - margin])
    circles = lo + (hi - lo) * rng.random((n_c, 2))
    squares = lo + (hi - lo) * rng.random((n_s, 2))
    angles = rng.random(n_s) * (math.pi / 2)
    occ = draw_forest((h, w), circles, CIRCLE_RADIUS_M / RESOLUTION_M, squares,
                      SQUARE_SIDE_M / RESOLUTION_M / 2, angles)
    return occ, {"obstacles_per_480": round(per_ref, 3), "n_circles": n_c, "n_squares": n_s}


@_family("indoor")
def _indoor(rng: np.random.Generator, h: int, w: int):
    """Office-like floor: outer walls, corridors, rooms by recursive partitioning, doors."""
    t = int(rng.integers(2, 7))                    # wall thickness, px
    inset = int(rng.integers(0, min(h, w) // 16 + 1)) if rng.random() < 0.5 else 0
    min_room, max_room = int(rng.integers(44, 70)), int(rng.integers(110, 220))
    # small maps get rooms too (34 px: the widest door fits in every wall)
    min_room = min(min_room, max(34, (min(h, w) - 2 * t) // 3))
    max_room = min(max_room, max(2 * min_room + t, min(h, w) // 2))
    corridors_left = int(rng.integers(0, 4))
    occ = np.ones((h, w), bool)
    occ[inset + t:h - inset - t, inset + t:w - inset - t] = False
    unknown = np.ones((h, w), bool)
    unknown[inset:h - inset, inset:w - inset] = False
    # A region is a free box (r0, r1, c0, c1) inside walls of t px, with flags (top, bottom,
    # left, right) for the sides that face a corridor. A vertical wall runs along rows.
    doors: list[tuple[bool, int, int, int]] = []   # (in a vertical wall, wall start, lo, hi)
    openings: list[tuple[slice, slice]] = []       # cleared after all walls are drawn

    def narrows_door(vertical: bool, lo: int, hi: int, box) -> bool:
        """Would a wall band [lo, hi) across ``box`` end on (or beside) a door of its walls?"""
        r0, r1, c0, c1 = box
        ends = (r0 - t, r1) if vertical else (c0 - t, c1)  # the walls the band ends on
        return any(v != vertical and at in ends and d0 - 3 < hi and lo < d1 + 3
                   for v, at, d0, d1 in doors)

    def band_at(vertical: bool, lo: int, hi: int, width: int, box) -> int | None:
        """Where a wall band ``width`` px wide starting in [lo, hi] narrows no door (8 tries)."""
        if hi < lo:
            return None
        for x in rng.integers(lo, hi + 1, size=8):
            if not narrows_door(vertical, int(x), int(x) + width, box):
                return int(x)
        return None

    def wall(vertical: bool, at: int, box) -> None:
        r0, r1, c0, c1 = box
        if vertical:
            occ[r0:r1, at:at + t] = True
        else:
            occ[at:at + t, c0:c1] = True

    def door(vertical: bool, at: int, box) -> None:
        """A door 12-30 px wide somewhere along the wall at ``at`` that bounds ``box``."""
        s0, s1 = box[:2] if vertical else box[2:]
        d = int(rng.integers(12, 31))
        if s1 - s0 >= d + 4:
            lo = int(rng.integers(s0 + 2, s1 - 2 - d + 1))
            doors.append((vertical, at, lo, lo + d))
            openings.append((slice(lo, lo + d), slice(at, at + t)) if vertical
                            else (slice(at, at + t), slice(lo, lo + d)))

    def halves(vertical: bool, x: int, width: int, box, sides, flag: bool):
        """The regions either side of a band [x, x + width) across ``box``; the sides facing
        the band get ``flag`` (True: the band is a corridor)."""
        r0, r1, c0, c1 = box
        if vertical:
            return [((r0, r1, c0, x), (*sides[:3], flag)),
                    ((r0, r1, x + width, c1), (*sides[:2], flag, sides[3]))]
        return [((r0, x, c0, c1), (sides[0], flag, *sides[2:])),
                ((x + width, r1, c0, c1), (flag, *sides[1:]))]

    rooms = n_corridors = 0
    stack = [((inset + t, h - inset - t, inset + t, w - inset - t), (False,) * 4)]
    while stack:
        box, sides = stack.pop()
        r0, r1, c0, c1 = box
        # a corridor: a strip walled both sides, across the region, perpendicular to the
        # corridor it meets (so corridors branch), else along the region's longer side
        vertical = sides[0] or sides[1] or (not (sides[2] or sides[3]) and c1 - c0 < r1 - r0)
        if corridors_left > 0 and rng.random() < 0.8:
            cw = int(rng.integers(20, 51))
            lo, hi = (c0, c1) if vertical else (r0, r1)
            x = band_at(vertical, lo + min_room, hi - min_room - cw - 2 * t, cw + 2 * t, box)
            if x is not None:
                corridors_left, n_corridors = corridors_left - 1, n_corridors + 1
                a, b = x + t, x + t + cw                      # the corridor's open strip
                for at in (x, b):
                    wall(vertical, at, box)
                    door(vertical, at, box)
                ends = ((sides[0], r0 - t), (sides[1], r1)) if vertical else \
                    ((sides[2], c0 - t), (sides[3], c1))
                for meets_corridor, at in ends:  # open into the corridor this one meets
                    if meets_corridor:
                        openings.append((slice(at, at + t), slice(a, b)) if vertical
                                        else (slice(a, b), slice(at, at + t)))
                stack += halves(vertical, x, cw + 2 * t, box, sides, True)
                continue
        # a partition wall across the longer side (else the other one), with a door
        long = max(r1 - r0, c1 - c0)
        if long > max_room or (long >= 2 * min_room + t and rng.random() < 0.25):
            x = None
            for vertical in (c1 - c0 >= r1 - r0, c1 - c0 < r1 - r0):
                lo, hi = (c0, c1) if vertical else (r0, r1)
                x = band_at(vertical, lo + min_room, hi - min_room - t, t, box)
                if x is not None:
                    wall(vertical, x, box)
                    door(vertical, x, box)
                    stack += halves(vertical, x, t, box, sides, False)
                    break
            if x is not None:
                continue
        # a room: doors onto the corridors beside it, some furniture away from the walls
        rooms += 1
        for faces, vertical, at in zip(sides, (False, False, True, True), (r0 - t, r1, c0 - t, c1)):
            if faces and rng.random() < 0.85:
                door(vertical, at, box)
        if rng.random() < 0.6:
            for _ in range(int(rng.integers(1, 5))):
                fh, fw = (int(v) for v in rng.integers([4, 8], [15, 41]))
                if rng.random() < 0.5:
                    fh, fw = fw, fh
                if r1 - r0 - 20 > fh and c1 - c0 - 20 > fw:
                    y = int(rng.integers(r0 + 10, r1 - 10 - fh + 1))
                    x = int(rng.integers(c0 + 10, c1 - 10 - fw + 1))
                    occ[y:y + fh, x:x + fw] = True
    for rows, cols in openings:
        occ[rows, cols] = False
    return occ, {"wall_px": t, "rooms": rooms, "corridors": n_corridors, "doors": len(doors),
                 "inset_px": inset, "unknown": unknown}


_PERMS = list(itertools.permutations(range(4)))  # neighbour orders for the depth-first maze
_STEPS = ((-1, 0), (1, 0), (0, -1), (0, 1))      # (row, col) step of each direction


@_family("maze")
def _maze(rng: np.random.Generator, h: int, w: int):
    """Perfect or braided maze; corridor 5-36 px (1-32 px open after inflation), walls 1-8 px."""
    tw = int(rng.integers(1, 9))
    cw = int(math.exp(rng.uniform(math.log(5), math.log(37))))
    cw = max(5, min(cw, min(h, w) - 2 * tw))
    algorithm = "dfs" if rng.random() < 0.6 else "kruskal"
    braid = 0.0 if rng.random() < 0.4 else float(rng.uniform(0.05, 0.4))
    nr, nc = max(1, (h - tw) // (cw + tw)), max(1, (w - tw) // (cw + tw))
    east = np.zeros((nr, nc), bool)   # passage from cell (i, j) to (i, j + 1)
    south = np.zeros((nr, nc), bool)  # passage from cell (i, j) to (i + 1, j)
    if algorithm == "dfs":
        order = rng.integers(0, 24, size=nr * nc).tolist()
        seen = np.zeros(nr * nc, bool)
        tried = [0] * (nr * nc)
        start = int(rng.integers(nr * nc))
        seen[start], stack = True, [start]
        while stack:
            u = stack[-1]
            k = tried[u]
            if k == 4:
                stack.pop()
                continue
            tried[u] = k + 1
            i, j = divmod(u, nc)
            d = _PERMS[order[u]][k]
            i2, j2 = _STEPS[d][0] + i, _STEPS[d][1] + j
            if 0 <= i2 < nr and 0 <= j2 < nc and not seen[i2 * nc + j2]:
                (south if i2 != i else east)[min(i, i2), min(j, j2)] = True
                seen[i2 * nc + j2] = True
                stack.append(i2 * nc + j2)
    else:  # Kruskal: the minimum spanning tree of random edge weights (unique: weights distinct)
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import minimum_spanning_tree

        ids = np.arange(nr * nc).reshape(nr, nc)
        a = np.concatenate([ids[:, :-1].ravel(), ids[:-1, :].ravel()])
        b = np.concatenate([ids[:, 1:].ravel(), ids[1:, :].ravel()])
        weight = 1.0 + rng.random(len(a))
        tree = minimum_spanning_tree(coo_matrix((weight, (a, b)), shape=(nr * nc,) * 2)).tocoo()
        lo, hi = np.minimum(tree.row, tree.col), np.maximum(tree.row, tree.col)
        horiz = lo // nc == hi // nc                  # same row: an east passage
        east.flat[lo[horiz]] = True
        south.flat[lo[~horiz]] = True
    east[:, -1] = south[-1, :] = False
    if braid:  # open interior walls at random: loops
        east |= (rng.random((nr, nc)) < braid) & (np.arange(nc) < nc - 1)
        south |= (rng.random((nr, nc)) < braid) & (np.arange(nr) < nr - 1)[:, None]
    small = np.zeros((2 * nr + 1, 2 * nc + 1), bool)  # cells and passages, then walls between
    small[1::2, 1::2] = True
    small[1::2, 2::2] = east
    small[2::2, 1::2] = south
    free = np.repeat(np.repeat(small, [tw, cw] * nr + [tw], 0), [tw, cw] * nc + [tw], 1)
    occ = np.ones((h, w), bool)
    fh, fw = min(h, free.shape[0]), min(w, free.shape[1])
    y, x = (h - fh) // 2, (w - fw) // 2
    occ[y:y + fh, x:x + fw] = ~free[:fh, :fw]
    return occ, {"corridor_px": cw, "wall_px": tw, "algorithm": algorithm, "braid": round(braid, 3)}


@_family("cave")
def _cave(rng: np.random.Generator, h: int, w: int):
    """Cellular-automata cave; the free space unreachable after inflation is filled."""
    for attempt in range(8):  # redraw the rare cave whose main chamber is small
        s = int(rng.integers(3, 9))                    # coarse cell, px
        fill = float(rng.uniform(0.40, 0.48))
        steps = int(rng.integers(3, 6))
        gh, gw = -(-h // s) + 2, -(-w // s) + 2
        g = rng.random((gh, gw)) < fill
        for _ in range(steps):                         # the 4-5 rule, the border stays rock
            g[0, :] = g[-1, :] = g[:, 0] = g[:, -1] = True
            g = _box_sum(g, 3) >= 5
        g[0, :] = g[-1, :] = g[:, 0] = g[:, -1] = True
        big = np.repeat(np.repeat(g, s, 0), s, 1).astype(np.uint8)
        k = s | 1                                      # smooth the blocky coarse walls
        rock = 2 * _box_sum(big, k) > k * k
        y, x = (rock.shape[0] - h) // 2, (rock.shape[1] - w) // 2
        occ = _keep_reachable(rock[y:y + h, x:x + w])
        if (~inflate_mask(occ, INFLATE_PX)).mean() >= 0.3:
            break
    return occ, {"cell_px": s, "fill": round(fill, 3), "steps": steps, "attempts": attempt + 1}


def _street_grid(rng: np.random.Generator, n: int, longest: int) -> list[tuple[int, int]]:
    """Blocks [a, b) along one axis of n px, between streets of varied widths, random phase;
    blocks are at most ``longest`` px."""
    pos, blocks = -int(rng.integers(0, longest)), []
    while pos < n:
        b = int(rng.integers(min(50, longest), longest + 1))
        if max(pos, 0) < min(pos + b, n):
            blocks.append((max(pos, 0), min(pos + b, n)))
        pos += b + int(rng.integers(40, 65) if rng.random() < 0.15 else rng.integers(12, 41))
    return blocks


@_family("city")
def _city(rng: np.random.Generator, h: int, w: int):
    """City blocks: buildings on lots between streets of varied widths, parks, diagonals."""
    setback = int(rng.integers(2, 9))
    occ = np.zeros((h, w), bool)
    longest = max(30, min(160, min(h, w) // 2))  # small maps: small blocks, still streets
    rows, cols = _street_grid(rng, h, longest), _street_grid(rng, w, longest)
    parks = 0
    for (r0, r1), (c0, c1) in itertools.product(rows, cols):
        if rng.random() < 0.1:  # a park with a few trees
            parks += 1
            for _ in range(int(rng.integers(0, 6))):
                _disk(occ, rng.uniform(r0, r1), rng.uniform(c0, c1), rng.uniform(2, 7))
            continue
        r0, r1, c0, c1 = r0 + setback, r1 - setback, c0 + setback, c1 - setback
        if r1 - r0 < 4 or c1 - c0 < 4:
            continue
        alley = int(rng.choice([0, 0, 3, 6, 10]))
        nr = max(1, min(4, (r1 - r0) // int(rng.integers(40, 90)) + 1))
        nc = max(1, min(4, (c1 - c0) // int(rng.integers(40, 90)) + 1))
        ys, xs = np.linspace(r0, r1, nr + 1).astype(int), np.linspace(c0, c1, nc + 1).astype(int)
        for i, j in itertools.product(range(nr), range(nc)):
            if rng.random() < 0.08:  # an empty lot
                continue
            a = alley // 2
            occ[ys[i] + (a if i else 0):ys[i + 1] - (a if i < nr - 1 else 0),
                xs[j] + (a if j else 0):xs[j + 1] - (a if j < nc - 1 else 0)] = True
    diagonal = bool(rng.random() < 0.4)
    if diagonal:  # an avenue from the top edge to the bottom one, cut through the blocks
        import cv2

        img = occ.view(np.uint8).copy()
        x0, x1 = (int(v) for v in rng.integers(0, w, size=2))
        cv2.line(img, (x0, 0), (x1, h - 1), 0, thickness=int(rng.integers(14, 31)))
        occ = img.astype(bool)
    return occ, {"setback_px": setback, "blocks": len(rows) * len(cols), "parks": parks,
                 "diagonal": diagonal}


def _cells_in_reach(b: int) -> float:
    """Mean number of b-px cells that can block a pixel after inflation (over its cell offsets)."""
    reach = int(INFLATE_PX)
    i = np.arange(b)[:, None]
    cells = np.arange(-(reach // b) - 2, reach // b + 3)[None, :]
    d = np.maximum(0, np.maximum(cells * b - i, i - (cells * b + b - 1)))  # (b, cells)
    dd = d[:, None, :, None] ** 2 + d[None, :, None, :] ** 2                # (b, b, cells, cells)
    return float((dd <= INFLATE_PX ** 2).sum(axis=(2, 3)).mean())


@_family("random-cells")
def _random_cells(rng: np.random.Generator, h: int, w: int):
    """Moving AI style random map: b-px cells (b = 1..8) blocked independently."""
    b = int(rng.integers(1, 9))
    density = float(rng.uniform(0.10, 0.40))       # expected blocked share after inflation
    p = 1.0 - (1.0 - density) ** (1.0 / _cells_in_reach(b))
    cells = rng.random((-(-h // b), -(-w // b))) < p
    occ = np.repeat(np.repeat(cells, b, 0), b, 1)[:h, :w]
    return occ, {"cell_px": b, "density_inflated": round(density, 3),
                 "cell_probability": round(p, 4)}


__all__ = ["FAMILIES", "FAMILIES_VERSION", "MIN_SIDE_PX", "generate"]
