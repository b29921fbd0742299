"""Footprint collision on the pixel grid: conservative per-heading-bin maps for search, and an
exact per-pose check for validation.

Rule (DESIGN §2, issue 20): pixel (r, c) is the closed square [c − 0.5, c + 0.5] ×
[r − 0.5, r + 0.5]; a pose collides when its footprint overlaps (touching counts) any occupied
pixel, and everything outside the map is occupied.

Two independent implementations, on purpose (they share only :class:`Footprint` and
:func:`step_px`):

- :func:`footprint_kernels` / :func:`pose_valid_maps` answer "is every pose whose reference point
  lies in pixel (r, c) and whose heading lies in bin b collision-free?" with one erosion of the
  free map per bin. They are conservative (may reject a free pose, never accept a colliding one),
  which is what a search over (cell, bin) states needs.
- :func:`pose_collides` / :func:`first_collision` are the validator's exact check of one
  continuous pose (disk: distance to each nearby pixel square; rectangle: separating axes of the
  polygon against each nearby pixel square).
"""
from __future__ import annotations

import math
from functools import lru_cache

import numba as nb
import numpy as np

from cprpn.errors import ConfigError
from cprpn.kinematics.robot import Footprint, step_px
from cprpn.kinematics.space import TWO_PI, heading_bin
from cprpn.search.cancel import NO_FLAG, flag_set, raise_if_set

KERNEL_SLACK = 1e-6  # px added to every kernel test: float noise can only grow a kernel
ROTATION_MARGIN = 0.01  # px: largest shift of a footprint point between two sampled bin headings
EXACT_EPS = 1e-9  # px: the exact check counts near-touches as touches (as search/geometry)


# --------------------------------------------------------------------------- pixels
# (heading bins: cprpn.kinematics.space.heading_bin / bin_heading, the rule the search kernels use)
@nb.njit(cache=True)
def pixel_of(v: float) -> int:
    """Index of the pixel whose closed square holds coordinate ``v`` (pixel centres at integers;
    a point on a shared edge goes to the higher pixel, and either answer is valid)."""
    return int(math.floor(v + 0.5))


@nb.njit(cache=True)
def lookup_valid(valid: np.ndarray, x: float, y: float, theta: float) -> bool:
    """``valid[bin, row, col]`` for the continuous pose (x, y, θ); False off the map. ``valid``
    is a full-map (n_bins, H, W) array from :func:`pose_valid_maps`."""
    n, h, w = valid.shape
    r, c = pixel_of(y), pixel_of(x)
    if r < 0 or r >= h or c < 0 or c >= w:
        return False
    return valid[heading_bin(theta, n), r, c]


# --------------------------------------------------------------------------- conservative maps
def footprint_kernels(footprint: Footprint, resolution_m: float, n_bins: int, *,
                      reach_px: float = 0.0, heading_reach: float = 0.0) -> list[np.ndarray]:
    """Per heading bin, a bool (2h + 1, 2h + 1) kernel centred on the reference pixel:
    ``kernel[h + dr, h + dc]`` is True when pixel (r + dr, c + dc) may be overlapped by the
    footprint of some pose with reference point in pixel (r, c) and heading in the bin.

    Why it never misses: a reference point anywhere in its closed pixel square moves the
    footprint by at most ±0.5 px per axis, so the footprint (at the origin) is tested against a
    closed 2 × 2 square around each candidate pixel instead of the pixel itself; the bin's heading
    range is covered by sampled headings, each rectangle grown by the farthest any of its points
    can rotate before the next sample (``ROTATION_MARGIN``). All kernels share one size.

    ``reach_px`` / ``heading_reach`` (rad) widen what each cell covers: reference points up to
    ``reach_px`` outside the pixel and headings up to ``heading_reach`` outside the bin. A search
    that samples a motion every s px of travel and at most Δθ of turn, with ``reach_px = s/2``
    and ``heading_reach = Δθ/2``, then certifies the whole continuous motion, not only its
    samples (each point of it is that close to one of the two samples around it).
    """
    _check_resolution(resolution_m)
    if not isinstance(footprint, Footprint):
        raise ConfigError(f"footprint must be a Footprint, got {type(footprint).__name__}")
    if int(n_bins) != n_bins or n_bins < 1:
        raise ConfigError(f"n_bins must be a positive integer, got {n_bins!r}")
    for name, v in (("reach_px", reach_px), ("heading_reach", heading_reach)):
        if not (math.isfinite(v) and v >= 0):
            raise ConfigError(f"{name} must be a number >= 0, got {v!r}")
    return list(_kernels(footprint, float(resolution_m), int(n_bins), float(reach_px),
                         float(heading_reach)))


