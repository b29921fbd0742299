"""What the network sees: the map resampled to the metres per pixel the network was trained at,
with a cap on the longer side, and the way back to the map's own pixels.

Why: the network's cost grows with the pixels it sees, and its features are tied to the obstacle
scale of its training maps. Feeding it the map at its training resolution keeps obstacles the
size it learned, and a cap on the longer side bounds time and memory on any map (a 7680² map is
seen as at most ``max_side``² pixels). The region it proposes is mapped back to full resolution
(nearest neighbour), where the region planner works on the exact free mask, so coarse vision never
makes a path collide: it can only make the region less tight, which the ladder repairs.

Conventions: factor ``k`` >= 1 (maps coarser than the network's resolution are not upsampled);
network pixel j covers map pixels [j·k − 0.5, (j+1)·k − 0.5]; a network pixel is free when at
least half of the map pixels under it are (area average). The *strict* view (``min_share`` =
STRICT_SHARE) keeps only pixels whose whole map area is free: a walk through it is a walk at map
resolution, so the region rule judges connectivity there first (walls thinner than the factor
vanish from the ordinary view).
"""
from __future__ import annotations

import math

import cv2
import numpy as np


def network_factor(shape: tuple[int, int], map_resolution_m: float | None,
                   net_resolution_m: float | None, max_side: int | None = None) -> float:
    """Downsampling factor k >= 1 from map to network pixels.

    ``map_resolution_m`` None (a bare mask) means "already at the network's resolution".
    """
    k = 1.0
    if map_resolution_m and net_resolution_m:
        k = max(1.0, float(net_resolution_m) / float(map_resolution_m))
    if max_side:
        k = max(k, max(shape) / float(max_side))
    return k


def network_shape(shape: tuple[int, int], k: float) -> tuple[int, int]:
    """(h, w) of the network's view for downsampling factor ``k``."""
    h, w = shape
    if k <= 1.0:
        return int(h), int(w)
    return max(1, int(round(h / k))), max(1, int(round(w / k)))


VIEW_SHARE = 0.5  # the ordinary view: a pixel is free when at least half the map under it is


def free_share(mask: np.ndarray, out_shape: tuple[int, int]) -> np.ndarray:
    """uint8 (h, w): the share of each view pixel's map area that ``mask`` covers, 0-255 (area
    average). One pass serves every threshold of it (the ordinary and the strict view).

    Works on uint8 (one byte per map pixel), so a 7680² map costs 59 MB, not a float copy.
    """
    h, w = out_shape
    src = np.ascontiguousarray(mask, dtype=bool).view(np.uint8) * np.uint8(255)
    if src.shape == (h, w):
        return src
    return cv2.resize(src, (w, h), interpolation=cv2.INTER_AREA)


def share_at_least(share: np.ndarray, min_share: float) -> np.ndarray:
    """Bool view pixels of a :func:`free_share` map covered at least ``min_share``."""
    return share >= math.ceil(255 * min_share)


def downsample_mask(mask: np.ndarray, out_shape: tuple[int, int], min_share: float = VIEW_SHARE) -> np.ndarray:
    """Bool (h, w) view of a bool mask: a pixel is set when >= ``min_share`` of the area under it is."""
    if mask.shape == tuple(out_shape):
        return np.ascontiguousarray(mask, dtype=bool)
    return share_at_least(free_share(mask, out_shape), min_share)


STRICT_SHARE = 1.0  # the strict view: a pixel is free only when all the map under it is


def downsample_target(mask: np.ndarray, out_shape: tuple[int, int], free_low: np.ndarray) -> np.ndarray:
    """Corridor target at network resolution: any corridor pixel under a network pixel counts
    (so a thin corridor stays connected), restricted to the network's free pixels."""
    h, w = out_shape
    if mask.shape == (h, w):
        return np.ascontiguousarray(mask, dtype=bool)
    src = np.ascontiguousarray(mask, dtype=bool).view(np.uint8) * np.uint8(255)
    area = cv2.resize(src, (w, h), interpolation=cv2.INTER_AREA)
    return (area >= 64) & free_low  # at least a quarter of the cell is corridor


def to_network_point(p, shape: tuple[int, int], out_shape: tuple[int, int]) -> tuple[float, float]:
    """(x, y) in map pixels -> (x, y) in network pixels (pixel-centre convention)."""
    (h, w), (hh, ww) = shape, out_shape
    kx, ky = w / ww, h / hh
    x, y = float(p[0]), float(p[1])
    return (min(max((x + 0.5) / kx - 0.5, 0.0), ww - 1.0), min(max((y + 0.5) / ky - 0.5, 0.0), hh - 1.0))


def upsample_mask(mask: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Bool mask at network resolution -> map resolution (nearest neighbour)."""
    if mask.shape == tuple(shape):
        return mask
    h, w = shape
    return cv2.resize(mask.view(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST).astype(bool)


def upsample_prob(prob: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Probability at network resolution -> map resolution (bilinear), for pictures."""
    if prob.shape == tuple(shape):
        return prob
    h, w = shape
    return cv2.resize(prob.astype(np.float32), (w, h), interpolation=cv2.INTER_LINEAR)
