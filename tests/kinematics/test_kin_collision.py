"""Footprint collision: heading bins, the conservative per-bin maps (never miss a collision,
property-tested against the exact check) and the exact check itself (closed pixel squares)."""
import math

import cv2
import numpy as np
import pytest

from cprpn.errors import ConfigError
from cprpn.kinematics import (
    Footprint, bin_heading, first_collision, footprint_kernels, heading_bin, lookup_valid,
    pixel_of, pose_collides, pose_valid_maps,
)


def test_heading_bins_are_centred_half_open_and_wrap():
    w = 2 * math.pi / 72
    assert heading_bin(0.0, 72) == 0
    assert heading_bin(-0.49 * w, 72) == 0
    assert heading_bin(-0.51 * w, 72) == 71
    assert heading_bin(0.5 * w, 72) == 1  # the upper edge belongs to the next bin
    assert heading_bin(2 * math.pi + 3 * w, 72) == 3
    assert heading_bin(-math.pi, 4) == 2
    for i in range(72):
        assert heading_bin(bin_heading(i, 72), 72) == i
        assert 0.0 <= bin_heading(i, 72) < 2 * math.pi
    assert pixel_of(2.49) == 2 and pixel_of(-0.49) == 0 and pixel_of(-0.51) == -1


def test_helpers_run_inside_numba_kernels():
    import numba as nb

    from cprpn.kinematics import step_px

    @nb.njit
    def probe(valid, x, y, theta):
        dx, dy = step_px(theta)
        ok = lookup_valid(valid, x, y, theta)
        return heading_bin(theta, 72), pixel_of(x + dx), pixel_of(y + dy), ok

    valid = np.zeros((72, 5, 5), bool)
    valid[18, 2, 3] = True
    assert probe(valid, 3.0, 2.0, math.pi / 2) == (18, 3, 1, True)
    assert not probe(valid, 3.0, 2.0, 0.0)[3] and not probe(valid, -0.6, 2.0, math.pi / 2)[3]


