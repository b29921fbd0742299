"""The shared grid type: exact Euclidean inflation, ROS pixel <-> world convention, point checks."""
from __future__ import annotations

import math

import numpy as np
import pytest

from cprpn.errors import InvalidPointError, MapFormatError
from cprpn.maps import OccupancyGrid, inflate_mask
from cprpn.maps.grid import as_point, check_point, point_cell


def brute_inflate(occ: np.ndarray, r: float) -> np.ndarray:
    """Cells whose centre is within r of an occupied cell centre, by integer arithmetic."""
    rows, cols = np.nonzero(occ)
    rr, cc = np.mgrid[:occ.shape[0], :occ.shape[1]]
    out = np.zeros(occ.shape, bool)
    for r0, c0 in zip(rows, cols):
        out |= (rr - r0) ** 2 + (cc - c0) ** 2 <= r * r
    return out


@pytest.mark.parametrize("radius", [0.5, 1.0, 1.5, 2.0, math.sqrt(5), 2.5, 3.0, 4.2, 7.0, 7.5])
def test_inflating_one_cell_gives_an_exact_disk(radius):
    occ = np.zeros((21, 21), bool)
    occ[10, 10] = True
    got = inflate_mask(occ, radius)
    np.testing.assert_array_equal(got, brute_inflate(occ, radius))
    # the disk is closed: cells exactly at distance r (r^2 an integer) are inside it
    rr, cc = np.mgrid[:21, :21]
    d2 = (rr - 10) ** 2 + (cc - 10) ** 2
    on_rim = np.isclose(d2, radius * radius)
    assert got[on_rim].all() and not got[d2 > radius * radius + 1e-9].any()


def test_disk_cell_counts():
    occ = np.zeros((41, 41), bool)
    occ[20, 20] = True
    # lattice points in a disk (Gauss circle problem): r=2 -> 13, r=5 -> 81, r=10 -> 317
    assert [int(inflate_mask(occ, r).sum()) for r in (1, 2, 5, 10)] == [5, 13, 81, 317]


@pytest.mark.parametrize("seed", range(4))
def test_inflate_random_masks_matches_brute_force(seed):
    rng = np.random.default_rng(seed)
    occ = rng.random((40, 48)) < 0.02
    occ[0, 0] = occ[-1, 5] = True  # obstacles on the border: disks clipped by the map edge
    for r in (1.0, 2.0, 2.9, 3.7):
        np.testing.assert_array_equal(inflate_mask(occ, r), brute_inflate(occ, r))


def test_inflate_edge_cases():
    occ = np.zeros((5, 5), bool)
    occ[2, 2] = True
    same = inflate_mask(occ, 0)
    np.testing.assert_array_equal(same, occ)
    assert same is not occ
    assert not inflate_mask(np.zeros((4, 4), bool), 3).any()
    with pytest.raises(ValueError):
        inflate_mask(occ, -1)
    with pytest.raises(ValueError):
        inflate_mask(occ, float("nan"))


def test_grid_inflate_uses_metres():
    occ = np.zeros((30, 30), bool)
    occ[15, 15] = True
    grid = OccupancyGrid(occ, 0.05, (1.0, 2.0), {"seed": 3})
    out = grid.inflate(0.1)  # 2 px
    np.testing.assert_array_equal(out.occupied, brute_inflate(occ, 2.0))
    assert out.resolution == 0.05 and out.origin == (1.0, 2.0)
    assert out.meta == {"seed": 3, "inflation_m": 0.1}
    assert grid.occupied.sum() == 1  # the original is untouched


def test_pixel_world_ros_convention():
    # tb3_sandbox-like: 384 x 384 at 0.05 m, origin (-10, -10) = lower-left corner of the map
    grid = OccupancyGrid(np.zeros((384, 384), bool), 0.05, (-10.0, -10.0))
    corners = grid.pixel_to_world(np.array([[-0.5, 383.5], [383.5, -0.5]]))
    np.testing.assert_allclose(corners, [[-10.0, -10.0], [9.2, 9.2]], atol=1e-12)
    # the lower-left pixel is the last row, first column; its centre is half a cell in
    np.testing.assert_allclose(grid.pixel_to_world([[0, 383]]), [[-9.975, -9.975]], atol=1e-12)
    np.testing.assert_allclose(grid.pixel_to_world([[0, 0]]), [[-9.975, 9.175]], atol=1e-12)
    # y grows upwards in the world and downwards in rows
    a, b = grid.pixel_to_world([[10, 10], [10, 20]])
    assert b[1] < a[1] and a[0] == b[0]