@lru_cache(maxsize=32)
def _kernels(footprint: Footprint, resolution_m: float, n_bins: int, reach_px: float,
             heading_reach: float) -> tuple[np.ndarray, ...]:
    rho = footprint.circumscribed_radius_m / resolution_m
    sq = 1.0 + reach_px  # half side of the square of pixel and reference positions, about a cell
    h = int(math.ceil(rho + ROTATION_MARGIN + sq + KERNEL_SLACK))
    d = np.arange(-h, h + 1, dtype=float)
    dc, dr = np.meshgrid(d, d)  # (2h+1, 2h+1): column and row offsets of each kernel cell
    if footprint.kind == "disk":
        gap_c = np.maximum(np.abs(dc) - sq, 0.0)  # distance from the origin to the square
        gap_r = np.maximum(np.abs(dr) - sq, 0.0)
        k = gap_c ** 2 + gap_r ** 2 <= (rho + KERNEL_SLACK) ** 2
        k.flags.writeable = False
        return (k,) * n_bins
    width = TWO_PI / n_bins
    span = width + 2.0 * heading_reach + 2e-9  # headings one kernel covers
    n_samples = max(2, math.ceil(rho * span / (2.0 * ROTATION_MARGIN)))
    half_l = footprint.length_m / 2 / resolution_m + ROTATION_MARGIN
    half_w = footprint.width_m / 2 / resolution_m + ROTATION_MARGIN
    offset = footprint.offset_m / resolution_m
    out = []
    for b in range(n_bins):
        lo = b * width - 0.5 * (span - 2e-9) - 1e-9
        k = np.zeros(dc.shape, dtype=bool)
        for theta in lo + span * np.arange(n_samples + 1) / n_samples:
            ux, uy = step_px(theta)
            nx, ny = step_px(theta + 0.5 * math.pi)
            ox, oy = dc - offset * ux, dr - offset * uy  # from the rectangle's centre
            apart = (
                (np.abs(ox) > sq + half_l * abs(ux) + half_w * abs(nx) + KERNEL_SLACK)
                | (np.abs(oy) > sq + half_l * abs(uy) + half_w * abs(ny) + KERNEL_SLACK)
                | (np.abs(ox * ux + oy * uy) > half_l + sq * (abs(ux) + abs(uy)) + KERNEL_SLACK)
                | (np.abs(ox * nx + oy * ny) > half_w + sq * (abs(nx) + abs(ny)) + KERNEL_SLACK)
            )
            k |= ~apart
        k.flags.writeable = False
        out.append(k)
    return tuple(out)


@lru_cache(maxsize=32)
def _kernel_runs(footprint: Footprint, resolution_m: float, n_bins: int, reach_px: float,
                 heading_reach: float) -> tuple[tuple, ...]:
    """Each bin's kernel as horizontal runs (kernel row i, first column s, length l)."""
    out = []
    for k in _kernels(footprint, resolution_m, n_bins, reach_px, heading_reach):
        runs = []
        for i, row in enumerate(k):
            edges = np.diff(np.concatenate([[0], row.astype(np.int8), [0]]))
            runs += [(i, int(a), int(b - a)) for a, b in zip(np.flatnonzero(edges == 1),
                                                             np.flatnonzero(edges == -1))]
        out.append(tuple(runs))
    return tuple(out)