def test_kernels_are_odd_centred_and_tight_for_an_axis_aligned_box():
    ks = footprint_kernels(Footprint.rectangle(0.5, 0.3), 0.05, 72)  # 10 x 6 px, pose = centre
    assert len(ks) == 72 and all(k.shape == ks[0].shape for k in ks)
    side = ks[0].shape[0]
    assert side % 2 == 1
    rows, cols = np.nonzero(ks[0])
    h = side // 2
    # +-5 px of body, +-0.5 px of reference point, +-0.5 px of pixel square, touching included
    assert (cols.min() - h, cols.max() - h, rows.min() - h, rows.max() - h) == (-6, 6, -4, 4)
    assert ks[0].sum() == 13 * 9
    disk = footprint_kernels(Footprint.disk(0.1), 0.05, 8)  # one kernel for every bin
    assert all(np.array_equal(k, disk[0]) for k in disk)
    assert disk[0][disk[0].shape[0] // 2].sum() == 2 * 3 + 1  # |dc| <= r + 1


def test_kernel_points_along_the_heading():
    ks = footprint_kernels(Footprint.rectangle(0.4, 0.1, offset_m=0.3), 0.05, 4)  # far ahead
    h = ks[0].shape[0] // 2
    ahead = {0: (0, 8), 1: (-8, 0), 2: (0, -8), 3: (8, 0)}  # (dr, dc): +x, up, -x, down
    for b, (dr, dc) in ahead.items():
        assert ks[b][h + dr, h + dc] and not ks[b][h - dr, h - dc]


def test_valid_maps_are_the_erosion_by_each_kernel():
    rng = np.random.default_rng(1)
    free = rng.random((40, 50)) > 0.03
    fp = Footprint.rectangle(0.35, 0.2, offset_m=0.08)
    valid = pose_valid_maps(free, fp, 0.05, 16)
    assert valid.shape == (16, 40, 50) and valid.dtype == bool and valid.flags.c_contiguous
    for b, k in enumerate(footprint_kernels(fp, 0.05, 16)):
        ref = cv2.erode(free.astype(np.uint8), k.astype(np.uint8),
                        borderType=cv2.BORDER_CONSTANT, borderValue=0)
        assert np.array_equal(valid[b], ref.astype(bool)), b


def test_window_is_the_same_block_of_the_full_map():
    rng = np.random.default_rng(2)
    free = rng.random((30, 40)) > 0.05
    fp = Footprint.rectangle(0.3, 0.15, offset_m=-0.05)
    full = pose_valid_maps(free, fp, 0.05, 8)
    for win in [(0, 30, 0, 40), (3, 17, 25, 40), (0, 1, 0, 1), (29, 30, 10, 12)]:
        r0, r1, c0, c1 = win
        assert np.array_equal(pose_valid_maps(free, fp, 0.05, 8, window=win), full[:, r0:r1, c0:c1])
    for win in [(0, 31, 0, 40), (5, 5, 0, 4), (-1, 3, 0, 4)]:
        with pytest.raises(ConfigError):
            pose_valid_maps(free, fp, 0.05, 8, window=win)


def test_reach_grows_the_kernels():
    fp = Footprint.rectangle(0.5, 0.3)
    plain = footprint_kernels(fp, 0.05, 72)
    wide = footprint_kernels(fp, 0.05, 72, reach_px=0.5, heading_reach=0.05)
    h, hw = plain[0].shape[0] // 2, wide[0].shape[0] // 2
    for k, kw in zip(plain, wide):
        assert kw[hw - h:hw + h + 1, hw - h:hw + h + 1][k].all()  # a superset
    assert sum(k.sum() for k in wide) > 1.1 * sum(k.sum() for k in plain)
    with pytest.raises(ConfigError):
        footprint_kernels(fp, 0.05, 72, reach_px=-0.1)


def test_map_border_is_occupied():
    free = np.ones((20, 20), bool)
    valid = pose_valid_maps(free, Footprint.disk(0.1), 0.05, 1)  # 2 px radius
    # a reference point in pixel 2 may sit at x = 1.5, whose disk reaches -0.5 (touching)
    assert not valid[0, 10, 2] and valid[0, 10, 3] and valid[0, 10, 16] and not valid[0, 10, 17]
    assert pose_collides(free, Footprint.disk(0.1), 0.05, 1.5, 10.0, 0.0)
    assert not pose_collides(free, Footprint.disk(0.1), 0.05, 1.51, 10.0, 0.0)


def _poses_in_cells(rng, cells, n_bins, n, reach_px=0.0, heading_reach=0.0):
    """Random poses (x, y, θ) with reference point in the given (bin, row, col) cells (grown by
    the reaches), half of them on the edges and corners of that range (the worst cases)."""
    pick = cells[rng.integers(len(cells), size=n)]
    w = 2 * math.pi / n_bins
    half = np.array([0.5 + reach_px, 0.5 + reach_px, 0.5 + heading_reach / w])
    edge = rng.random((n, 3)) < 0.5
    frac = np.where(edge, rng.choice([-1.0, 1.0], size=(n, 3)), rng.uniform(-1, 1, (n, 3))) * half
    frac[:, 2] = np.minimum(frac[:, 2], half[2] - 1e-12)  # bins are half-open
    return pick[:, 2] + frac[:, 0], pick[:, 1] + frac[:, 1], (pick[:, 0] + frac[:, 2]) * w


@pytest.mark.parametrize("seed", range(16))
def test_valid_maps_never_miss_a_collision(seed):
    """Property: a pose whose (bin, pixel) is reported valid never collides (exact check);
    with reaches, neither does one that close to the pixel and the bin."""
    rng = np.random.default_rng(seed)
    reach = (rng.uniform(0.1, 0.5), rng.uniform(0.01, 0.1)) if seed % 3 == 2 else (0.0, 0.0)
    h, w = rng.integers(16, 36, size=2)
    free = rng.random((h, w)) > rng.uniform(0.005, 0.05)
    res = rng.uniform(0.03, 0.1)
    if seed % 4 == 0:
        fp = Footprint.disk(res * rng.uniform(0.2, 4.0))
    else:  # 0.5 to 10 px long, the reference point inside or outside the body
        length, width = res * rng.uniform(0.5, 10.0), res * rng.uniform(0.3, 6.0)
        fp = Footprint.rectangle(length, width, offset_m=rng.uniform(-0.8, 0.8) * length)
    n_bins = int(rng.choice([1, 3, 8, 16, 72]))
    kw = dict(reach_px=reach[0], heading_reach=reach[1])
    valid = pose_valid_maps(free, fp, res, n_bins, **kw)
    while not valid.any():  # a footprint too big for this map: thin the obstacles out
        free |= rng.random(free.shape) < 0.5
        valid = pose_valid_maps(free, fp, res, n_bins, **kw)
    # poses in valid cells, most of them next to an invalid one (where a miss would show)
    cells = np.argwhere(valid)
    near = np.zeros_like(valid)
    near[:, 1:] |= ~valid[:, :-1]
    near[:, :-1] |= ~valid[:, 1:]
    near[:, :, 1:] |= ~valid[:, :, :-1]
    near[:, :, :-1] |= ~valid[:, :, 1:]
    near[1:] |= ~valid[:-1]
    border = np.argwhere(valid & near)
    x, y, th = _poses_in_cells(rng, border if len(border) else cells, n_bins, 3000, *reach)
    for i in range(len(x)):
        pose = (x[i], y[i], th[i])
        assert not pose_collides(free, fp, res, *pose), (fp, res, n_bins, pose)
    # and the test has teeth: random poses do collide often, and lookup_valid agrees
    x, y, th = rng.uniform(-1, w, 500), rng.uniform(-1, h, 500), rng.uniform(-7, 7, 500)
    hits = [pose_collides(free, fp, res, *p) for p in zip(x, y, th)]
    assert any(hits)
    for p, hit in zip(zip(x, y, th), hits):
        if lookup_valid(valid, *p):
            assert not hit


def _sampled_overlap(free, corners, grow=0.0, step=0.02):
    """Brute force: does a dense grid of points of the (grown) polygon land in an occupied
    closed pixel square (or off the map)?"""
    c = corners.mean(axis=0)
    e1, e2 = corners[0] - corners[1], corners[1] - corners[2]  # along, across (full lengths)
    l1, l2 = np.linalg.norm(e1), np.linalg.norm(e2)
    u, v = np.meshgrid(np.arange(-l1 / 2 - grow, l1 / 2 + grow + 1e-12, step),
                       np.arange(-l2 / 2 - grow, l2 / 2 + grow + 1e-12, step))
    pts = c + u.reshape(-1, 1) * e1 / l1 + v.reshape(-1, 1) * e2 / l2
    # a point on a shared edge belongs to both squares: test floor and ceil of x +- 0.5
    for cx in (np.floor(pts[:, 0] + 0.5), np.ceil(pts[:, 0] - 0.5)):
        for cy in (np.floor(pts[:, 1] + 0.5), np.ceil(pts[:, 1] - 0.5)):
            cx_, cy_ = cx.astype(int), cy.astype(int)
            off = (cx_ < 0) | (cy_ < 0) | (cx_ >= free.shape[1]) | (cy_ >= free.shape[0])
            inside = free[cy_.clip(0, free.shape[0] - 1), cx_.clip(0, free.shape[1] - 1)]
            if off.any() or not inside.all():
                return True
    return False


def test_exact_rectangle_check_matches_brute_force():
    rng = np.random.default_rng(5)
    free = rng.random((20, 20)) > 0.08
    fp = Footprint.rectangle(0.3, 0.14, offset_m=0.05)
    for _ in range(300):
        x, y, th = rng.uniform(3, 16), rng.uniform(3, 16), rng.uniform(-4, 4)
        corners = fp.polygon_px(x, y, th, 0.05)
        exact = pose_collides(free, fp, 0.05, x, y, th)
        if _sampled_overlap(free, corners):
            assert exact
        if exact:
            assert _sampled_overlap(free, corners, grow=0.03)


def test_exact_check_counts_touching():
    free = np.ones((20, 20), bool)
    free[10, 13] = False  # square [12.5, 13.5] x [9.5, 10.5]
    box = Footprint.rectangle(4.0, 2.0)  # 4 x 2 px at 1 m/px
    assert not pose_collides(free, box, 1.0, 10.4, 10.0, 0.0)
    assert pose_collides(free, box, 1.0, 10.5, 10.0, 0.0)  # front edge x = 12.5 touches
    assert pose_collides(free, box, 1.0, 13.0, 12.5, math.pi / 2)  # facing up, top edge touches
    assert not pose_collides(free, box, 1.0, 13.0, 12.51, math.pi / 2)
    # a diamond (square turned 45 degrees) whose vertex meets the obstacle's corner exactly
    diamond = Footprint.rectangle(math.sqrt(2), math.sqrt(2))
    assert pose_collides(free, diamond, 1.0, 11.5, 9.5, math.pi / 4)  # vertex at (12.5, 9.5)
    assert not pose_collides(free, diamond, 1.0, 11.49, 9.5, math.pi / 4)
    disk = Footprint.disk(1.0)
    assert pose_collides(free, disk, 1.0, 13.0, 8.5, 0.0)
    assert not pose_collides(free, disk, 1.0, 13.0, 8.49, 0.0)
    q = 1 / math.sqrt(2)  # centre on the diagonal through the obstacle's corner, 1 px away
    assert pose_collides(free, disk, 1.0, 12.5 - q, 9.5 - q + 1e-12, 0.0)
    assert not pose_collides(free, disk, 1.0, 12.5 - q - 1e-3, 9.5 - q - 1e-3, 0.0)


def test_first_collision_indexes_the_batch():
    free = np.ones((10, 30), bool)
    free[:, 20] = False
    fp = Footprint.rectangle(2.0, 1.0)
    xs = np.arange(5.0, 25.0, 0.5)
    i = first_collision(free, fp, 1.0, xs, np.full_like(xs, 5.0), np.zeros_like(xs))
    assert xs[i] == 18.5  # front edge at 19.5 touches column 20
    assert first_collision(free, fp, 1.0, xs[:5], np.full(5, 5.0), np.zeros(5)) == -1
