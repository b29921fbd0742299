"""Region-planner helpers that work on the region, not the map, give the whole-map answers."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from cprpn.planning.region import _border_cells, _dilate, _fill_holes


def _blobs(shape, n, rng):
    m = np.zeros(shape, np.uint8)
    for _ in range(n):
        cv2.circle(m, tuple(int(v) for v in rng.integers(0, shape[::-1])), int(rng.integers(1, 12)), 1, -1)
    return m.astype(bool)


@pytest.mark.parametrize("d", [1, 2, 4, 8])
def test_tiled_dilation_equals_one_whole_map_dilation(d):
    rng = np.random.default_rng(d)
    for shape in ((300, 520), (129, 127), (40, 700)):  # several tile bands, edges, thin maps
        r = _blobs(shape, 25, rng)
        r[0, :3] = r[-1, -1] = True  # pixels on the map's corners
        free = rng.random(shape) > 0.1
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * d + 1, 2 * d + 1))
        want = cv2.dilate(r.view(np.uint8), kernel).view(bool) & free
        assert np.array_equal(_dilate(r, free, d), want)
    assert not _dilate(np.zeros((50, 50), bool), np.ones((50, 50), bool), 3).any()


def test_border_cells_include_the_map_edge():
    rng = np.random.default_rng(1)
    m = rng.random((30, 40)) > 0.3
    cells = np.flatnonzero(m)
    p = np.pad(m, 1)
    rr, cc = cells // 40 + 1, cells % 40 + 1
    inner = p[rr - 1, cc] & p[rr + 1, cc] & p[rr, cc - 1] & p[rr, cc + 1]
    assert np.array_equal(_border_cells(m, cells), cells[~inner])


def test_fill_holes_fills_only_small_free_holes():
    comp = np.ones((20, 30), bool)
    comp[0, :] = comp[-1, :] = comp[:, 0] = comp[:, -1] = False  # crop margin, as the planner has
    comp[5:7, 5:7] = False          # 4 px hole
    comp[10:18, 10:25] = False      # 120 px hole: too big
    comp[3, 20] = False             # 1 px hole on an obstacle
    free = np.ones_like(comp)
    free[3, 20] = False
    local = np.flatnonzero(comp)
    out = comp.copy()
    filled = _fill_holes(out, local, free, 64)
    assert out[5:7, 5:7].all() and not out[10:18, 10:25].any() and not out[3, 20]
    assert np.array_equal(np.sort(filled), np.flatnonzero(out))
