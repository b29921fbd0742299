"""Network input encoding and the ground-truth corridor (DESIGN §3).

Input (MPT's convention): a float32 array of shape (2, H, W) (or 3 channels, see below).
- channel 0: the (inflated) map, 1.0 on free pixels and 0.0 on obstacles;
- channel 1: the context map, 0.0 everywhere except a ``context_px`` x ``context_px`` square of
  -1.0 around the start and of +1.0 around the goal. For a point in pixel (r, c) the square covers
  rows ``r - context_px // 2 .. r - context_px // 2 + context_px - 1`` (likewise columns), i.e.
  exactly ``context_px`` pixels (MPT's slicing), clipped at the map border. Where the two squares
  overlap the goal wins (it is written last); with the dataset's minimum start-goal distance of
  a quarter of the map side they never overlap in training data;
- channel 2 (models with ``in_chans == 3`` only): the coarse cost-to-go hint (cprpn.data.hint).

Ground truth: the corridor is every free pixel whose centre lies within ``halfwidth_px`` (exact
Euclidean distance) of a pixel the path touches (supercover rasterisation, the same rule that
defines a collision-free segment). By default only the 8-connected part of that set that holds the
path is kept: pixels within reach of the path but behind an obstacle form islands no planner can
use, and a connected target is what the connectivity and topological losses ask for.
"""
from __future__ import annotations

import functools

import cv2
import numpy as np

from cprpn.errors import CprpnError
from cprpn.maps.grid import as_point, point_cell

# Ground-truth corridor half-width in px (the paper's: the path dilated by 10 px at 0.05 m/px);
# the dataset build, the bench's oracle corridor and the CLI take it from here ("not given" = None).
CORRIDOR_HALFWIDTH_PX = 10.0


def _check_free(free: np.ndarray) -> np.ndarray:
    f = np.asarray(free)
    if f.ndim != 2 or f.size == 0:
        raise CprpnError(f"free map must be a non-empty 2-D array, got shape {f.shape}")
    return f.astype(bool, copy=False)


def _square(shape: tuple[int, int], p, size: int) -> tuple[slice, slice]:
    r, c = point_cell(as_point(p))
    r0, c0 = r - size // 2, c - size // 2
    h, w = shape
    return slice(max(r0, 0), max(min(r0 + size, h), 0)), slice(max(c0, 0), max(min(c0 + size, w), 0))


def context_map(shape: tuple[int, int], start, goal, context_px: int = 32) -> np.ndarray:
    """(H, W) float32 map: -1 square at the start, +1 square at the goal (goal wins on overlap)."""
    if int(context_px) < 1:
        raise CprpnError(f"context square must be at least 1 px, got {context_px}")
    ctx = np.zeros(shape, dtype=np.float32)
    ctx[_square(shape, start, int(context_px))] = -1.0
    ctx[_square(shape, goal, int(context_px))] = 1.0
    return ctx


INPUT_CHANNELS = (2, 3)  # [map, context] (the paper's) or [map, context, corridor hint]


def encode_input(free: np.ndarray, start, goal, context_px: int = 32, channels: int = 2) -> np.ndarray:
    """(channels, H, W) float32 network input: [free map (free = 1), start/goal context] and,
    with ``channels=3``, the cost-to-go hint of :mod:`cprpn.data.hint`."""
    if channels not in INPUT_CHANNELS:
        raise CprpnError(f"network input has {INPUT_CHANNELS} channels, got {channels}")
    f = _check_free(free)
    out = np.empty((channels,) + f.shape, dtype=np.float32)
    out[0] = f
    out[1] = context_map(f.shape, start, goal, context_px)
    if channels == 3:
        from cprpn.data.hint import corridor_hint

        out[2] = corridor_hint(f, start, goal)
    return out


def path_cells(path: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """(K, 2) int64 (row, col) of the pixels the polyline ``path`` touches (supercover per
    segment; repeats possible). CprpnError if the path is empty, not finite or leaves the map."""
    from cprpn.search.geometry import supercover_cells

    p = np.asarray(path, dtype=float).reshape(-1, 2)
    if len(p) == 0:
        raise CprpnError("cannot rasterise an empty path")
    if not np.isfinite(p).all():
        raise CprpnError("path has non-finite points")
    h, w = shape
    cells = [np.array([point_cell((p[0, 0], p[0, 1]))], dtype=np.int64)]
    for a, b in zip(p[:-1], p[1:]):
        cells.append(np.asarray(supercover_cells(a, b), dtype=np.int64).reshape(-1, 2))
    rc = np.concatenate(cells)
    if (rc < 0).any() or (rc[:, 0] >= h).any() or (rc[:, 1] >= w).any():
        raise CprpnError(f"path leaves the {w}x{h} map")
    return rc


def path_pixels(path: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """(H, W) bool mask of every pixel the polyline ``path`` touches (supercover per segment)."""
    rc = path_cells(path, shape)
    on = np.zeros(shape, dtype=bool)
    on[rc[:, 0], rc[:, 1]] = True
    return on


@functools.lru_cache(maxsize=8)
def disk_kernel(radius_px: float) -> np.ndarray:
    """uint8 (2k+1, 2k+1) disk: 1 where dr^2 + dc^2 <= radius^2 (k = floor(radius))."""
    k = int(np.floor(radius_px + 1e-9))
    d = np.arange(-k, k + 1)
    return ((d[:, None] ** 2 + d[None, :] ** 2) <= radius_px ** 2 + 1e-6).astype(np.uint8)


def corridor_mask(free: np.ndarray, path: np.ndarray, halfwidth_px: float | None = None,
                  connected: bool = True) -> np.ndarray:
    """(H, W) bool ground-truth corridor: free pixels within ``halfwidth_px`` of the path
    (None: :data:`CORRIDOR_HALFWIDTH_PX`).

    With ``connected`` only the 8-connected components that contain path pixels are kept.
    """
    f = _check_free(free)
    halfwidth_px = CORRIDOR_HALFWIDTH_PX if halfwidth_px is None else halfwidth_px
    if not np.isfinite(halfwidth_px) or halfwidth_px < 0:
        raise CprpnError(f"corridor half-width must be >= 0, got {halfwidth_px}")
    rc = path_cells(path, f.shape)
    # Work in the path's bounding box grown by the half-width: every corridor pixel lies inside
    # it, and so does every connection between corridor pixels, so the crop is exact.
    m = int(np.ceil(halfwidth_px)) + 1
    r0, c0 = np.maximum(rc.min(axis=0) - m, 0)
    r1, c1 = np.minimum(rc.max(axis=0) + m + 1, f.shape)
    on = np.zeros((r1 - r0, c1 - c0), dtype=np.uint8)
    on[rc[:, 0] - r0, rc[:, 1] - c0] = 1
    # Dilation by the exact disk of offsets with dr^2 + dc^2 <= halfwidth^2 marks exactly the
    # pixels whose centre lies within the half-width of a path pixel centre (same set as an
    # exact distance transform thresholded at the half-width, and several times faster).
    crop = cv2.dilate(on, disk_kernel(halfwidth_px)) & f[r0:r1, c0:c1].view(np.uint8)
    if connected:
        _, labels = cv2.connectedComponents(crop, connectivity=8)
        lut = np.zeros(int(labels.max()) + 1, dtype=np.uint8)
        lut[labels[rc[:, 0] - r0, rc[:, 1] - c0]] = 1
        lut[0] = 0
        crop = lut[labels]
    mask = np.zeros(f.shape, dtype=bool)
    mask[r0:r1, c0:c1] = crop.view(bool)
    return mask
