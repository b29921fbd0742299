"""Segmentation / connectivity metrics on hand-made masks."""
from __future__ import annotations

import numpy as np
import pytest

from cprpn.errors import CprpnError
from cprpn.metrics_seg import batch_metrics, connectivity_ok, iou, mean_metrics, region_size


def _corridor(h: int = 12, w: int = 16) -> tuple[np.ndarray, np.ndarray]:
    free = np.ones((h, w), bool)
    region = np.zeros((h, w), bool)
    region[5:7, 1:15] = True  # horizontal corridor, rows 5-6, cols 1-14
    return region, free


def test_iou_by_hand():
    a = np.zeros((4, 4), bool)
    b = np.zeros((4, 4), bool)
    a[0, :] = True  # 4 px
    b[0, :2] = True  # 2 px, inside a
    b[1, 0] = True  # 1 px outside a
    assert iou(a, b) == pytest.approx(2 / 5)
    assert iou(a, a) == 1.0
    assert iou(np.zeros((3, 3), bool), np.zeros((3, 3), bool)) == 1.0  # both empty: agree
    free = np.ones((4, 4), bool)
    free[1, 0] = False  # the disagreeing pixel is an obstacle: ignored
    assert iou(a, b, free) == pytest.approx(2 / 4)


def test_region_size_counts_free_pixels_only():
    region, free = _corridor()
    assert region_size(region) == 28
    free[5, 3:6] = False
    assert region_size(region, free) == 25


def test_connectivity_straight_corridor():
    region, free = _corridor()
    assert connectivity_ok(region, free, (1.0, 5.0), (14.0, 6.0))  # (x, y) = (col, row)


def test_connectivity_gap_and_obstacle_break_it():
    region, free = _corridor()
    gap = region.copy()
    gap[:, 8] = False
    assert not connectivity_ok(gap, free, (1.0, 5.0), (14.0, 6.0))
    blocked = free.copy()
    blocked[5:7, 8] = False  # the region crosses an obstacle: region & free is split
    assert not connectivity_ok(region, blocked, (1.0, 5.0), (14.0, 6.0))


def test_connectivity_no_corner_cutting():
    # Two pieces that touch only at a pixel corner: 8-connected, but a diagonal step there would
    # cut the corner of two cells outside the region, so they are not connected.
    free = np.ones((6, 6), bool)
    region = np.zeros((6, 6), bool)
    region[0:3, 0:3] = True
    region[3:6, 3:6] = True
    assert not connectivity_ok(region, free, (0.0, 0.0), (5.0, 5.0))
    region[3, 2] = True  # one orthogonal neighbour joins them
    assert connectivity_ok(region, free, (0.0, 0.0), (5.0, 5.0))


def test_connectivity_endpoints_outside_region_or_map_fail():
    region, free = _corridor()
    assert not connectivity_ok(region, free, (1.0, 0.0), (14.0, 6.0))  # start not in region
    assert not connectivity_ok(region, free, (-3.0, 5.0), (14.0, 6.0))  # outside the map
    free2 = free.copy()
    free2[6, 14] = False
    assert not connectivity_ok(region, free2, (1.0, 5.0), (14.0, 6.0))  # goal in an obstacle
    # points round to the pixel whose centre is nearest (pixel centres are integers)
    assert connectivity_ok(region, free, (0.6, 5.4), (14.4, 6.4))


def test_batch_metrics_and_means():
    region, free = _corridor()
    gap = region.copy()
    gap[:, 8] = False
    regions = np.stack([region, gap])
    targets = np.stack([region, region])
    frees = np.stack([free, free])
    pts_s = np.array([[1.0, 5.0], [1.0, 5.0]])
    pts_g = np.array([[14.0, 6.0], [14.0, 6.0]])
    m = batch_metrics(regions, targets, frees, pts_s, pts_g)
    assert m["conn"] == [1.0, 0.0]
    assert m["iou"] == [1.0, pytest.approx(26 / 28)]
    assert m["region_px"] == [28.0, 26.0]
    means = mean_metrics(m)
    assert means["conn"] == 0.5
    assert means["region_px"] == 27.0


def test_bad_input_raises_cprpn_errors():
    region, free = _corridor()
    with pytest.raises(CprpnError):
        iou(region, free[:5])
    with pytest.raises(CprpnError):
        connectivity_ok(region[None], free, (1, 5), (14, 6))
    with pytest.raises(CprpnError):
        connectivity_ok(region, free, (np.nan, 5), (14, 6))
    with pytest.raises(CprpnError):
        batch_metrics(region[None], region[None], free[None], [[1, 5, 0]], [[14, 6]])
