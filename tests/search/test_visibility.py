"""The exact any-angle reference of one query (cprpn.search.visibility): optimal, valid under the
validator's rule, never longer than Theta* or the region planner, honest when it falls back."""
from __future__ import annotations

import numpy as np
import pytest

from cprpn.maps.forest import random_forest
from cprpn.planning.problem import Problem
from cprpn.planning.registry import get_planner
from cprpn.planning.validate import validate_path
from cprpn.search.anyangle import theta_star, visibility_graph_shortest
from cprpn.search.astar import astar
from cprpn.search.connectivity import reachable
from cprpn.search.visibility import (EXACT, THETA, anyangle_reference,
                                     bounded_visibility_shortest)


def _random_blocks(seed: int, size: int = 48) -> np.ndarray:
    """Random rectangles and single pixels: many corners, narrow gaps, diagonal pinches."""
    rng = np.random.default_rng(seed)
    free = rng.random((size, size)) > 0.08
    for _ in range(12):
        r, c = rng.integers(0, size - 6, 2)
        h, w = rng.integers(1, 7, 2)
        free[r:r + h, c:c + w] = False
    return free


def _maps():
    for seed in range(4):
        yield f"blocks-{seed}", _random_blocks(seed)
    yield "forest-64", random_forest(200_000, "dense", size_px=64).inflate().free


def _pairs(free: np.ndarray, rng, n: int) -> list:
    cells = np.argwhere(free)
    out = []
    while len(out) < n:
        (r0, c0), (r1, c1) = cells[rng.integers(len(cells), size=2)]
        s, g = (float(c0), float(r0)), (float(c1), float(r1))
        if np.hypot(r1 - r0, c1 - c0) >= free.shape[0] / 3 and reachable(free, s, g):
            out.append((s, g))
    return out


CASES = [(name, free, s, g) for k, (name, free) in enumerate(_maps())
         for s, g in _pairs(free, np.random.default_rng(k), 3)]


@pytest.mark.parametrize("name,free,s,g", CASES, ids=[f"{c[0]}-{i}" for i, c in enumerate(CASES)])
def test_reference_is_valid_optimal_and_never_beaten(name, free, s, g) -> None:
    ref = anyangle_reference(free, s, g)
    assert ref.exact and ref.kind == EXACT and ref.result.found
    rep = validate_path(free, ref.result.path, s, g)  # the bench's own validator accepts it
    assert rep.ok, rep
    # the whole-map visibility graph (an independent build of the same graph) agrees
    assert ref.length == pytest.approx(visibility_graph_shortest(free, s, g).length, abs=1e-6)
    # no valid path of another planner is shorter: Theta*, 8-connected A*, the region planner
    assert ref.length <= theta_star(free, s, g).length + 1e-9
    assert ref.length <= astar(free, s, g).length + 1e-9
    region = get_planner("region").solve(Problem(free, s, g))
    assert region.success and validate_path(free, region.path, s, g).ok
    assert ref.length <= region.length_px + 1e-6


def test_exact_beats_theta_star_where_theta_star_is_not_optimal() -> None:
    gaps = [anyangle_reference(free, s, g) for _, free, s, g in CASES]
    assert max(r.theta_length / r.length for r in gaps) > 1.01  # Theta* is measurably off


def test_falls_back_to_theta_star_and_says_so() -> None:
    _, free, s, g = next(c for c in CASES if anyangle_reference(c[1], c[2], c[3]).corners > 0)
    ref = anyangle_reference(free, s, g, max_corners=0)
    theta = theta_star(free, s, g)
    assert ref.kind == THETA and not ref.exact and ref.corners > 0
    assert ref.length == pytest.approx(theta.length) and np.array_equal(ref.result.path, theta.path)


def test_trivial_unreachable_and_too_short_bounds() -> None:
    free = np.ones((9, 9), dtype=bool)
    ref = anyangle_reference(free, (1, 1), (7, 5))  # straight line: no corner needed
    assert ref.exact and ref.corners == 0 and ref.length == pytest.approx(np.hypot(6, 4))
    free[:, 4] = False  # a full wall: no path
    ref = anyangle_reference(free, (1, 1), (7, 5))
    assert not ref.result.found and ref.exact  # "no path" is known exactly
    free[0, 4] = True  # a gap at the top: the bound decides
    res, _ = bounded_visibility_shortest(free, (1, 1), (7, 5), bound=8.0)
    assert res is not None and not res.found  # no path is that short
    res, _ = bounded_visibility_shortest(free, (1, 1), (7, 5), bound=100.0)
    assert res.found and validate_path(free, res.path, (1, 1), (7, 5)).ok
