"""Supercover line of sight, path checks and rasterisation (cprpn.search.geometry)."""
from fractions import Fraction

import numpy as np
import pytest

from cprpn.errors import MapFormatError
from cprpn.search.geometry import (
    first_blocked_segment, line_of_sight, los, los_centres, path_cells, path_collision_free, polyline_length,
    supercover_cells,
)


def _cellset(p0, p1) -> set[tuple[int, int]]:
    return {tuple(map(int, rc)) for rc in supercover_cells(p0, p1)}


def _clip_len(p0, p1, r, c) -> float:
    """Length of segment p0-p1 inside the closed square of pixel (r, c); -1 if it misses."""
    (x0, y0), (x1, y1) = p0, p1
    t0, t1 = 0.0, 1.0
    for d, lo, hi, a in ((x1 - x0, c - 0.5, c + 0.5, x0), (y1 - y0, r - 0.5, r + 0.5, y0)):
        if d == 0:
            if not lo <= a <= hi:
                return -1.0
            continue
        ta, tb = sorted(((lo - a) / d, (hi - a) / d))
        t0, t1 = max(t0, ta), min(t1, tb)
    return -1.0 if t0 > t1 else (t1 - t0) * float(np.hypot(x1 - x0, y1 - y0))


def _exact_cells(p0, p1) -> set[tuple[int, int]]:
    """Brute force with exact rationals: every pixel whose closed square meets the segment."""
    (x0, y0), (x1, y1) = [(Fraction(x), Fraction(y)) for x, y in (p0, p1)]
    half = Fraction(1, 2)
    out = set()
    for r in range(int(np.floor(min(y0, y1))) - 1, int(np.ceil(max(y0, y1))) + 2):
        for c in range(int(np.floor(min(x0, x1))) - 1, int(np.ceil(max(x0, x1))) + 2):
            t0, t1 = Fraction(0), Fraction(1)
            ok = True
            for d, lo, hi, a in ((x1 - x0, c - half, c + half, x0), (y1 - y0, r - half, r + half, y0)):
                if d == 0:
                    ok &= lo <= a <= hi
                    continue
                ta, tb = sorted(((lo - a) / d, (hi - a) / d))
                t0, t1 = max(t0, ta), min(t1, tb)
            if ok and t0 <= t1:
                out.add((r, c))
    return out


def test_corner_rule_explicit_cases():
    # A diagonal move between pixel centres passes exactly through a corner: all four pixels.
    assert _cellset((0, 0), (1, 1)) == {(0, 0), (0, 1), (1, 0), (1, 1)}
    assert _cellset((1, 0), (0, 1)) == {(0, 0), (0, 1), (1, 0), (1, 1)}
    # (0,0) -> (3,3) hits three corners: the diagonal band of width 3.
    assert _cellset((0, 0), (3, 3)) == {(r, c) for r in range(4) for c in range(4) if abs(r - c) <= 1}
    # A knight move crosses the edge between rows 0 and 1 in the middle of column 1.
    assert _cellset((0, 0), (2, 1)) == {(0, 0), (0, 1), (1, 1), (1, 2)}
    # (0,0) -> (1,3) passes through corner (0.5, 1.5): pixels (1,0),(1,1),(2,0),(2,1) all touched.
    assert _cellset((0, 0), (1, 3)) >= {(1, 0), (1, 1), (2, 0), (2, 1)}
    # Straight moves touch only their own row; a point touches its own pixel.
    assert _cellset((0, 2), (3, 2)) == {(2, 0), (2, 1), (2, 2), (2, 3)}
    assert _cellset((4, 5), (4, 5)) == {(5, 4)}
    # An end point exactly on a pixel edge touches both pixels; one on a corner, all four.
    assert _cellset((0.5, 0), (0.5, 0)) == {(0, 0), (0, 1)}
    assert _cellset((0.5, 0.5), (0.5, 0.5)) == {(0, 0), (0, 1), (1, 0), (1, 1)}
    # A segment running along a pixel edge touches both sides.
    assert _cellset((0, 0.5), (2, 0.5)) == {(r, c) for r in (0, 1) for c in (0, 1, 2)}


def test_corner_blocks_line_of_sight():
    free = np.ones((3, 3), bool)
    free[0, 1] = False
    assert not line_of_sight(free, (0, 0), (1, 1))        # grazes blocked (0,1) at its corner
    assert line_of_sight(free, (0, 1), (1, 2)) is True    # the other diagonal is clear
    assert not line_of_sight(free, (0, 0), (2, 0.5))      # crosses blocked (0,1) at (1, 0.25)
    assert line_of_sight(free, (0, 2), (2, 2))
    assert not line_of_sight(free, (0, 0), (-1, 0))       # leaves the map
    assert not line_of_sight(free, (0, 0), (0, 2.6))
    assert not line_of_sight(free, (0, 0), (float("nan"), 1))
    assert not line_of_sight(free, (0, 0), (1e300, 1))


@pytest.mark.parametrize("seed", [0, 1])
def test_cells_match_exact_rational_brute_force(seed):
    rng = np.random.default_rng(seed)
    for _ in range(100):
        # Pixel centres, half-integers (corners, edges) and a few generic floats.
        kind = rng.integers(3)
        if kind == 0:
            p0, p1 = rng.integers(-2, 12, size=(2, 2)).astype(float)
        elif kind == 1:
            p0, p1 = rng.integers(-4, 24, size=(2, 2)) / 2.0
        else:
            p0, p1 = rng.uniform(-2, 12, size=(2, 2))
        p0, p1 = tuple(map(float, p0)), tuple(map(float, p1))
        assert _cellset(p0, p1) == _exact_cells(p0, p1), (p0, p1)
        assert _cellset(p0, p1) == _cellset(p1, p0)


