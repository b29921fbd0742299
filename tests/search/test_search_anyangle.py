"""Any-angle search (cprpn.search.anyangle): Lazy Theta* and the exact visibility-graph optimum."""
import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from cprpn.errors import InvalidPointError
from cprpn.search.anyangle import corner_graph, theta_star, visibility_graph_shortest
from cprpn.search.astar import astar
from cprpn.search.geometry import los, path_collision_free, polyline_length


def _centre_vg(free: np.ndarray, start, goal, up: int = 1) -> float:
    """Brute force: shortest path whose vertices are any free pixel centres of the map refined
    ``up`` times (each pixel split into up x up), segments by line of sight. An upper bound on
    the continuous optimum that tightens as ``up`` grows."""
    fine = np.kron(free, np.ones((up, up), bool))
    w = fine.shape[1]
    cells = np.argwhere(fine)
    xs, ys = cells[:, 1].astype(float), cells[:, 0].astype(float)
    rows, cols, wts = [], [], []
    for a in range(len(cells)):
        for b in range(a + 1, len(cells)):
            if los(fine, xs[a], ys[a], xs[b], ys[b]):
                rows.append(a)
                cols.append(b)
                wts.append(np.hypot(xs[a] - xs[b], ys[a] - ys[b]))
    g = coo_matrix((wts, (rows, cols)), shape=(len(cells), len(cells))).tocsr()
    index = {(r, c): i for i, (r, c) in enumerate(map(tuple, cells))}
    off = (up - 1) / 2  # original pixel centre = centre of the refined block
    s = index[(int(start[1] * up + off), int(start[0] * up + off))]
    t = index[(int(goal[1] * up + off), int(goal[0] * up + off))]
    return float(dijkstra(g, directed=False, indices=s)[t]) / up


def _random_problem(rng, h, w, density):
    free = rng.random((h, w)) > density
    cells = np.argwhere(free)
    (r0, c0), (r1, c1) = cells[rng.choice(len(cells), size=2, replace=False)]
    return free, (float(c0), float(r0)), (float(c1), float(r1))


@pytest.mark.parametrize("seed", range(4))
def test_theta_star_valid_and_between_bounds(seed):
    rng = np.random.default_rng(seed)
    for _ in range(40):
        free, s, g = _random_problem(rng, *rng.integers(8, 40, size=2), rng.uniform(0.05, 0.4))
        grid = astar(free, s, g)
        res = theta_star(free, s, g)
        assert res.found == grid.found
        if not res.found:
            assert res.path.shape == (0, 2) and res.length == np.inf
            continue
        assert tuple(res.path[0]) == s and tuple(res.path[-1]) == g
        assert path_collision_free(free, res.path)
        assert res.length == pytest.approx(polyline_length(res.path), abs=1e-9)
        assert np.hypot(g[0] - s[0], g[1] - s[1]) - 1e-9 <= res.length <= grid.length + 1e-9


@pytest.mark.parametrize("seed", range(2))
def test_exact_optimum_against_brute_force(seed):
    """The corner visibility graph gives a valid path no longer than the best path through
    refined pixel centres (an upper bound on the optimum that tightens with refinement)."""
    rng = np.random.default_rng(100 + seed)
    checked = 0
    while checked < 3:
        free, s, g = _random_problem(rng, 8, 8, 0.22)
        if not astar(free, s, g).found:
            assert not visibility_graph_shortest(free, s, g).found
            continue
        checked += 1
        exact = visibility_graph_shortest(free, s, g)
        assert exact.found and path_collision_free(free, exact.path)
        assert tuple(exact.path[0]) == s and tuple(exact.path[-1]) == g
        centres = _centre_vg(free, s, g)
        fine = _centre_vg(free, s, g, up=3)
        theta = theta_star(free, s, g).length
        assert np.hypot(g[0] - s[0], g[1] - s[1]) - 1e-9 <= exact.length <= fine + 1e-5
        assert fine <= centres + 1e-9 and centres <= theta + 1e-9