def test_pixel_world_round_trip():
    rng = np.random.default_rng(0)
    grid = OccupancyGrid(np.zeros((50, 70), bool), 0.1, (3.5, -7.25))
    pts = rng.uniform([-0.5, -0.5], [69.5, 49.5], size=(100, 2))
    np.testing.assert_allclose(grid.world_to_pixel(grid.pixel_to_world(pts)), pts, atol=1e-9)
    world = rng.uniform([3.5, -7.25], [10.5, -2.25], size=(100, 2))
    np.testing.assert_allclose(grid.pixel_to_world(grid.world_to_pixel(world)), world, atol=1e-9)
    assert grid.pixel_to_world([1.0, 2.0]).shape == (1, 2)


def test_grid_validation_and_views():
    with pytest.raises(MapFormatError):
        OccupancyGrid(np.zeros(5, bool))
    with pytest.raises(MapFormatError):
        OccupancyGrid(np.zeros((0, 3), bool))
    for bad in (0.0, -0.1, float("nan"), float("inf")):
        with pytest.raises(MapFormatError):
            OccupancyGrid(np.zeros((2, 2), bool), bad)
    grid = OccupancyGrid(np.array([[0, 1, 2]]), 1, (1, 2))
    assert grid.occupied.dtype == bool and grid.occupied.tolist() == [[False, True, True]]
    assert grid.origin == (1.0, 2.0) and isinstance(grid.origin[0], float)
    assert (grid.shape, grid.height, grid.width) == ((1, 3), 1, 3)
    free = grid.free
    free[:] = False
    assert grid.free.tolist() == [[True, False, False]]  # .free is a fresh array


def test_point_cell_and_as_point():
    assert point_cell((2.49, 3.5)) == (4, 2)
    assert point_cell((-0.5, -0.49)) == (0, 0)
    assert point_cell((-0.51, 0.0)) == (0, -1)
    assert as_point(np.array([1, 2])) == (1.0, 2.0)
    with pytest.raises(ValueError):
        as_point([1, 2, 3])


def test_check_point():
    free = np.ones((4, 6), bool)
    free[1, 2] = False
    assert check_point(free, (0, 0)) == (0.0, 0.0)
    assert check_point(free, np.array([5.4, 3.4]), "goal") == (5.4, 3.4)
    assert check_point(free, (-0.49, -0.49)) == (-0.49, -0.49)  # just inside pixel (0, 0)
    # a point on the map edge touches the off-map pixel beside it (DESIGN §2 closed squares)
    for p in [(-0.5, -0.5), (-0.51, 0), (0, -0.6), (5.5, 0), (0, 3.5), (100, 100)]:
        with pytest.raises(InvalidPointError, match="outside the 6x4 map") as e:
            check_point(free, p, "start")
        assert e.value.name == "start" and e.value.point == (float(p[0]), float(p[1]))
    # inside the blocked pixel (2, 1), or on its border (touching it)
    for p in [(2, 1), (2.4, 0.6), (1.6, 1.4), (1.5, 1.0), (2.0, 0.5), (2.5, 1.5)]:
        with pytest.raises(InvalidPointError, match="inside or touching an obstacle") as e:
            check_point(free, p, "goal")
        assert e.value.name == "goal" and "goal" in str(e.value)
    with pytest.raises(InvalidPointError, match="not finite"):
        check_point(free, (float("nan"), 1))
    with pytest.raises(InvalidPointError, match="not finite"):
        check_point(free, (1, float("inf")))
    with pytest.raises(InvalidPointError, match="not a valid"):
        check_point(free, (1, 2, 3))
    with pytest.raises(InvalidPointError, match="not a valid"):
        check_point(free, "ab")
    with pytest.raises(ValueError):  # InvalidPointError is a ValueError too
        check_point(free, (2, 1))
