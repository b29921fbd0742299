"""The one BFS: flood, reachability, component labels and small holes agree with scipy/OpenCV."""
from __future__ import annotations

import cv2
import numpy as np
import pytest
from scipy import ndimage

from cprpn.errors import InvalidPointError
from cprpn.search.connectivity import flood, free_components, reachable, small_holes


def _masks(n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        h, w = rng.integers(1, 40, size=2)
        yield rng.random((h, w)) < rng.uniform(0.3, 0.8)


def test_flood_is_the_4_connected_component_and_leaves_the_mask_alone():
    rng = np.random.default_rng(1)
    for m in _masks(40):
        labels, _ = ndimage.label(m)  # 4-connectivity
        cells = np.flatnonzero(m)
        if len(cells) == 0:
            assert len(flood(m, 0)[0]) == 0
            continue
        src, target = rng.choice(cells, size=2)
        before = m.copy()
        for _ in range(2):  # the second search reuses this thread's buffers (visit stamps)
            got, reached = flood(m, src, target)
            want = np.flatnonzero(labels.ravel() == labels.flat[src])
            assert np.array_equal(np.sort(got), want) and got[0] == src
            assert reached == (labels.flat[target] == labels.flat[src])
            assert np.array_equal(m, before)  # the mask is only read
        part, reached = flood(m, src, target, stop_at_target=True)
        assert reached == (labels.flat[target] == labels.flat[src]) and len(part) <= len(want)


def test_flood_from_a_blocked_cell_and_of_any_mask_layout():
    m = np.zeros((3, 3), bool)
    cells, reached = flood(m, 4, 4)
    assert len(cells) == 0 and not reached
    assert len(flood(np.ones((4, 4), np.uint8), 0)[0]) == 16
    assert len(flood(np.ones((4, 8), bool)[:, ::2], 0)[0]) == 16


def test_a_set_flag_interrupts_a_flood():
    from cprpn.search.cancel import Interrupted

    with pytest.raises(Interrupted):
        flood(np.ones((300, 300), bool), 0, cancel=np.ones(1, np.uint8))


def test_reachable_matches_labels_and_names_bad_points():
    rng = np.random.default_rng(2)
    for m in _masks(30, seed=3):
        labels, _ = ndimage.label(m)
        cells = np.argwhere(m)
        for _ in range(5 if len(cells) else 0):
            (r0, c0), (r1, c1) = cells[rng.integers(len(cells), size=2)]
            assert reachable(m, (c0, r0), (c1, r1)) == (labels[r0, c0] == labels[r1, c1])
    free = np.ones((5, 5), bool)
    free[2, 2] = False
    with pytest.raises(InvalidPointError) as e:
        reachable(free, (2, 2), (0, 0))
    assert e.value.name == "start"
    with pytest.raises(InvalidPointError) as e:
        reachable(free, (0, 0), (9, 0))
    assert e.value.name == "goal"


def test_diagonal_pinch_is_two_components():
    free = np.ones((2, 2), bool)
    free[0, 1] = free[1, 0] = False
    labels, n = free_components(free)
    assert n == 2 and labels.dtype == np.int32 and labels[0, 1] == 0
    assert not reachable(free, (0, 0), (1, 1))


def _holes_by_labelling(mask: np.ndarray, max_px: int) -> np.ndarray:
    """Reference: 8-connected background labels with their bounding boxes (OpenCV)."""
    n, labels, stats, _ = cv2.connectedComponentsWithStats((~mask).view(np.uint8), connectivity=8)
    h, w = mask.shape
    x, y, bw, bh, area = stats.T
    hole = (area <= max_px) & (x > 0) & (y > 0) & (x + bw < w) & (y + bh < h)
    hole[0] = False  # label 0: the mask itself
    return np.flatnonzero(hole[labels] & ~mask)


@pytest.mark.parametrize("max_px", [1, 4, 30])
def test_small_holes_match_labelling(max_px):
    rng = np.random.default_rng(max_px)
    found = 0
    for _ in range(60):
        h, w = rng.integers(3, 45, size=2)
        m = ndimage.binary_opening(rng.random((h, w)) < 0.75) | (rng.random((h, w)) < 0.6)
        if not m.any():
            continue
        # one 4-connected component, as the region planner passes it
        labels, _ = ndimage.label(m)
        comp = labels == np.argmax(np.bincount(labels.ravel())[1:]) + 1
        cells = rng.permutation(np.flatnonzero(comp))
        got = np.sort(small_holes(comp.shape, cells, max_px))
        assert np.array_equal(got, _holes_by_labelling(comp, max_px))
        found += len(got) > 0
    assert found > 5  # the cases do have holes