def test_cells_agree_with_dense_sampling():
    """Sampling every 0.01 px finds the same pixels, except pixels the segment clips by less
    than the step (which sampling can miss, and the supercover must still include)."""
    rng = np.random.default_rng(7)
    for _ in range(200):
        p0, p1 = rng.uniform(0, 30, size=(2, 2))
        n = int(np.ceil(np.hypot(*(p1 - p0)) / 0.01)) + 1
        t = np.linspace(0, 1, n)[:, None]
        pts = p0 + t * (p1 - p0)
        sampled = set(zip(np.floor(pts[:, 1] + 0.5).astype(int), np.floor(pts[:, 0] + 0.5).astype(int)))
        cover = _cellset(tuple(p0), tuple(p1))
        assert sampled <= cover
        for r, c in cover - sampled:
            assert 0 <= _clip_len(tuple(p0), tuple(p1), r, c) < 0.011


def test_line_of_sight_is_all_touched_cells_free():
    rng = np.random.default_rng(3)
    free = rng.random((20, 24)) > 0.15
    for _ in range(400):
        p0, p1 = rng.uniform(-1.5, 25, size=(2, 2))
        cells = supercover_cells(p0, p1)
        inside = ((cells[:, 0] >= 0) & (cells[:, 0] < 20) & (cells[:, 1] >= 0) & (cells[:, 1] < 24)).all()
        expect = bool(inside and free[cells[:, 0], cells[:, 1]].all())
        assert line_of_sight(free, p0, p1) == expect


@pytest.mark.parametrize("density", [0.02, 0.1, 0.3])
def test_integer_walk_equals_general_line_of_sight(density):
    """Theta*'s exact integer walk between pixel centres gives the same answers as los()."""
    rng = np.random.default_rng(int(density * 100))
    free = rng.random((30, 40)) > density
    seg = np.column_stack([rng.integers(0, 40, 3000), rng.integers(0, 30, 3000),
                           rng.integers(0, 40, 3000), rng.integers(0, 30, 3000)])
    seg[::3, 3] = seg[::3, 1]   # plenty of horizontal and vertical segments
    seg[1::3, 2] = seg[1::3, 0]
    for c0, r0, c1, r1 in seg:
        assert los_centres(free, c0, r0, c1, r1) == los(free, float(c0), float(r0), float(c1), float(r1))
    for k in range(25):  # exact diagonals through a run of corners
        c0, r0 = rng.integers(0, 20, 2)
        d = rng.integers(1, 10)
        x0, y0, x1, y1 = float(c0), float(r0), float(c0 + d), float(r0 + d)
        assert los_centres(free, c0, r0, c0 + d, r0 + d) == los(free, x0, y0, x1, y1)


def test_grid_moves_and_corner_cuts():
    """Every 8-connected move allowed by the no-corner-cutting rule has line of sight, and a
    diagonal that cuts a blocked corner has none: the two rules agree."""
    rng = np.random.default_rng(11)
    free = rng.random((12, 12)) > 0.3
    for r in range(1, 11):
        for c in range(1, 11):
            if not free[r, c]:
                continue
            for dr in (-1, 0, 1):
                for dc in (-1, 0, 1):
                    if not free[r + dr, c + dc]:
                        continue
                    allowed = free[r + dr, c] and free[r, c + dc]
                    assert line_of_sight(free, (c, r), (c + dc, r + dr)) == bool(allowed)


def test_path_checks():
    free = np.ones((6, 6), bool)
    free[2, 2] = False
    clear = np.array([[0, 0], [5, 0], [5, 5]], float)
    assert path_collision_free(free, clear)
    assert first_blocked_segment(free, clear) == -1
    through = np.array([[0, 0], [1, 0], [3, 3], [5, 5]], float)  # (1,0)->(3,3) crosses (2,2)
    assert not path_collision_free(free, through)
    assert first_blocked_segment(free, through) == 1
    assert not path_collision_free(free, np.array([[2.0, 2.0]]))   # a lone blocked vertex
    assert first_blocked_segment(free, np.array([[2.0, 2.0]])) == 0
    assert path_collision_free(free, np.array([[4.0, 4.0]]))
    assert not path_collision_free(free, np.zeros((0, 2)))
    assert first_blocked_segment(free, np.array([[0, 0], [1, 0], [np.nan, 1]])) == 1
    assert first_blocked_segment(free, np.array([[0, 0], [-1e200, 0]])) == 0
    assert not path_collision_free(free, np.array([[0, 0], [9, 0]], float))  # leaves the map
    with pytest.raises(ValueError):
        path_collision_free(free, np.zeros((3, 3)))
    with pytest.raises(MapFormatError):
        line_of_sight(np.ones(5, bool), (0, 0), (1, 1))


def test_polyline_length_and_path_cells():
    p = np.array([[0, 0], [3, 4], [3, 6]], float)
    assert polyline_length(p) == pytest.approx(7.0)
    assert polyline_length(p[:1]) == 0.0
    cells = path_cells(p)
    assert {tuple(rc) for rc in cells} == _cellset((0, 0), (3, 4)) | _cellset((3, 4), (3, 6))
    assert len(cells) == len({tuple(rc) for rc in cells})
