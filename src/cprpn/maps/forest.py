"""Random forest maps: the dataset the paper and its MPT baseline use (DESIGN §3).

A 24 m square at 0.05 m/px (480 x 480 px) scattered with circles of radius 0.75 m and squares of
side 1.5 m, each square turned by a uniform random angle; centres are uniform in [0.5, 23.5] m
along both axes and obstacles may overlap. "dense" is MPT's training density (70 circles and 30
squares, about 28 % blocked). "sparse" (25 + 10) keeps the same 7 : 3 mix at about a third of the
obstacles, so it tests generalisation to open maps while still having obstacles to plan around.

The map is the same on every machine for a given (seed, density, size): the random numbers are
PCG64 raw 64-bit outputs turned into doubles by hand (``(x >> 11) * 2**-53``, what
``Generator.random`` does, so no NumPy version change to ``Generator`` methods can alter them), in
a fixed order: circle centres (x, y) per circle, then (x, y, angle) per square. A pixel is
blocked when its centre lies inside or on an obstacle, decided by plain IEEE arithmetic on the
pixel-centre coordinates (no antialiasing, no library drawing). Only the two ``cos``/``sin`` values
per square come from libm; a last-bit difference there could flip a pixel only if its centre lay
within about 1e-14 px of a square's edge.

The density is mixed into the random stream (``SeedSequence(seed, spawn_key=(k,))``), so a sparse
map never repeats the first obstacles of the dense map with the same seed: the disjoint seed
ranges of the splits stay disjoint across densities.

Large maps at the training scale (``keep_scale=True``): obstacles keep their 480 px geometry
(15 px circles, 30 px squares: 0.75 m and 1.5 m at 0.05 m/px) and the obstacle count per area
stays the reference map's (70 + 30 per 480 x 480 px, so ``round(count * (size / 480)**2)`` of
each), with centres uniform in [0.5 m, side - 0.5 m]. The blocked fraction then matches the
480 px maps at any size, which is what a network trained on those maps has seen; at 480 px the
map is exactly the default one. Same random stream and rasterisation rule as above.

Maps come out NOT inflated; the robot radius (0.1 m) is a separate ``grid.inflate(0.1)`` step.
"""
from __future__ import annotations

import math
import numbers

import numpy as np

from cprpn.errors import ConfigError
from cprpn.maps.grid import DEFAULT_RESOLUTION_M, OccupancyGrid
from cprpn.maps.grid import ROBOT_RADIUS_M as _ROBOT_RADIUS_M

FOREST_VERSION = 1             # bump when any change alters the maps a seed produces

MAP_SIZE_PX = 480              # reference map: 480 x 480 px ...
RESOLUTION_M = DEFAULT_RESOLUTION_M  # ... at 0.05 m/px = 24 m square (owned by maps.grid)
CIRCLE_RADIUS_M = 0.75         # 15 px
SQUARE_SIDE_M = 1.5            # 30 px
CENTRE_RANGE_M = (0.5, 23.5)   # obstacle centres, uniform along x and y: [10, 470] px
ROBOT_RADIUS_M = _ROBOT_RADIUS_M  # the inflation the paper's point robot gets (2 px); owned by maps.grid

# density name -> (circles, squares); the index in this order keys the random stream.
DENSITIES: dict[str, tuple[int, int]] = {"dense": (70, 30), "sparse": (25, 10)}


def _uniforms(seed: int, density_key: int, n: int) -> np.ndarray:
    """``n`` doubles in [0, 1) from PCG64, independent of NumPy's Generator method code."""
    seq = np.random.SeedSequence(seed, spawn_key=(density_key,))
    raw = np.random.PCG64(seq).random_raw(n)
    return (raw >> np.uint64(11)).astype(np.float64) * (1.0 / 9007199254740992.0)