def test_theta_star_close_to_exact_on_forest_maps():
    from cprpn.maps.forest import random_forest
    from cprpn.maps.grid import inflate_mask

    theta_ratio, grid_ratio = [], []
    for seed in range(3):
        free = ~inflate_mask(random_forest(seed, "dense", size_px=96).occupied, 1)
        graph = corner_graph(free)
        rng = np.random.default_rng(seed)
        cells = np.argwhere(free)
        while len(theta_ratio) < 5 * (seed + 1):
            (r0, c0), (r1, c1) = cells[rng.choice(len(cells), size=2, replace=False)]
            grid = astar(free, (c0, r0), (c1, r1))
            if np.hypot(r1 - r0, c1 - c0) < 50 or not grid.found:
                continue
            exact = visibility_graph_shortest(free, (c0, r0), (c1, r1), graph=graph)
            assert path_collision_free(free, exact.path)
            theta_ratio.append(theta_star(free, (c0, r0), (c1, r1)).length / exact.length)
            grid_ratio.append(grid.length / exact.length)
    assert min(theta_ratio) >= 1 - 1e-9 and max(theta_ratio) <= 1.06 and np.mean(theta_ratio) <= 1.03
    assert np.mean(grid_ratio) > np.mean(theta_ratio) + 0.02


def test_exact_optimum_known_cases():
    # One blocked pixel between start and goal: the optimum grazes two of its corners.
    free = np.ones((5, 5), bool)
    free[2, 2] = False
    res = visibility_graph_shortest(free, (0, 2), (4, 2))
    assert res.length == pytest.approx(2 * np.hypot(1.5, 0.5) + 1.0, abs=1e-5)
    assert path_collision_free(free, res.path)
    # Direct line of sight: a single segment.
    res = visibility_graph_shortest(free, (0, 0), (4, 1))
    assert res.path.tolist() == [[0, 0], [4, 1]] and res.length == pytest.approx(np.hypot(4, 1))
    # A wall of pixels touching only at corners has no passage, not even for any-angle paths.
    wall = ~np.eye(7, dtype=bool)
    for planner in (visibility_graph_shortest, theta_star, astar):
        assert not planner(wall, (6, 0), (0, 6)).found
    # A graph built for another mask is refused.
    with pytest.raises(ValueError):
        visibility_graph_shortest(free, (0, 0), (4, 4), graph=corner_graph(wall))


def test_corner_graph_reused_across_queries():
    rng = np.random.default_rng(5)
    free = rng.random((30, 30)) > 0.2
    graph = corner_graph(free)
    cells = np.argwhere(free)
    for _ in range(10):
        (r0, c0), (r1, c1) = cells[rng.choice(len(cells), size=2, replace=False)]
        a = visibility_graph_shortest(free, (c0, r0), (c1, r1), graph=graph)
        b = visibility_graph_shortest(free, (c0, r0), (c1, r1))
        assert a.found == b.found and (not a.found or a.length == pytest.approx(b.length, abs=1e-12))


def test_theta_star_never_longer_than_grid_optimum_regression():
    """Plain Lazy Theta* returns 10 + 3 sqrt(2) = 14.24 here, longer than the 8-connected
    optimum 14: it expands nodes whose corrected g exceeds the next key. Ours requeues them."""
    rows = ["...S....", "...##...", "........", "....#...", "........", "#...#...", ".......#",
            "........", "...##...", "#.....#.", "........", "........", "..#..G.."]
    free = np.array([[ch != "#" for ch in r] for r in rows])
    res = theta_star(free, (3, 0), (5, 12), shortcut=False)
    assert astar(free, (3, 0), (5, 12)).length == 14.0
    assert res.length <= 14.0 + 1e-12 and path_collision_free(free, res.path)


def test_open_map_is_one_segment():
    free = np.ones((50, 80), bool)
    res = theta_star(free, (3, 4), (77, 41))
    assert res.path.tolist() == [[3, 4], [77, 41]]
    assert res.length == pytest.approx(np.hypot(74, 37))
    one = theta_star(free, (3, 4), (3.3, 3.8))
    assert one.found and one.length == 0.0 and one.path.shape == (1, 2)


def test_theta_star_invalid_points():
    free = np.ones((6, 6), bool)
    free[1, 1] = False
    with pytest.raises(InvalidPointError) as e:
        theta_star(free, (1, 1), (5, 5))
    assert e.value.name == "start"
    with pytest.raises(InvalidPointError) as e:
        visibility_graph_shortest(free, (0, 0), (-1, 5))
    assert e.value.name == "goal"
