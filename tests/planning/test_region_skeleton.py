"""The skeleton roadmap: Guo-Hall thinning from a cell list, and Dijkstra over the node list."""
from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage, sparse
from scipy.sparse.csgraph import dijkstra
from skimage.morphology import thin

from cprpn.data.encoding import corridor_mask
from cprpn.errors import ConfigError
from cprpn.maps.forest import random_forest
from cprpn.planning.skeleton import skeleton_nodes, skeleton_of, skeleton_route
from cprpn.search.anyangle import theta_star

EIGHT = np.ones((3, 3), bool)


def _corridor():
    """The 4 px corridor of a Theta* path between opposite corners of a 128 px forest."""
    free = random_forest(0, size_px=128).inflate(0.05).free
    labels, _ = ndimage.label(free)
    cells = np.argwhere(labels == np.argmax(np.bincount(labels.ravel())[1:]) + 1)
    (r0, c0), (r1, c1) = cells[np.argmin(cells.sum(axis=1))], cells[np.argmax(cells.sum(axis=1))]
    ref = theta_star(free, (c0, r0), (c1, r1))
    assert ref.found
    return corridor_mask(free, ref.path, 4.0)


def test_thin_matches_skimage_thin_from_any_cell_order():
    rng = np.random.default_rng(3)
    for i in range(60):
        h, w = rng.integers(4, 48, size=2)
        m = rng.random((h, w)) < rng.uniform(0.3, 0.9)
        if i % 2:
            m = ndimage.binary_closing(m)
        want = thin(m)
        assert np.array_equal(skeleton_of(m, "thin"), want)
        nodes = skeleton_nodes(m, "thin", rng.permutation(np.flatnonzero(m)))
        assert np.array_equal(nodes, np.flatnonzero(want))
    corridor = _corridor()
    sk = skeleton_of(corridor, "thin")
    assert ndimage.label(sk, structure=EIGHT)[1] == ndimage.label(corridor, structure=EIGHT)[1]
    assert sk.sum() < 0.3 * corridor.sum()


def test_other_methods_and_bad_name():
    corridor = _corridor()
    for method in ("skeletonize", "medial_axis"):
        assert np.array_equal(skeleton_nodes(corridor, method), np.flatnonzero(skeleton_of(corridor, method)))
    with pytest.raises(ConfigError):
        skeleton_of(corridor, "voronoi")


def test_skeleton_route_is_a_shortest_8_neighbour_path():
    sk = skeleton_of(_corridor(), "thin")
    h, w = sk.shape
    nodes = np.flatnonzero(sk)
    # reference: the same graph for scipy (8-neighbour steps of cost 1 or sqrt 2)
    idx = {int(v): i for i, v in enumerate(nodes)}
    rows, cols, vals = [], [], []
    for i, v in enumerate(nodes):
        r, c = divmod(int(v), w)
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                j = idx.get((r + dr) * w + c + dc) if 0 <= r + dr < h and 0 <= c + dc < w else None
                if (dr or dc) and j is not None:
                    rows.append(i), cols.append(j), vals.append(np.hypot(dr, dc))
    dist = dijkstra(sparse.csr_matrix((vals, (rows, cols)), shape=(len(nodes),) * 2), indices=0)
    rng = np.random.default_rng(0)
    for b in rng.integers(len(nodes), size=10):
        route = skeleton_route(nodes, w, h, 0, int(b))
        if not np.isfinite(dist[b]):
            assert len(route) == 0
            continue
        rc = np.stack(np.divmod(nodes[route], w), axis=1)
        steps = np.abs(np.diff(rc, axis=0))
        assert route[0] == 0 and route[-1] == b and (steps.max(initial=0) <= 1)
        assert np.hypot(*steps.T).sum() == pytest.approx(dist[b])
