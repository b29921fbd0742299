"""The independent validator: it must catch every kind of bad path and agree with the shared
supercover line of sight (DESIGN §2) without sharing its code."""
from __future__ import annotations

import numpy as np
import pytest

from cprpn.planning.validate import assert_valid, segments_free, touched_cells, validate_path
from cprpn.search.geometry import line_of_sight, supercover_cells


@pytest.fixture
def box():
    """20 x 20 free map with a 4 x 4 block at rows 8..11, cols 8..11."""
    free = np.ones((20, 20), dtype=bool)
    free[8:12, 8:12] = False
    return free


def test_valid_path_passes(box):
    path = np.array([[2.0, 2.0], [15.0, 2.0], [15.0, 15.0], [2.3, 17.6]])
    rep = validate_path(box, path, (2, 2), (2.3, 17.6))
    assert rep.ok and rep.reason == "" and rep.first_bad_segment == -1
    assert_valid(box, path, (2, 2), (2.3, 17.6))


def test_path_through_obstacle(box):
    path = np.array([[2.0, 2.0], [2.0, 10.0], [18.0, 10.0], [18.0, 18.0]])
    rep = validate_path(box, path, (2, 2), (18, 18))
    assert not rep.ok and rep.first_bad_segment == 1 and "segment 1" in rep.reason
    with pytest.raises(AssertionError, match="segment 1"):
        assert_valid(box, path, (2, 2), (18, 18))


def test_vertex_in_obstacle_or_outside(box):
    rep = validate_path(box, np.array([[2.0, 2.0], [9.0, 9.0], [18.0, 18.0]]), (2, 2), (18, 18))
    assert not rep.ok and "vertex 1" in rep.reason and "obstacle" in rep.reason
    rep = validate_path(box, np.array([[2.0, 2.0], [25.0, 2.0], [18.0, 18.0]]), (2, 2), (18, 18))
    assert not rep.ok and "outside the map" in rep.reason


def test_corner_cut_is_caught():
    free = np.ones((5, 5), dtype=bool)
    free[1, 2] = False  # the diagonal (1,1) -> (2,2) passes the corner shared with (1,2)
    rep = validate_path(free, np.array([[1.0, 1.0], [2.0, 2.0]]), (1, 1), (2, 2))
    assert not rep.ok and rep.first_bad_segment == 0
    free[1, 2] = True
    assert validate_path(free, np.array([[1.0, 1.0], [2.0, 2.0]]), (1, 1), (2, 2)).ok
    # grazing a pixel edge exactly also touches that pixel
    free[2, 3] = False
    assert not validate_path(free, np.array([[0.0, 1.5], [4.0, 1.5]]), (0, 1.5), (4, 1.5)).ok
    assert validate_path(free, np.array([[0.0, 1.4], [4.0, 1.4]]), (0, 1.4), (4, 1.4)).ok


def test_wrong_endpoints(box):
    path = np.array([[2.0, 2.0], [15.0, 2.0]])
    rep = validate_path(box, path, (2.5, 2.0), (15, 2))
    assert not rep.ok and "not at start" in rep.reason
    rep = validate_path(box, path, (2, 2), (15, 2.2))
    assert not rep.ok and "not at goal" in rep.reason
    assert validate_path(box, path + 1e-8, (2, 2), (15, 2)).ok  # within tol


def test_malformed_paths(box):
    assert "empty" in validate_path(box, np.zeros((0, 2)), (2, 2), (2, 2)).reason
    assert "shape" in validate_path(box, np.zeros((3, 3)), (2, 2), (2, 2)).reason
    assert "non-finite" in validate_path(box, np.array([[2.0, 2.0], [np.nan, 3.0]]), (2, 2), (2, 2)).reason
    assert validate_path(box, np.array([[2.0, 2.0]]), (2, 2), (2, 2)).ok
    assert not validate_path(box, np.array([[2.0, 2.0]]), (2, 2), (3, 2)).ok


def test_agrees_with_line_of_sight_on_random_segments():
    rng = np.random.default_rng(0)
    free = rng.random((40, 40)) > 0.08
    pts = rng.uniform(-1.0, 41.0, size=(600, 4))
    # add lattice-aligned segments: through pixel centres, corners and along pixel edges
    lat = rng.integers(0, 40, size=(300, 4)) + rng.choice([0.0, 0.5], size=(300, 4))
    lat[:100, 3] = lat[:100, 1]  # horizontal
    lat[100:200, 2] = lat[100:200, 0] + (lat[100:200, 3] - lat[100:200, 1])  # 45 degrees
    segs = np.concatenate([pts, lat])
    # one polyline p0 p1 p0' p1' ...: its even segments are the sample segments
    ours = segments_free(free, segs.reshape(-1, 2))[::2]
    theirs = np.array([line_of_sight(free, s[:2], s[2:]) for s in segs])
    assert np.array_equal(ours, theirs)
    n_blocked = int((~theirs).sum())
    assert 0.2 * len(segs) < n_blocked < 0.95 * len(segs)  # the sample exercises both outcomes


def test_touched_cells_match_supercover():
    rng = np.random.default_rng(1)
    segs = [((0.0, 0.0), (3.0, 3.0)), ((0.5, 0.5), (2.5, 0.5)), ((1.0, 1.0), (1.0, 1.0)),
            ((0.2, 0.7), (5.9, 2.5)), ((3.0, 1.0), (0.0, 2.0))]
    segs += [(tuple(rng.uniform(-3, 30, 2)), tuple(rng.uniform(-3, 30, 2))) for _ in range(200)]
    segs += [(tuple(rng.integers(0, 20, 2) + 0.5 * rng.integers(0, 2, 2)),
              tuple(rng.integers(0, 20, 2) + 0.5 * rng.integers(0, 2, 2))) for _ in range(200)]
    for p0, p1 in segs:
        a = {tuple(c) for c in touched_cells(p0, p1)}
        b = {tuple(c) for c in supercover_cells(p0, p1)}
        assert a == b, (p0, p1, a ^ b)
    # a diagonal through pixel centres touches all four pixels at each corner it crosses
    assert len(touched_cells((0, 0), (2, 2))) == 3 + 2 * 2


def test_segments_free_vectorised_matches_per_segment():
    rng = np.random.default_rng(2)
    free = rng.random((30, 30)) > 0.05
    path = rng.uniform(0, 29, size=(80, 2))
    vec = segments_free(free, path)
    one = [line_of_sight(free, path[i], path[i + 1]) for i in range(len(path) - 1)]
    assert vec.tolist() == one