def pose_valid_maps(free: np.ndarray, footprint: Footprint, resolution_m: float, n_bins: int,
                    window: tuple[int, int, int, int] | None = None, *, reach_px: float = 0.0,
                    heading_reach: float = 0.0) -> np.ndarray:
    """Bool (n_bins, H, W), C-contiguous: ``valid[b, r, c]`` is True when every pose with
    reference point in pixel (r, c) and heading in bin b is collision-free (conservative; off the
    map counts as occupied). With ``window = (r0, r1, c0, c1)`` (half-open, inside the map) only
    that block is computed: shape (n_bins, r1 − r0, c1 − c0), still against the whole map.
    ``reach_px`` / ``heading_reach``: as :func:`footprint_kernels`.

    Each bin is the erosion of the free map by its kernel (border = occupied), computed as the
    AND of shifted horizontal-run erosions, one per kernel row: the same result as
    ``cv2.erode`` (tested) in about half its time, since every run-length erosion is shared by
    all bins.
    """
    free = np.asarray(free)
    if free.ndim != 2:
        raise ConfigError(f"free must be a 2-D map, got shape {free.shape}")
    kernels = footprint_kernels(footprint, resolution_m, n_bins, reach_px=reach_px,
                                heading_reach=heading_reach)
    n_bins = len(kernels)
    runs = _kernel_runs(footprint, float(resolution_m), n_bins, float(reach_px),
                        float(heading_reach))
    h = kernels[0].shape[0] // 2
    height, width = free.shape
    r0, r1, c0, c1 = (0, height, 0, width) if window is None else (int(v) for v in window)
    if not (0 <= r0 < r1 <= height and 0 <= c0 < c1 <= width):
        raise ConfigError(f"window {window} is not a non-empty block of the {height}x{width} map")
    bh, bw = r1 - r0, c1 - c0
    # the block plus h pixels of context on each side, off-map context left occupied (0)
    src = np.zeros((bh + 2 * h, bw + 2 * h), dtype=bool)
    sr0, sr1, sc0, sc1 = max(r0 - h, 0), min(r1 + h, height), max(c0 - h, 0), min(c1 + h, width)
    src[sr0 - (r0 - h):sr1 - (r0 - h), sc0 - (c0 - h):sc1 - (c0 - h)] = free[sr0:sr1, sc0:sc1] != 0
    # run[l][r, c]: pixels c .. c + l - 1 of row r are all free (False where the run leaves src)
    run = [src, src]
    for length in range(2, 2 * h + 2):
        e = np.zeros_like(src)
        np.logical_and(run[-1][:, :1 - length], src[:, length - 1:], out=e[:, :1 - length])
        run.append(e)
    out = np.empty((n_bins, bh, bw), dtype=bool)
    done: dict[tuple, int] = {}  # a kernel already computed for another bin (a disk has one)
    for b, bin_runs in enumerate(runs):
        if bin_runs in done:
            out[b] = out[done[bin_runs]]
            continue
        done[bin_runs] = b
        if not bin_runs:  # empty kernel: nothing can collide
            out[b] = True
        for j, (i, s, length) in enumerate(bin_runs):
            part = run[length][i:i + bh, s:s + bw]
            if j == 0:
                out[b] = part
            else:
                np.logical_and(out[b], part, out=out[b])
    return out


# --------------------------------------------------------------------------- lazy lookups
def kernel_run_table(footprint: Footprint, resolution_m: float, n_bins: int, *, reach_px: float = 0.0,
                     heading_reach: float = 0.0) -> tuple[np.ndarray, np.ndarray, int]:
    """The kernels of :func:`footprint_kernels` as arrays for compiled lookups: ``offsets``
    (n_bins + 1,) into ``runs`` (N, 3) rows (kernel row, first kernel column, length), and the
    kernel half-size h. Bin b's runs are ``runs[offsets[b]:offsets[b + 1]]``."""
    kernels = footprint_kernels(footprint, resolution_m, n_bins, reach_px=reach_px,
                                heading_reach=heading_reach)
    per_bin = _kernel_runs(footprint, float(resolution_m), int(n_bins), float(reach_px), float(heading_reach))
    offsets = np.zeros(len(per_bin) + 1, np.int64)
    offsets[1:] = np.cumsum([len(r) for r in per_bin])
    runs = np.array([run for r in per_bin for run in r], np.int64).reshape(-1, 3)
    return offsets, runs, kernels[0].shape[0] // 2


def free_run_lengths(free: np.ndarray, cancel: np.ndarray = NO_FLAG) -> np.ndarray:
    """int32 (H, W): how many free pixels start at (r, c) going right, 0 on an occupied pixel.
    A kernel run of length l fits at (r, c) exactly when this is >= l: one lookup per kernel row
    answers what :func:`pose_valid_maps` computes with one erosion per row, for one cell only.
    ``cancel``: a deadline's flag (:mod:`cprpn.search.cancel`), polled per row (O(map) work)."""
    out = _run_lengths(np.ascontiguousarray(free, dtype=bool), cancel)
    raise_if_set(cancel, "the footprint's run lengths")
    return out


