"""Input encoding and ground-truth corridor masks."""
from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from cprpn.data.encoding import context_map, corridor_mask, encode_input, path_pixels
from cprpn.errors import CprpnError
from cprpn.search.geometry import supercover_cells


def test_encode_input_channels_and_squares():
    free = np.ones((80, 100), dtype=bool)
    free[10:20, 30:60] = False
    x = encode_input(free, (70.0, 60.0), (20.0, 40.0), context_px=32)
    assert x.shape == (2, 80, 100) and x.dtype == np.float32
    assert np.array_equal(x[0], free.astype(np.float32))
    ctx = x[1]
    # start square: rows 60-16 .. 60+15, cols 70-16 .. 70+15 (exactly 32 x 32 px)
    assert (ctx == -1).sum() == 32 * 32
    assert (ctx[44:76, 54:86] == -1).all()
    # goal square: rows 40-16 .. 40+15, cols 20-16 .. 20+15
    assert (ctx == 1).sum() == 32 * 32
    assert (ctx[24:56, 4:36] == 1).all()
    assert set(np.unique(ctx)) == {-1.0, 0.0, 1.0}


def test_context_clipped_at_border_and_goal_wins():
    ctx = context_map((40, 40), start=(0.0, 0.0), goal=(39.0, 39.0), context_px=8)
    assert (ctx == -1).sum() == 4 * 4 and (ctx[:4, :4] == -1).all()  # rows/cols -4..3 -> 0..3
    assert (ctx == 1).sum() == 5 * 5 and (ctx[35:, 35:] == 1).all()   # rows/cols 35..42 -> 35..39
    # overlapping squares: the goal's +1 overwrites the start's -1
    ov = context_map((40, 40), start=(20.0, 20.0), goal=(22.0, 20.0), context_px=8)
    assert ov[20, 21] == 1.0 and ov[20, 16] == -1.0
    assert (ov == 1).sum() == 64


def test_context_bad_size():
    with pytest.raises(CprpnError):
        context_map((10, 10), (1, 1), (5, 5), context_px=0)


def test_path_pixels_is_the_supercover():
    path = np.array([[2.0, 2.0], [10.0, 10.0], [10.0, 3.0]])
    on = path_pixels(path, (16, 16))
    cells = np.concatenate([supercover_cells(path[0], path[1]), supercover_cells(path[1], path[2])])
    expect = np.zeros((16, 16), dtype=bool)
    expect[cells[:, 0], cells[:, 1]] = True
    assert np.array_equal(on, expect)
    # a diagonal through pixel corners touches the four pixels at each corner
    assert on[3, 2] and on[2, 3]
    with pytest.raises(CprpnError):
        path_pixels(np.array([[2.0, 2.0], [20.0, 2.0]]), (16, 16))


def _reference_corridor(free, path, hw, connected=True):
    """Independent reference: SciPy's exact EDT instead of OpenCV, components by scipy.label."""
    on = path_pixels(path, free.shape)
    dist = ndimage.distance_transform_edt(~on)
    m = (dist <= hw + 1e-9) & free
    if connected:
        lab, _ = ndimage.label(m, structure=np.ones((3, 3)))
        m = np.isin(lab, np.unique(lab[on])) & (lab > 0)
    return m


def test_corridor_mask_contains_path_within_halfwidth_and_free():
    rng = np.random.default_rng(3)
    free = rng.random((90, 110)) > 0.08
    path = np.array([[5.0, 5.0], [60.0, 30.0], [100.0, 80.0]])
    on = path_pixels(path, free.shape)
    free |= on  # the path must run through free space
    hw = 6.0
    m = corridor_mask(free, path, hw)
    assert m.dtype == bool and m.shape == free.shape
    assert m[on].all()                        # holds every path pixel
    assert not (m & ~free).any()              # inside free space
    dist = ndimage.distance_transform_edt(~on)
    assert dist[m].max() <= hw + 1e-9         # within the half-width
    assert np.array_equal(m, _reference_corridor(free, path, hw))
    assert np.array_equal(corridor_mask(free, path, hw, connected=False),
                          _reference_corridor(free, path, hw, connected=False))


def test_corridor_drops_pocket_behind_a_wall():
    free = np.ones((40, 40), dtype=bool)
    free[:, 20] = False            # a wall 1 px thick ...
    free[18:22, 21:24] = True      # (still a wall: column 20 is solid)
    path = np.array([[5.0, 20.0], [17.0, 20.0]])
    m = corridor_mask(free, path, 5.0)
    loose = corridor_mask(free, path, 5.0, connected=False)
    assert not m[:, 21:].any()     # the other side of the wall is not reachable in the corridor
    assert loose[:, 21:].any()     # but lies within 5 px of the path
    assert (m | loose).sum() > m.sum()


def test_corridor_halfwidth_zero_is_the_path():
    free = np.ones((20, 20), dtype=bool)
    path = np.array([[1.0, 1.0], [15.0, 9.0]])
    assert np.array_equal(corridor_mask(free, path, 0.0), path_pixels(path, free.shape))
    with pytest.raises(CprpnError):
        corridor_mask(free, path, -1.0)
