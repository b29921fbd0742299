"""MPT's token geometry and anchor labels at cprpn's 0.1 m/px network view.

Why one module: MPT's labels (positive anchors near the path, 2:1 negatives), its mask (a union
of patch squares at positive tokens) and UNet-RRT*'s training target (the same squares around the
same anchors) all hang on the patch grid, so the grid is defined once, here.

MPT works on 480² maps at 0.05 m/px: token stride 20 px, patches (receptive fields) of 32 px,
token k covering pixels [20k − 12, 20k + 20). cprpn's networks see maps at ~0.1 m/px (240² for a
480² forest), so every length is halved: stride 10 px, 16 px patches, token k covers
[10k − 6, 10k + 10) — the same metric footprint on the ground and the same 24 × 24 tokens.
Lengths in metres become: positive radius 1.12 m = 11.2 px, path resampling 0.4 m = 4 px.
"""
from __future__ import annotations

import math

import numpy as np

# MPT stem at the 0.1 m view, as (kernel, stride, padding) per layer: conv, max-pool, conv, conv.
# Stride 1·2·1·5 = 10 px, receptive field 1 + 2 + 1·2 + 2·2 + 4·2 = 16 px (MPT: 20 px and 32 px).
STEM_LAYERS: tuple[tuple[int, int, int], ...] = ((3, 1, 0), (2, 2, 0), (3, 1, 0), (5, 5, 3))
STRIDE_PX = 10
PATCH_PX = 16
PATCH_START_PX = -6          # token k covers pixels [10k - 6, 10k + 10) along each axis
POSITIVE_RADIUS_PX = 11.2    # MPT: 0.7 x 32 px x 0.05 m = 1.12 m; at 0.1 m/px
PATH_SPACING_PX = 4.0        # MPT labels use the path resampled every ~0.4 m
NEGATIVE_RATIO = 2           # negatives per positive anchor (MPT's train.py loader)


def token_grid(h: int, w: int) -> tuple[int, int]:
    """(rows, cols) of tokens the stem makes from an (h, w) input."""
    def out(n: int) -> int:
        for k, s, p in STEM_LAYERS:
            n = (n + 2 * p - k) // s + 1
        return n
    gh, gw = out(int(h)), out(int(w))
    if gh < 1 or gw < 1:
        raise ValueError(f"input {h}x{w} is too small for MPT's patch stem")
    return gh, gw


def token_centres(grid: tuple[int, int]) -> np.ndarray:
    """(rows·cols, 2) float (x, y) pixel centres of the tokens' patches, row-major."""
    gh, gw = grid
    c = PATCH_START_PX + (PATCH_PX - 1) / 2.0  # centre of pixels [start, start + 16) -> 1.5
    ys, xs = np.meshgrid(np.arange(gh) * STRIDE_PX + c, np.arange(gw) * STRIDE_PX + c, indexing="ij")
    return np.stack([xs.ravel(), ys.ravel()], axis=1)


def resample_path(path: np.ndarray, spacing: float = PATH_SPACING_PX) -> np.ndarray:
    """Points evenly spread along the polyline, at most ``spacing`` apart, ends included
    (MPT's ``path_interpolated``)."""
    p = np.asarray(path, dtype=float).reshape(-1, 2)
    if len(p) < 2:
        return p.copy()
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    n = max(2, math.ceil(arc[-1] / spacing) + 1)
    t = np.linspace(0.0, arc[-1], n)
    return np.stack([np.interp(t, arc, p[:, 0]), np.interp(t, arc, p[:, 1])], axis=1)


def positive_tokens(path: np.ndarray, grid: tuple[int, int],
                    radius: float = POSITIVE_RADIUS_PX) -> np.ndarray:
    """(rows, cols) bool: tokens whose centre lies within ``radius`` of a resampled path point."""
    pts = resample_path(path)
    centres = token_centres(grid)
    near = np.zeros(len(centres), dtype=bool)
    for chunk in np.array_split(pts, max(1, len(pts) // 256)):  # bounded (N, 256) distance blocks
        d2 = ((centres[:, None, :] - chunk[None, :, :]) ** 2).sum(-1)
        near |= (d2 <= radius * radius).any(axis=1)
    return near.reshape(grid)


def sample_negatives(positive: np.ndarray, rng: np.random.Generator,
                     ratio: int = NEGATIVE_RATIO) -> np.ndarray:
    """Bool mask of negative anchors: min(remaining, ratio x positives) tokens drawn uniformly
    without replacement from the non-positive ones."""
    rest = np.flatnonzero(~positive.ravel())
    n = min(len(rest), ratio * int(positive.sum()))
    neg = np.zeros(positive.size, dtype=bool)
    neg[rng.choice(rest, size=n, replace=False)] = True
    return neg.reshape(positive.shape)


def patch_mask(tokens: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """(h, w) bool union of the patch squares of the set tokens, clipped to the view."""
    h, w = shape
    out = np.zeros((h, w), dtype=bool)
    for r, c in np.argwhere(tokens):
        r0, c0 = r * STRIDE_PX + PATCH_START_PX, c * STRIDE_PX + PATCH_START_PX
        out[max(r0, 0):max(min(r0 + PATCH_PX, h), 0), max(c0, 0):max(min(c0 + PATCH_PX, w), 0)] = True
    return out


def patch_target(path: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """UNet-RRT*'s target: the patch squares of MPT's positive anchors for ``path``."""
    grid = token_grid(*shape)
    return patch_mask(positive_tokens(path, grid), shape)