def random_forest(seed: int, density: str = "dense", size_px: int = MAP_SIZE_PX,
                  resolution: float = RESOLUTION_M, *, keep_scale: bool = False) -> OccupancyGrid:
    """A random forest map, identical on every machine for the same arguments.

    ``size_px`` other than 480 shrinks (or grows) obstacle sizes and the centre range in
    proportion, so a 96 px map is a 480 px forest scaled by 1/5 with the same obstacle counts.
    ``keep_scale=True`` instead keeps the 480 px obstacle sizes and the obstacle count per area
    (counts grow with the area; see the module docstring): large maps at the training scale.
    ``resolution`` only labels the metres of the result; the pixel geometry depends on
    ``size_px`` alone. Obstacle geometry (pixel units, centres at integer coordinates) is kept in
    ``meta["circles_px"]`` (x, y, radius) and ``meta["squares_px"]`` (x, y, side, angle).
    """
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or seed < 0:
        raise ConfigError(f"forest seed must be a non-negative integer, got {seed!r}")
    if density not in DENSITIES:
        raise ConfigError(f"unknown forest density {density!r}; choose from "
                          f"{', '.join(DENSITIES)}")
    if isinstance(size_px, bool) or not isinstance(size_px, numbers.Integral) or size_px < 8:
        raise ConfigError(f"forest size must be an integer of at least 8 px, got {size_px!r}")
    if isinstance(resolution, bool) or not isinstance(resolution, numbers.Real) \
            or not math.isfinite(resolution) or resolution <= 0:
        raise ConfigError(f"forest resolution must be a positive number, got {resolution!r}")
    size = int(size_px)
    n_circles, n_squares = DENSITIES[density]
    if keep_scale:  # obstacle geometry of the 480 px map, counts in proportion to the area
        area = (size / MAP_SIZE_PX) ** 2
        n_circles, n_squares = round(n_circles * area), round(n_squares * area)
        scale = 1.0
        lo, hi = CENTRE_RANGE_M[0] / RESOLUTION_M, size - CENTRE_RANGE_M[0] / RESOLUTION_M
    else:  # the 480 px forest scaled to the size
        scale = size / MAP_SIZE_PX
        lo, hi = (c / RESOLUTION_M * scale for c in CENTRE_RANGE_M)
    radius = CIRCLE_RADIUS_M / RESOLUTION_M * scale
    half_side = SQUARE_SIDE_M / RESOLUTION_M * scale / 2

    u = _uniforms(int(seed), list(DENSITIES).index(density), 2 * n_circles + 3 * n_squares)
    # Coordinates below are in the corner frame: the map spans [0, size], pixel (r, c) has its
    # centre at (c + 0.5, r + 0.5).
    circles = lo + (hi - lo) * u[:2 * n_circles].reshape(n_circles, 2)      # (n, [x, y])
    sq = u[2 * n_circles:].reshape(n_squares, 3)
    sq_centres = lo + (hi - lo) * sq[:, :2]                                  # (m, [x, y])
    angles = sq[:, 2] * (math.pi / 2)  # a square repeats every quarter turn

    occupied = draw_forest((size, size), circles, radius, sq_centres, half_side, angles)

    meta = {
        "source": f"random_forest(seed={int(seed)}, density={density!r}, size_px={size}"
                  + (", keep_scale=True)" if keep_scale else ")"),
        "format": "forest", "seed": int(seed), "density": density,
        "forest_version": FOREST_VERSION, "size_px": size, "keep_scale": bool(keep_scale),
        "n_circles": n_circles, "n_squares": n_squares,
        "unknown": np.zeros((size, size), dtype=bool), "yaw": 0.0,
        "circles_px": np.column_stack([circles - 0.5, np.full(n_circles, radius)]),
        "squares_px": np.column_stack([sq_centres - 0.5, np.full(n_squares, 2 * half_side),
                                       angles]),
    }
    return OccupancyGrid(occupied, float(resolution), (0.0, 0.0), meta)


def draw_forest(shape: tuple[int, int], circles: np.ndarray, radius: float, squares: np.ndarray,
                half_side: float, angles: np.ndarray) -> np.ndarray:
    """A new (H, W) bool map with the given circles and turned squares blocked.

    The forest's one drawing rule (a pixel is blocked when its centre lies inside or on an
    obstacle; see the module docstring), shared with the procedural forest family
    (``maps.families``). Coordinates are in the corner frame: ``circles`` and ``squares`` are
    (n, [x, y]) centres, pixel (r, c) has its centre at (c + 0.5, r + 0.5).
    """
    occupied = np.zeros(shape, dtype=bool)

    def circle_test(dx: np.ndarray, dy: np.ndarray, k: slice) -> np.ndarray:
        return dx * dx + dy * dy <= radius * radius

    # cos/sin once over all squares (a vector libm call's last bit may depend on the array length)
    cos, sin = np.cos(angles)[:, None, None], np.sin(angles)[:, None, None]

    def square_test(dx: np.ndarray, dy: np.ndarray, k: slice) -> np.ndarray:
        a = cos[k] * dx + sin[k] * dy
        b = cos[k] * dy - sin[k] * dx
        return (np.abs(a) <= half_side) & (np.abs(b) <= half_side)

    _stamp(occupied, circles, radius, circle_test)
    _stamp(occupied, squares, half_side * math.sqrt(2), square_test)
    return occupied


STAMP_CHUNK = 256  # obstacles tested per batch: bounds the (n, K, K) temporaries to a few MB


def _stamp(occupied: np.ndarray, centres: np.ndarray, reach: float, inside) -> None:
    """Mark every pixel whose centre passes ``inside(dx, dy, k)`` for each obstacle.

    ``reach`` bounds the obstacle's extent from its centre; each obstacle is tested on the same
    K x K window of pixels around it, clipped to the map, a batch of obstacles at a time (shape
    (n, K, K); ``k`` is the batch's slice of the obstacle arrays), so memory stays bounded on
    maps with tens of thousands of obstacles and no array ever spans the whole map.
    """
    h, w = occupied.shape
    kk = int(math.ceil(2 * reach)) + 2
    offs = np.arange(kk)
    for b0 in range(0, len(centres), STAMP_CHUNK):
        k = slice(b0, b0 + STAMP_CHUNK)
        cen = centres[k]
        c0 = np.floor(cen[:, 0] - reach - 0.5).astype(np.int64)
        r0 = np.floor(cen[:, 1] - reach - 0.5).astype(np.int64)
        cols = c0[:, None] + offs                                   # (n, K)
        rows = r0[:, None] + offs                                   # (n, K)
        dx = (cols + 0.5 - cen[:, :1])[:, None, :]                 # (n, 1, K)
        dy = (rows + 0.5 - cen[:, 1:])[:, :, None]                 # (n, K, 1)
        hit = inside(dx, dy, k)                                     # (n, K, K)
        hit &= ((rows >= 0) & (rows < h))[:, :, None] & ((cols >= 0) & (cols < w))[:, None, :]
        n_idx, i, j = np.nonzero(hit)
        occupied[rows[n_idx, i], cols[n_idx, j]] = True