@nb.njit(cache=True, nogil=True)
def _run_lengths(free, cancel):
    h, w = free.shape
    out = np.zeros((h, w), np.int32)
    for r in range(h):
        if flag_set(cancel):
            break
        n = 0
        for c in range(w - 1, -1, -1):
            n = n + 1 if free[r, c] else 0
            out[r, c] = n
    return out


MEMO_SHIFT = 3  # the lazy validity memo is kept in tiles of MEMO_TILE x MEMO_TILE pixels x bins
MEMO_TILE, MEMO_MASK = 1 << MEMO_SHIFT, (1 << MEMO_SHIFT) - 1
MEMO_START_TILES = 256  # tiles a new memo has room for (it grows with the search: grow_memo)


def new_memo(height: int, width: int, n_bins: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """An empty lazy validity memo for an (H, W) map: (tile index (H/T, W/T) int32, 0: no tile,
    else tile + 1; tile pool (P, T, T, n_bins) int8; [tiles used]). Why tiles: a search visits a
    small share of the map, and a map-sized (H, W, n_bins) memo is 10 GB of address space at
    12000² — memory must follow the cells the search touches, not the map."""
    t = MEMO_TILE
    index = np.zeros((-(-height // t), -(-width // t)), np.int32)
    pool = np.zeros((min(MEMO_START_TILES, index.size), t, t, n_bins), np.int8)
    return index, pool, np.zeros(1, np.int64)


def grow_memo(memo: tuple[np.ndarray, np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``memo`` with twice the tile pool when more than half of it is used (else itself): the
    search calls it between chunks; a full pool only stops remembering, never answers wrong."""
    index, pool, used = memo
    if used[0] * 2 <= pool.shape[0] or pool.shape[0] >= index.size:
        return memo
    bigger = np.zeros((min(2 * pool.shape[0], index.size), *pool.shape[1:]), np.int8)
    bigger[:pool.shape[0]] = pool
    return index, bigger, used


def memo_bytes(memo: tuple[np.ndarray, np.ndarray, np.ndarray]) -> int:
    """Bytes the memo's arrays hold (address space; pages are mapped when written)."""
    return sum(int(a.nbytes) for a in memo)


@nb.njit(cache=True, inline="always")
def memo_get(index, pool, r, c, b):
    """The memo's entry for (r, c, b): 0 unknown, 1 valid, 2 not."""
    t = index[r >> MEMO_SHIFT, c >> MEMO_SHIFT]
    if t == 0:
        return 0
    return pool[t - 1, r & MEMO_MASK, c & MEMO_MASK, b]


@nb.njit(cache=True)
def lazy_valid(index: np.ndarray, pool: np.ndarray, used: np.ndarray, runlen: np.ndarray, offsets: np.ndarray,
               runs: np.ndarray, kh: int, r: int, c: int, b: int) -> bool:
    """``pose_valid_maps(...)[b, r, c]`` computed on first use and remembered in the tiled memo
    (:func:`new_memo`; a tile is taken from the pool when its first cell is decided, nothing is
    remembered once the pool is full). Why lazy: a search visits a small share of all (cell,
    bin) states, and at 1920² the full maps are 265 MB computed in seconds."""
    t = index[r >> MEMO_SHIFT, c >> MEMO_SHIFT]
    if t != 0:
        m = pool[t - 1, r & MEMO_MASK, c & MEMO_MASK, b]
        if m != 0:
            return m == 1
    ok = _kernel_fits(runlen, offsets, runs, kh, r, c, b)
    if t == 0 and used[0] < pool.shape[0]:
        used[0] += 1
        t = used[0]
        index[r >> MEMO_SHIFT, c >> MEMO_SHIFT] = t
    if t != 0:
        pool[t - 1, r & MEMO_MASK, c & MEMO_MASK, b] = 1 if ok else 2
    return ok


@nb.njit(cache=True, inline="always")
def _kernel_fits(runlen, offsets, runs, kh, r, c, b):
    """Whether bin b's kernel, centred on pixel (r, c), covers free pixels only: one run-length
    lookup per kernel run (off the map counts as occupied)."""
    height, width = runlen.shape
    for j in range(offsets[b], offsets[b + 1]):
        rr = r + runs[j, 0] - kh
        cc = c + runs[j, 1] - kh
        if rr < 0 or rr >= height or cc < 0 or cc >= width or runlen[rr, cc] < runs[j, 2]:
            return False
    return True


@nb.njit(cache=True, nogil=True)
def any_heading_valid(runlen: np.ndarray, offsets: np.ndarray, runs: np.ndarray, kh: int,
                      inside: np.ndarray | None, cancel: np.ndarray) -> np.ndarray:
    """Bool (H, W): ``pose_valid_maps(...).any(0)`` — pixels where the reference point fits at
    some heading bin — without the (n_bins, H, W) maps (a pixel stops at its first valid bin,
    a bin at its first blocked run); with ``inside`` (bool (H, W); None: everywhere) only there,
    False elsewhere.
    Why: the C-space's projection on the plane is the 2-D heuristic's map for a kinematic
    search (a much tighter bound than the inscribed disk, and still a lower bound, since the
    search moves only through such pixels); a corridor's search needs it in the corridor only.
    ``cancel``: polled per row; the caller raises when it stopped the projection."""
    height, width = runlen.shape
    n_bins = offsets.shape[0] - 1
    out = np.zeros((height, width), np.bool_)
    for r in range(height):
        if flag_set(cancel):
            break
        for c in range(width):
            if runlen[r, c] == 0:
                continue
            if inside is not None and not inside[r, c]:
                continue
            for b in range(n_bins):
                if _kernel_fits(runlen, offsets, runs, kh, r, c, b):
                    out[r, c] = True
                    break
    return out


def cspace_projection(free: np.ndarray, footprint: Footprint, resolution_m: float, n_bins: int,
                      keep=(), keep_radius_px: float = 0.0, runlen: np.ndarray | None = None,
                      inside: np.ndarray | None = None, cancel: np.ndarray = NO_FLAG) -> np.ndarray:
    """Bool (H, W): the pixels where the footprint's reference point fits at some heading bin
    (:func:`any_heading_valid` over ``n_bins`` bins; only ``inside`` when given), plus the free
    pixels within ``keep_radius_px`` of each (x, y) in ``keep`` (a start or goal that only an
    exact check admits). A kinematic planner's 2-D picture of where it can go: its heuristic's
    map, and the map a point-robot network proposes a corridor on for it. ``cancel``: a
    deadline's flag; Interrupted when it stopped the projection."""
    free = np.ascontiguousarray(free, dtype=bool)
    runlen = free_run_lengths(free, cancel) if runlen is None else runlen
    offsets, runs, kh = kernel_run_table(footprint, resolution_m, n_bins)
    mask = None if inside is None else np.ascontiguousarray(inside, dtype=bool)
    out = any_heading_valid(runlen, offsets, runs, int(kh), mask, cancel)
    raise_if_set(cancel, "the C-space projection")
    add_disks(out, free, keep, keep_radius_px)
    return out


@nb.njit(cache=True, nogil=True)
def _blocks_free(free, k, cancel):
    h, w = free.shape
    hk, wk = -(-h // k), -(-w // k)
    out = np.zeros((hk, wk), np.bool_)
    for i in range(hk):
        if flag_set(cancel):
            break
        for j in range(wk):
            ok = (i + 1) * k <= h and (j + 1) * k <= w  # a block over the edge holds off-map pixels
            r = i * k
            while ok and r < (i + 1) * k:
                for c in range(j * k, (j + 1) * k):
                    if not free[r, c]:
                        ok = False
                        break
                r += 1
            out[i, j] = ok
    return out


@nb.njit(cache=True, nogil=True)
def _expand_blocks(blocks, k, free, cancel):
    h, w = free.shape
    out = np.zeros((h, w), np.bool_)
    for r in range(h):
        if flag_set(cancel):
            break
        for c in range(w):
            out[r, c] = blocks[r // k, c // k] and free[r, c]
    return out


def block_projection(free: np.ndarray, footprint: Footprint, resolution_m: float, n_bins: int, k: int,
                     cancel: np.ndarray = NO_FLAG) -> np.ndarray:
    """:func:`cspace_projection` on blocks of ``k`` x ``k`` pixels (a block free when all its
    pixels are, off-map pixels occupied) drawn back on the map's pixels (∩ ``free``): a coarse
    C-space picture at 1/k² of the cost. Every O(map) pass polls ``cancel``."""
    free = np.ascontiguousarray(free, dtype=bool)
    blocks = _blocks_free(free, int(k), cancel)
    raise_if_set(cancel, "the C-space view's blocks")
    proj = cspace_projection(blocks, footprint, resolution_m * k, n_bins, cancel=cancel)
    out = _expand_blocks(proj, int(k), free, cancel)
    raise_if_set(cancel, "the C-space view")
    return out


def add_disks(mask: np.ndarray, free: np.ndarray, centres, radius_px: float) -> None:
    """Set, in place, the free pixels of ``mask`` within ``radius_px`` of each (x, y) centre."""
    h, w = mask.shape
    g = int(math.ceil(radius_px))
    for x, y in centres:
        r0, r1 = max(int(y) - g - 1, 0), min(int(y) + g + 2, h)
        c0, c1 = max(int(x) - g - 1, 0), min(int(x) + g + 2, w)
        yy, xx = np.ogrid[r0:r1, c0:c1]
        mask[r0:r1, c0:c1] |= ((xx - x) ** 2 + (yy - y) ** 2 <= radius_px ** 2) & free[r0:r1, c0:c1]


@nb.njit(cache=True)
def grown_footprint_hits(free: np.ndarray, shape: np.ndarray, x: float, y: float, theta: float,
                         margin: float) -> bool:
    """Whether the footprint at pose (x, y, θ), grown by ``margin`` px on every side, overlaps an
    occupied pixel square (or leaves the map). ``shape`` = [kind (0 disk, 1 rectangle), radius or
    half length, half width, offset, ...] in pixels (:func:`footprint_shape_px`). The grown rectangle holds every point within
    ``margin`` of the footprint, so a check of one pose with the margin a motion's travel can
    reach certifies the whole motion: the search's exact check where the conservative maps are
    too coarse (next to a tight start or goal)."""
    if shape[0] < 0.5:
        rad = shape[1] + margin
        for r in range(int(math.ceil(y - rad - 0.5 - EXACT_EPS)), int(math.floor(y + rad + 0.5 + EXACT_EPS)) + 1):
            gy = max(abs(y - r) - 0.5, 0.0)
            for c in range(int(math.ceil(x - rad - 0.5 - EXACT_EPS)), int(math.floor(x + rad + 0.5 + EXACT_EPS)) + 1):
                gx = max(abs(x - c) - 0.5, 0.0)
                if gx * gx + gy * gy <= (rad + EXACT_EPS) ** 2 and _occupied(free, r, c):
                    return True
        return False
    hl, hw = shape[1] + margin, shape[2] + margin
    ux, uy = math.cos(theta), -math.sin(theta)   # along the heading (pixels)
    nx, ny = -uy, ux                             # across it
    cx, cy = x + shape[3] * ux, y + shape[3] * uy
    ex = hl * abs(ux) + hw * abs(nx)             # half extents of the bounding box
    ey = hl * abs(uy) + hw * abs(ny)
    half = 0.5 * (abs(ux) + abs(uy))             # a pixel square's half extent along u (and n)
    for r in range(int(math.ceil(cy - ey - 0.5 - EXACT_EPS)), int(math.floor(cy + ey + 0.5 + EXACT_EPS)) + 1):
        for c in range(int(math.ceil(cx - ex - 0.5 - EXACT_EPS)), int(math.floor(cx + ex + 0.5 + EXACT_EPS)) + 1):
            if not _occupied(free, r, c):
                continue
            du, dn = (c - cx) * ux + (r - cy) * uy, (c - cx) * nx + (r - cy) * ny
            if abs(du) <= hl + half + EXACT_EPS and abs(dn) <= hw + half + EXACT_EPS:
                return True
    return False


def footprint_shape_px(footprint: Footprint, resolution_m: float) -> np.ndarray:
    """The ``shape`` array of :func:`grown_footprint_hits`, with the circumscribed radius (how far
    a footprint point lies from the reference point at most) appended: [kind, a, b, offset, rho]."""
    rho = footprint.circumscribed_radius_m / resolution_m
    if footprint.kind == "disk":
        return np.array([0.0, footprint.radius_m / resolution_m, 0.0, 0.0, rho])
    return np.array([1.0, footprint.length_m / 2 / resolution_m, footprint.width_m / 2 / resolution_m,
                     footprint.offset_m / resolution_m, rho])


# --------------------------------------------------------------------------- exact check
def pose_collides(free: np.ndarray, footprint: Footprint, resolution_m: float,
                  x: float, y: float, theta: float) -> bool:
    """Exact check of one pose (pixel coordinates, issue-20 heading): True when the footprint
    overlaps an occupied pixel square or leaves the map."""
    return first_collision(free, footprint, resolution_m, [x], [y], [theta]) == 0


def first_collision(free: np.ndarray, footprint: Footprint, resolution_m: float,
                    xs, ys, thetas) -> int:
    """Index of the first of the poses (xs[i], ys[i], thetas[i]) that collides (exact check,
    as :func:`pose_collides`), -1 when none does: the validator checks every sample in one call."""
    _check_resolution(resolution_m)
    if not isinstance(footprint, Footprint):
        raise ConfigError(f"footprint must be a Footprint, got {type(footprint).__name__}")
    free = np.ascontiguousarray(free, dtype=bool)
    xs, ys, thetas = (np.asarray(v, dtype=float).ravel() for v in (xs, ys, thetas))
    if footprint.kind == "disk":
        return int(_first_disk_hit(free, xs, ys, footprint.radius_m / resolution_m))
    corners = footprint.polygon_px(xs, ys, thetas, resolution_m)  # (N, 4, 2)
    return int(_first_polygon_hit(free, np.ascontiguousarray(corners)))


@nb.njit(cache=True)
def _occupied(free: np.ndarray, r: int, c: int) -> bool:
    return r < 0 or c < 0 or r >= free.shape[0] or c >= free.shape[1] or not free[r, c]


@nb.njit(cache=True)
def _first_disk_hit(free: np.ndarray, xs: np.ndarray, ys: np.ndarray, radius: float) -> int:
    """First disk (centre xs[i], ys[i]) whose closest point of some occupied pixel square lies
    within ``radius``."""
    lim = (radius + EXACT_EPS) ** 2
    for i in range(xs.shape[0]):
        x, y = xs[i], ys[i]
        for r in range(int(math.ceil(y - radius - 0.5 - EXACT_EPS)),
                       int(math.floor(y + radius + 0.5 + EXACT_EPS)) + 1):
            gy = max(abs(y - r) - 0.5, 0.0)
            for c in range(int(math.ceil(x - radius - 0.5 - EXACT_EPS)),
                           int(math.floor(x + radius + 0.5 + EXACT_EPS)) + 1):
                gx = max(abs(x - c) - 0.5, 0.0)
                if gx * gx + gy * gy <= lim and _occupied(free, r, c):
                    return i
    return -1


@nb.njit(cache=True)
def _first_polygon_hit(free: np.ndarray, corners: np.ndarray) -> int:
    """First convex 4-gon (corners[i], in order) overlapping an occupied closed pixel square.

    Separating axes: the pixel rows/columns come from the polygon's bounding box (the x and y
    axes), then each occupied candidate is tested on the normals of the polygon's two edge
    directions; no separating axis means overlap.
    """
    for i in range(corners.shape[0]):
        p = corners[i]
        xmin, xmax = p[:, 0].min(), p[:, 0].max()
        ymin, ymax = p[:, 1].min(), p[:, 1].max()
        # the two edge normals of a rectangle, and the polygon's extent along each
        ax = np.empty((2, 2))
        lo = np.empty(2)
        hi = np.empty(2)
        for e in range(2):
            ex, ey = p[e + 1, 0] - p[e, 0], p[e + 1, 1] - p[e, 1]
            norm = math.hypot(ex, ey)
            ax[e, 0], ax[e, 1] = -ey / norm, ex / norm
            proj = p[:, 0] * ax[e, 0] + p[:, 1] * ax[e, 1]
            lo[e], hi[e] = proj.min(), proj.max()
        for r in range(int(math.ceil(ymin - 0.5 - EXACT_EPS)),
                       int(math.floor(ymax + 0.5 + EXACT_EPS)) + 1):
            for c in range(int(math.ceil(xmin - 0.5 - EXACT_EPS)),
                           int(math.floor(xmax + 0.5 + EXACT_EPS)) + 1):
                if not _occupied(free, r, c):
                    continue
                hit = True
                for e in range(2):
                    centre = c * ax[e, 0] + r * ax[e, 1]
                    half = 0.5 * (abs(ax[e, 0]) + abs(ax[e, 1]))
                    if centre - half > hi[e] + EXACT_EPS or centre + half < lo[e] - EXACT_EPS:
                        hit = False
                        break
                if hit:
                    return i
    return -1


def _check_resolution(resolution_m: float) -> None:
    try:
        ok = math.isfinite(float(resolution_m)) and float(resolution_m) > 0
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise ConfigError(f"resolution must be a positive number of metres per pixel, "
                          f"got {resolution_m!r}")
