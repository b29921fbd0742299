"""Shortcutting and smoothing keep paths valid, keep the endpoints and never lengthen them;
densifying keeps the same curve."""
from __future__ import annotations

import numpy as np
import pytest

from cprpn.maps.forest import random_forest
from cprpn.planning.base import path_length
from cprpn.planning.exact import pin_endpoints
from cprpn.planning.smooth import densify, shortcut, simplify, smooth
from cprpn.planning.validate import assert_valid
from cprpn.search.anyangle import theta_star
from cprpn.search.astar import astar
from cprpn.search.connectivity import free_components


def _forest_queries(seed: int, n: int = 4):
    free = random_forest(seed, size_px=96).inflate(0.05).free
    labels, _ = free_components(free)
    big = np.argmax(np.bincount(labels.ravel())[1:]) + 1
    cells = np.argwhere(labels == big)
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        a, b = cells[rng.integers(len(cells), size=2)]
        if np.hypot(*(a - b)) > 50:
            s = (float(a[1]) + 0.2, float(a[0]) - 0.3)
            g = (float(b[1]) - 0.1, float(b[0]) + 0.4)
            out.append((s, g))
    return free, out


@pytest.mark.parametrize("seed", [0, 1])
def test_shortcut_grid_paths(seed):
    free, queries = _forest_queries(seed)
    for s, g in queries:
        grid = pin_endpoints(free, astar(free, s, g).path, s, g)
        assert_valid(free, grid, s, g)
        short = shortcut(free, grid)
        assert_valid(free, short, s, g)
        assert path_length(short) <= path_length(grid) + 1e-9
        assert len(short) < len(grid)
        # tightening reaches the any-angle reference (Theta*), up to a percent or so
        ref = theta_star(free, s, g).length
        assert path_length(short) <= 1.02 * ref + 1.0
        loose = shortcut(free, grid, tighten=False)
        assert_valid(free, loose, s, g)
        assert path_length(short) <= path_length(loose) + 1e-9


def test_shortcut_open_space_is_one_segment():
    free = np.ones((30, 30), dtype=bool)
    path = np.array([[1.0, 1.0], [5.0, 9.0], [20.0, 3.0], [28.0, 27.0]])
    assert np.array_equal(shortcut(free, path), path[[0, -1]])


def test_shortcut_wraps_tightly_around_a_block():
    free = np.ones((30, 30), dtype=bool)
    free[10:20, 10:20] = False
    path = np.array([[5.0, 15.0], [5.0, 25.0], [25.0, 25.0], [25.0, 15.0]])
    out = shortcut(free, path)
    assert_valid(free, out, (5, 15), (25, 15))
    # the taut path hugs the block's lower corners (19.5 is its edge, pixel centres at 20 the
    # nearest free row): it is close to 5 -> (9.5,20.5) -> (20.5,20.5) -> 25 in length
    taut = path_length(np.array([[5, 15], [9.5, 20.5], [20.5, 20.5], [25, 15]]))
    assert path_length(out) <= taut + 0.5
    assert path_length(out) < path_length(path)


def test_smooth_keeps_validity_and_never_lengthens():
    free, queries = _forest_queries(2)
    for s, g in queries:
        base = shortcut(free, pin_endpoints(free, astar(free, s, g).path, s, g))
        sm = smooth(free, base)
        assert_valid(free, sm, s, g)
        assert path_length(sm) <= path_length(base) + 1e-9
        assert len(sm) >= len(base)
        raw = pin_endpoints(free, astar(free, s, g).path, s, g)
        sm_raw = smooth(free, raw, iterations=4)
        assert_valid(free, sm_raw, s, g)
        assert path_length(sm_raw) < path_length(raw)


