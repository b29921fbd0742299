"""MPT's anchor labels and patch masks at the 0.1 m view."""
from __future__ import annotations

import numpy as np

from cprpn.baselines import anchors as A
from cprpn.baselines.mpt import anchor_labels

PATH = np.array([[10.0, 12.0], [120.0, 60.0], [200.0, 220.0]])


def _dist_to_points(c, pts):
    return np.sqrt(((c[:, None] - pts[None]) ** 2).sum(-1)).min(1)


def test_resampled_path_keeps_ends_and_spacing():
    r = A.resample_path(PATH)
    assert np.allclose(r[0], PATH[0]) and np.allclose(r[-1], PATH[-1])
    assert np.linalg.norm(np.diff(r, axis=0), axis=1).max() <= A.PATH_SPACING_PX + 1e-9


def test_positive_anchors_are_the_tokens_near_the_path():
    grid = A.token_grid(240, 240)
    pos = A.positive_tokens(PATH, grid)
    d = _dist_to_points(A.token_centres(grid), A.resample_path(PATH)).reshape(grid)
    assert pos.any() and np.array_equal(pos, d <= A.POSITIVE_RADIUS_PX)
    # every token whose patch centre is the nearest to a path point is positive
    for x, y in A.resample_path(PATH):
        c = round((x - 1.5) / A.STRIDE_PX), round((y - 1.5) / A.STRIDE_PX)
        assert pos[min(c[1], grid[0] - 1), min(c[0], grid[1] - 1)]


def test_negatives_are_twice_the_positives_disjoint_and_seeded():
    grid = A.token_grid(240, 240)
    anchors, pos = anchor_labels(PATH, grid, np.random.default_rng(3))
    neg = anchors & ~pos
    assert neg.sum() == 2 * pos.sum() and not (neg & pos).any()
    again, _ = anchor_labels(PATH, grid, np.random.default_rng(3))
    other, _ = anchor_labels(PATH, grid, np.random.default_rng(4))
    assert np.array_equal(anchors, again) and not np.array_equal(anchors, other)
    # few tokens left: all of them
    full = np.ones((3, 3), bool)
    full[0, 0] = False
    assert A.sample_negatives(full, np.random.default_rng(0)).sum() == 1


def test_patch_mask_is_the_union_of_16px_squares():
    t = np.zeros((24, 24), bool)
    t[2, 3] = True
    t[0, 0] = True
    m = A.patch_mask(t, (240, 240))
    assert m[14:30, 24:40].all() and m[0:10, 0:10].all()
    assert m.sum() == 16 * 16 + 10 * 10
    target = A.patch_target(PATH, (240, 240))
    rc = np.round(A.resample_path(PATH)).astype(int)
    assert target[rc[:, 1], rc[:, 0]].all()  # the blocky mask holds the path
