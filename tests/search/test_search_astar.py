"""Exact 8-connected grid search (cprpn.search.astar) against external and brute-force truth."""
from pathlib import Path

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from cprpn.errors import InvalidPointError
from cprpn.search.astar import astar, distance_field
from cprpn.search.connectivity import free_components, reachable
from cprpn.search.geometry import path_collision_free, polyline_length




def _grid_graph(free: np.ndarray):
    """Sparse adjacency of the Moving AI graph: 8-connected, sqrt(2) diagonals, no corner
    cutting, built independently of the code under test."""
    h, w = free.shape
    rows, cols, wts = [], [], []
    for r in range(h):
        for c in range(w):
            if not free[r, c]:
                continue
            for dr in (-1, 0, 1):
                for dc in (-1, 0, 1):
                    rr, cc = r + dr, c + dc
                    if (dr, dc) == (0, 0) or not (0 <= rr < h and 0 <= cc < w) or not free[rr, cc]:
                        continue
                    if dr and dc and not (free[r, cc] and free[rr, c]):
                        continue
                    rows.append(r * w + c)
                    cols.append(rr * w + cc)
                    wts.append(np.sqrt(2.0) if dr and dc else 1.0)
    return coo_matrix((wts, (rows, cols)), shape=(h * w, h * w)).tocsr()


def _check_grid_path(free, res, start, goal):
    p = res.path
    assert p.shape[1] == 2 and p.dtype == float
    assert tuple(p[0]) == start and tuple(p[-1]) == goal
    steps = np.abs(np.diff(p, axis=0))
    assert (steps.max(axis=1) == 1).all()                    # one 8-connected move at a time
    assert path_collision_free(free, p)                       # which implies no corner cutting
    assert res.length == pytest.approx(polyline_length(p), abs=1e-9)


def test_movingai_scenarios_every_row(shared_maps):
    movingai = shared_maps / "movingai"
    from cprpn.maps.io import load_map, load_scen

    free = load_map(movingai / "rmtst01.map").free
    rows = load_scen(movingai / "rmtst01.map.scen")
    assert len(rows) == 470
    n_unreachable = 0
    for row in rows:
        res = astar(free, row.start, row.goal)
        if not row.reachable:
            n_unreachable += 1
            assert not res.found and res.path.shape == (0, 2) and res.length == np.inf
            continue
        assert res.found, row
        # The file prints lengths with 6 significant digits.
        assert float(f"{res.length:.6g}") == row.optimal_length, (row, res.length)
        _check_grid_path(free, res, row.start, row.goal)
    assert n_unreachable > 0


@pytest.mark.parametrize("seed", range(6))
def test_astar_and_distance_field_equal_brute_force_dijkstra(seed):
    rng = np.random.default_rng(seed)
    h, w = rng.integers(6, 30, size=2)
    free = rng.random((h, w)) > rng.uniform(0.1, 0.45)
    cells = np.argwhere(free)
    truth = dijkstra(_grid_graph(free), indices=[r * w + c for r, c in cells[:3]])
    for k, (r, c) in enumerate(cells[:3]):
        field = distance_field(free, (c, r))
        np.testing.assert_allclose(field.ravel(), truth[k], rtol=0, atol=1e-9)
        for gr, gc in cells[rng.integers(len(cells), size=15)]:
            res = astar(free, (c, r), (gc, gr))
            best = truth[k, gr * w + gc]
            assert res.found == np.isfinite(best)
            assert reachable(free, (c, r), (gc, gr)) == np.isfinite(best)
            if res.found:
                assert res.length == pytest.approx(best, abs=1e-9)
                _check_grid_path(free, res, (float(c), float(r)), (float(gc), float(gr)))
                # A weighted heuristic stays within its bound and never beats the optimum.
                wres = astar(free, (c, r), (gc, gr), heuristic_weight=2.0)
                assert best - 1e-9 <= wres.length <= 2.0 * best + 1e-9


def test_open_map_straight_and_few_expansions():
    free = np.ones((200, 300), bool)
    res = astar(free, (5, 7), (290, 150))
    dx, dy = 285, 143
    assert res.length == pytest.approx(dy * np.sqrt(2) + (dx - dy), abs=1e-9)
    # Exact tie handling: the search walks one optimal path instead of the whole parallelogram
    # of equally good cells (285 x 143).
    assert res.expanded < 2 * (dx + 1)


def test_start_equals_goal_and_rounding():
    free = np.ones((5, 5), bool)
    res = astar(free, (2.2, 3.4), (1.6, 2.6))
    assert res.found and res.length == 0.0 and res.path.tolist() == [[2.0, 3.0]]


def test_invalid_points_and_unreachable():
    free = np.ones((8, 8), bool)
    free[:, 4] = False
    with pytest.raises(InvalidPointError) as e:
        astar(free, (4, 1), (0, 0))
    assert e.value.name == "start"
    with pytest.raises(InvalidPointError) as e:
        astar(free, (0, 0), (8.7, 1))
    assert e.value.name == "goal"
    with pytest.raises(InvalidPointError) as e:
        distance_field(free, (4, 4))
    assert e.value.name == "source"
    res = astar(free, (0, 0), (7, 7))
    assert not res.found and res.path.shape == (0, 2) and res.length == np.inf
    assert not reachable(free, (0, 0), (7, 7))
    field = distance_field(free, (0, 0))
    assert np.isinf(field[:, 4:]).all() and np.isfinite(field[:, :4]).all()
    labels, n = free_components(free)
    assert n == 2 and labels[0, 0] != labels[7, 7] and (labels[:, 4] == 0).all()


def test_diagonal_gap_is_not_a_passage():
    # Two blocked pixels touching at a corner: the 8-connected diagonal through it is cut.
    free = np.ones((2, 2), bool)
    free[0, 1] = free[1, 0] = False
    assert not astar(free, (0, 0), (1, 1)).found
    labels, n = free_components(free)
    assert n == 2
