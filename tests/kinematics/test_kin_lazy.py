"""The search's lazy collision lookups and the curve-length table (issue 20): the lazy per-(cell,
bin) validity answers exactly what the eager erosion maps answer, the grown exact check is the
exact check at margin 0 and only ever stricter with a margin, and the table holds OMPL's lengths
on and off its computed quadrant (the symmetries it fills in by)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from cprpn.kinematics.collision import (
    footprint_shape_px, free_run_lengths, grown_footprint_hits, kernel_run_table, lazy_valid, memo_get,
    new_memo, pose_collides, pose_valid_maps,
)
from cprpn.kinematics.curves import curve_length, curve_length_table
from cprpn.kinematics.robot import Footprint, robot_from_options

RES = 0.05


def _map(seed=0, n=60, density=0.04):
    rng = np.random.default_rng(seed)
    free = rng.random((n, n)) > density
    free[:, :2] = True
    return free


@pytest.mark.parametrize("fp", [Footprint.rectangle(0.5, 0.3, 0.1), Footprint.disk(0.12)], ids=["rect", "disk"])
def test_lazy_validity_equals_the_eager_maps(fp):
    free = _map()
    n_bins = 16
    eager = pose_valid_maps(free, fp, RES, n_bins)
    offsets, runs, kh = kernel_run_table(fp, RES, n_bins)
    runlen = free_run_lengths(free)
    memo = new_memo(*free.shape, n_bins)
    lazy = np.empty_like(eager)
    for b in range(n_bins):
        for r in range(free.shape[0]):
            for c in range(free.shape[1]):
                lazy[b, r, c] = lazy_valid(*memo, runlen, offsets, runs, kh, r, c, b)
    assert np.array_equal(lazy, eager)
    assert eager.any() and not eager.all()
    # remembered: a second pass reads the memo (same answers), and every cell was decided
    assert all(memo_get(memo[0], memo[1], r, c, b) != 0 for b in range(n_bins)
               for r in range(free.shape[0]) for c in range(free.shape[1]))
    assert lazy_valid(*memo, runlen, offsets, runs, kh, 5, 5, 3) == eager[3, 5, 5]


def test_a_full_memo_pool_stops_remembering_but_answers_the_same():
    fp = Footprint.rectangle(0.5, 0.3, 0.1)
    free = _map()
    eager = pose_valid_maps(free, fp, RES, 16)
    offsets, runs, kh = kernel_run_table(fp, RES, 16)
    runlen = free_run_lengths(free)
    index, pool, used = new_memo(*free.shape, 16)
    pool = pool[:2]  # room for two tiles only
    for r in range(free.shape[0]):
        for c in range(free.shape[1]):
            assert lazy_valid(index, pool, used, runlen, offsets, runs, kh, r, c, 5) == eager[5, r, c]
    assert used[0] == 2 and np.count_nonzero(index) == 2


def test_run_lengths_count_free_pixels_to_the_right():
    free = np.array([[1, 1, 0, 1], [0, 1, 1, 1]], bool)
    assert free_run_lengths(free).tolist() == [[2, 1, 0, 1], [0, 3, 2, 1]]


@pytest.mark.parametrize("fp", [Footprint.rectangle(0.5, 0.3, 0.08), Footprint.disk(0.12)], ids=["rect", "disk"])
def test_grown_check_is_exact_at_zero_margin_and_stricter_with_one(fp):
    free = _map(1, density=0.008)  # sparse: a 10 x 6 px footprint misses obstacles often
    shape = footprint_shape_px(fp, RES)
    rng = np.random.default_rng(2)
    hits = grown = 0
    for _ in range(400):
        x, y, th = rng.uniform(5, 55), rng.uniform(5, 55), rng.uniform(-math.pi, math.pi)
        exact = pose_collides(free, fp, RES, x, y, th)
        assert grown_footprint_hits(free, shape, x, y, th, 0.0) == exact
        wide = grown_footprint_hits(free, shape, x, y, th, 0.7)
        assert wide or not exact  # a grown footprint holds the footprint
        # every pose within the margin's reach of a free grown pose is free
        if not wide:
            for dx, dy in ((0.5, 0.0), (0.0, -0.5), (0.35, 0.35)):
                assert not pose_collides(free, fp, RES, x + dx, y + dy, th)
        hits += exact
        grown += wide
    assert 0 < hits < grown < 400


@pytest.mark.parametrize("model", ["car", "dubins"])
def test_curve_table_holds_ompl_lengths_everywhere(model, tmp_path, monkeypatch):
    monkeypatch.setenv("CPRPN_CACHE", str(tmp_path))
    r, n_bins, e = 4.0, 8, 6
    t = curve_length_table(model, r, n_bins, e)
    assert t.shape == (2 * e + 1, 2 * e + 1, n_bins) and not t.flags.writeable
    rng = np.random.default_rng(0)
    for _ in range(60):  # every quadrant, so the symmetry fill is checked too
        u, v, k = int(rng.integers(-e, e + 1)), int(rng.integers(-e, e + 1)), int(rng.integers(n_bins))
        # the table's frame is y up; the pixel poses curve_length takes are y down
        want = curve_length(model, r, (0.0, 0.0, 0.0), (float(u), float(-v), k * 2 * math.pi / n_bins))
        assert t[e + u, e + v, k] == pytest.approx(want, rel=1e-5, abs=1e-5)
    assert list(tmp_path.glob("curves/*.npy"))  # kept on disk
    from cprpn.kinematics import curves

    curves._TABLES.clear()  # a new process: read back from the cache file
    assert np.array_equal(curve_length_table(model, r, n_bins, e), t)


def test_robot_from_options_rules():
    assert robot_from_options("holonomic") is None
    car = robot_from_options("car", None, (0.5, 0.3))
    assert car.model == "car" and car.turning_radius_m == 0.5 and car.footprint.kind == "rectangle"
    assert robot_from_options("dubins", 0.8, None, 0.2).footprint.kind == "disk"
    assert car.to_dict()["footprint"] == {"kind": "rectangle", "length_m": 0.5, "width_m": 0.3, "offset_m": 0.0}
    from cprpn.errors import ConfigError

    for bad in (("holonomic", 0.5, None), ("holonomic", None, (0.5, 0.3)), ("car", -1.0, None),
                ("car", None, (0.5,)), ("tank", None, None)):
        with pytest.raises(ConfigError):
            robot_from_options(*bad, 0.2)
