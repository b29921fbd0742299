"""The any-angle reference on 1 px corridor mazes and at sizes the whole-map graph cannot afford:
exact (the corner model cuts the staircase corners cell-centre Theta* cannot), equal to the
brute-force visibility graph, valid under the validator's rule; where a budget stops it, named
an upper bound with a sound lower bound, never the optimum."""
from __future__ import annotations

import numpy as np
import pytest

from cprpn.cli.demo_cmd import reference_text
from cprpn.planning.validate import validate_path
from cprpn.search.anyangle import corner_count, corner_graph, theta_star, visibility_graph_shortest
from cprpn.search.connectivity import reachable
from cprpn.search.visibility import EXACT, THETA, anyangle_reference


def maze(size: int, seed: int) -> np.ndarray:
    """A perfect maze (depth-first) with 1 px corridors and 1 px walls on an odd ``size``."""
    rng = np.random.default_rng(seed)
    free = np.zeros((size, size), dtype=bool)
    k = (size - 1) // 2
    seen = np.zeros((k, k), dtype=bool)
    seen[0, 0] = free[1, 1] = True
    stack = [(0, 0)]
    while stack:
        r, c = stack[-1]
        nbrs = [(r + dr, c + dc) for dr, dc in ((0, 1), (1, 0), (0, -1), (-1, 0))
                if 0 <= r + dr < k and 0 <= c + dc < k and not seen[r + dr, c + dc]]
        if not nbrs:
            stack.pop()
            continue
        r2, c2 = nbrs[rng.integers(len(nbrs))]
        seen[r2, c2] = free[2 * r2 + 1, 2 * c2 + 1] = free[r + r2 + 1, c + c2 + 1] = True
        stack.append((r2, c2))
    return free


def _pairs(free: np.ndarray, rng, n: int) -> list:
    cells = np.argwhere(free)
    out = []
    while len(out) < n:
        (r0, c0), (r1, c1) = cells[rng.integers(len(cells), size=2)]
        s, g = (float(c0), float(r0)), (float(c1), float(r1))
        if (r0, c0) != (r1, c1) and reachable(free, s, g):
            out.append((s, g))
    return out


def _sparse_random(seed: int) -> np.ndarray:
    return np.random.default_rng(seed).random((36, 36)) > 0.3


MAPS = [(f"maze-{size}-{seed}", maze(size, seed)) for size, seed in ((21, 0), (31, 1), (41, 2))] + \
       [(f"random-{seed}", _sparse_random(seed)) for seed in range(2)]


@pytest.mark.parametrize("name,free", MAPS, ids=[m[0] for m in MAPS])
def test_matches_the_brute_force_visibility_graph(name, free) -> None:
    graph = corner_graph(free)
    for s, g in _pairs(free, np.random.default_rng(len(name)), 6):
        ref = anyangle_reference(free, s, g)
        assert ref.exact and ref.kind == EXACT and ref.result.found
        assert validate_path(free, ref.result.path, s, g).ok
        assert ref.length == pytest.approx(visibility_graph_shortest(free, s, g, graph=graph).length,
                                           abs=1e-6)
        assert ref.lower_bound == ref.length


def test_corner_to_corner_maze_is_far_shorter_than_cell_centre_theta_star() -> None:
    free = maze(41, 2)
    s, g = (1, 1), (39, 39)
    ref = anyangle_reference(free, s, g)
    opt = visibility_graph_shortest(free, s, g)
    assert ref.exact and ref.length == pytest.approx(opt.length, abs=1e-6)
    assert theta_star(free, s, g).length / ref.length > 1.25  # cell centres cannot cut corners


def test_exact_beyond_the_old_corner_limit() -> None:
    # 21,000+ convex corners: the old reference fell back to Theta* (33 % long) above 20,000
    free = maze(351, 0)
    assert corner_count(free) > 20_000
    s, g = (1, 1), (349, 349)
    ref = anyangle_reference(free, s, g)
    assert ref.exact, ref.label
    assert validate_path(free, ref.result.path, s, g).ok
    assert ref.theta_length / ref.length > 1.3


def test_a_stopped_search_is_an_upper_bound_with_a_sound_lower_bound() -> None:
    free = maze(41, 2)
    s, g = (1, 1), (39, 39)
    opt = anyangle_reference(free, s, g)
    for work in (0, 1_000, 10_000):
        ref = anyangle_reference(free, s, g, max_work=work)
        assert ref.kind == THETA and not ref.exact
        assert np.hypot(38, 38) <= ref.lower_bound <= opt.length + 1e-9 <= ref.length + 1e-9
        assert validate_path(free, ref.result.path, s, g).ok
        assert "upper bound" in ref.label and "not the optimum" in ref.label
        assert "near-optimal" not in ref.label
        assert f"{ref.lower_bound:.3f}" in ref.label
    assert anyangle_reference(free, s, g, max_work=10_000).lower_bound > \
        anyangle_reference(free, s, g, max_work=0).lower_bound  # more work, more proved
    too_big = anyangle_reference(free, s, g, max_corners=0)  # not searched: straight line only
    assert too_big.kind == THETA and too_big.lower_bound == pytest.approx(np.hypot(38, 38))


def test_demo_line_gives_a_ratio_to_the_optimum_only_when_exact() -> None:
    free = maze(41, 2)
    s, g = (1, 1), (39, 39)
    exact = anyangle_reference(free, s, g)
    line = reference_text(exact.length * 1.01, exact)
    assert line.startswith("exact any-angle optimum") and line.endswith("-> ratio 1.010")
    bound = anyangle_reference(free, s, g, max_work=1_000)
    path = exact.length * 1.01  # a path shorter than the Theta* bound: its ratio to it is < 1
    line = reference_text(path, bound)
    assert "-> ratio" not in line and "near-optimal" not in line
    assert "upper bound" in line and f"{path / bound.length:.3f}" in line
    lo, hi = path / bound.length, path / bound.lower_bound
    assert f"ratio to the optimum in [{lo:.3f}, {hi:.3f}]" in line
    assert lo < 1 < hi  # the true ratio (1.01) lies in the printed range