def test_smooth_rounds_corners_in_open_space():
    free = np.ones((40, 40), dtype=bool)
    path = np.array([[2.0, 2.0], [30.0, 2.0], [30.0, 30.0]])
    sm = smooth(free, path, iterations=3)
    assert len(sm) == 2 + 2 ** 3 - 1 + 1  # Chaikin doubles the corners each iteration
    assert sm[0].tolist() == [2.0, 2.0] and sm[-1].tolist() == [30.0, 30.0]
    with pytest.raises(ValueError):
        smooth(free, path, ratio=0.7)


def test_smooth_keeps_a_corner_it_cannot_cut():
    free = np.ones((12, 12), dtype=bool)
    free[0:6, 0:5] = False  # the block fills the inside of the corner at (5, 6)
    path = np.array([[0.0, 6.0], [5.0, 6.0], [5.0, 0.0]])
    assert_valid(free, path, (0, 6), (5, 0))
    sm = smooth(free, path, iterations=2, ratio=0.5)
    assert_valid(free, sm, (0, 6), (5, 0))
    assert [5.0, 6.0] in sm.tolist()
    assert path_length(sm) == pytest.approx(path_length(path))


def test_simplify_drops_collinear_and_repeats():
    p = np.array([[0, 0], [1, 0], [1, 0], [2, 0], [3, 1], [4, 2], [4, 2], [4, 5]], dtype=float)
    assert simplify(p).tolist() == [[0, 0], [2, 0], [4, 2], [4, 5]]
    back = np.array([[0, 0], [3, 0], [1, 0]], dtype=float)  # a reversal is not collinear-interior
    assert len(simplify(back)) == 3


def test_new_vertices_survive_json_rounding():
    # PlanResult.to_dict writes 4 decimals; created vertices are on that grid already, so the
    # written path is the checked path even where it grazes obstacle corners
    free, queries = _forest_queries(3, n=6)
    for s, g in queries:
        grid = pin_endpoints(free, astar(free, s, g).path, s, g)
        for p in (shortcut(free, grid), smooth(free, shortcut(free, grid))):
            assert np.array_equal(np.round(p[1:-1], 4), p[1:-1])
            rounded = np.concatenate([p[:1], np.round(p[1:-1], 4), p[-1:]])
            assert_valid(free, rounded, s, g)


def test_simplify_keeps_exact_endpoints():
    p = np.array([[0, 0], [0, 0], [2, 0], [2, 1], [2, 1]], dtype=float)
    assert simplify(p).tolist() == [[0, 0], [2, 0], [2, 1]]
    assert simplify(np.array([[1.0, 1.0], [1.0, 1.0], [1.0, 1.0]])).tolist() == [[1, 1], [1, 1]]


def test_densify_gives_one_cell_spacing_on_the_same_curve():
    """A 45 m warehouse route as the planner returns it (5 points, gaps of 860 cells) becomes
    poses at most one cell apart on the same polyline, every corner kept."""
    sparse = np.array([[10.0, 50.0], [870.0, 50.0], [870.0, 40.5], [10.0, 40.5], [10.0, 30.0]])
    dense = densify(sparse)
    gaps = np.hypot(*np.diff(dense, axis=0).T)
    assert gaps.max() <= 1.0 + 1e-9 and gaps.min() > 0
    assert path_length(dense) == pytest.approx(path_length(sparse))
    for corner in sparse:  # every original point is still there, in order
        assert np.abs(dense - corner).sum(axis=1).min() == 0.0
    assert len(dense) == int(sum(np.ceil(np.hypot(*np.diff(sparse, axis=0).T)))) + 1
    assert np.array_equal(densify(sparse, 1000.0), sparse)  # a coarse step keeps the corners only
    assert densify(np.zeros((0, 2))).shape == (0, 2) and len(densify([[1.0, 2.0]])) == 1
    assert np.array_equal(densify([[1.0, 2.0], [1.0, 2.0], [3.0, 2.0]]),
                          [[1.0, 2.0], [2.0, 2.0], [3.0, 2.0]])  # a repeated point is dropped
    with pytest.raises(ValueError):
        densify(sparse, 0.0)
