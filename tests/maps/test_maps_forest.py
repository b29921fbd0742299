"""Random forest generator: deterministic, the paper's geometry, exact rasterisation; and the
generate-maps command."""
from __future__ import annotations

import hashlib
import math

import numpy as np
import pytest

from cprpn.cli import main as cli_main
from cprpn.errors import ConfigError
from cprpn.maps import DENSITIES, FOREST_VERSION, load_map, random_forest
from cprpn.maps import forest

# Computed once from FOREST_VERSION 1; a change here means every dataset seed changed meaning.
SHA_DENSE_0_480 = "0153929443bd0417b462bc6a633e4a6e55c2d904d9263a444f4fec38a1fa8a9b"
SHA_SPARSE_7_96 = "007367b4363d8c384649604594b6901e5c0fceb2b0f20345efe15e58c98b2f3e"


def sha(grid) -> str:
    return hashlib.sha256(grid.occupied.tobytes()).hexdigest()


def test_fixed_seeds_give_the_recorded_maps():
    assert FOREST_VERSION == 1
    g = random_forest(0)
    assert sha(g) == SHA_DENSE_0_480 and int(g.occupied.sum()) == 65383
    assert sha(random_forest(7, "sparse", size_px=96)) == SHA_SPARSE_7_96


def test_same_seed_same_map_different_seeds_differ():
    a, b = random_forest(11, size_px=96), random_forest(11, size_px=96)
    np.testing.assert_array_equal(a.occupied, b.occupied)
    maps = [random_forest(s, size_px=96).occupied for s in range(6)]
    assert len({m.tobytes() for m in maps}) == 6


def test_densities_use_independent_streams():
    dense, sparse = random_forest(5, "dense", 96), random_forest(5, "sparse", 96)
    n = DENSITIES["sparse"][0]
    # a sparse map must not be the first obstacles of the dense map with the same seed
    assert not np.allclose(dense.meta["circles_px"][:n, :2], sparse.meta["circles_px"][:, :2])
    assert not np.array_equal(dense.occupied | sparse.occupied, dense.occupied)


def test_constants_follow_the_paper():
    assert DENSITIES == {"dense": (70, 30), "sparse": (25, 10)}
    assert (forest.MAP_SIZE_PX, forest.RESOLUTION_M) == (480, 0.05)
    assert (forest.CIRCLE_RADIUS_M, forest.SQUARE_SIDE_M) == (0.75, 1.5)
    assert forest.CENTRE_RANGE_M == (0.5, 23.5)


def test_shape_meta_and_geometry():
    g = random_forest(2, "sparse")
    assert g.shape == (480, 480) and g.resolution == 0.05 and g.origin == (0.0, 0.0)
    m = g.meta
    assert (m["seed"], m["density"], m["forest_version"], m["size_px"]) == (2, "sparse", 1, 480)
    assert (m["n_circles"], m["n_squares"]) == (25, 10) and "inflation_m" not in m
    assert not m["unknown"].any() and m["unknown"].shape == (480, 480)
    circles, squares = m["circles_px"], m["squares_px"]
    assert circles.shape == (25, 3) and squares.shape == (10, 4)
    assert np.all(circles[:, 2] == 15.0) and np.all(squares[:, 2] == 30.0)
    # centres uniform in [0.5, 23.5] m = [10, 470] px in the corner frame (pixel centres at +0.5)
    centres = np.vstack([circles[:, :2], squares[:, :2]]) + 0.5
    assert centres.min() >= 10 and centres.max() <= 470
    assert np.all((squares[:, 3] >= 0) & (squares[:, 3] < math.pi / 2))
    small = random_forest(2, "sparse", size_px=96, resolution=0.25)
    assert small.shape == (96, 96) and small.resolution == 0.25
    assert np.all(small.meta["circles_px"][:, 2] == 3.0) and np.all(small.meta["squares_px"][:, 2] == 6.0)
    # resolution only labels metres: the pixels are those of the 0.05 m map of the same size
    np.testing.assert_array_equal(small.occupied, random_forest(2, "sparse", size_px=96).occupied)


def test_draw_order_is_the_documented_one():
    # doubles from PCG64 seeded with SeedSequence(seed, spawn_key=(density index,)): circle
    # (x, y) pairs first, then (x, y, angle) per square; Generator.random gives the same doubles
    seed, size = 9, 96
    nc, ns = DENSITIES["dense"]
    rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed, spawn_key=(0,))))
    u = rng.random(2 * nc + 3 * ns)
    lo, hi = 10 * size / 480, 470 * size / 480
    g = random_forest(seed, "dense", size)
    np.testing.assert_array_equal(g.meta["circles_px"][:, :2] + 0.5,
                                  lo + (hi - lo) * u[:2 * nc].reshape(nc, 2))
    sq = u[2 * nc:].reshape(ns, 3)
    np.testing.assert_array_equal(g.meta["squares_px"][:, :2] + 0.5, lo + (hi - lo) * sq[:, :2])
    np.testing.assert_array_equal(g.meta["squares_px"][:, 3], sq[:, 2] * (math.pi / 2))


def _reference_raster(g) -> np.ndarray:
    """The documented rule, one obstacle at a time over the whole map (slow, obviously right)."""
    h, w = g.shape
    rr, cc = np.mgrid[:h, :w].astype(float)  # pixel centres at integers
    expect = np.zeros((h, w), bool)
    for x, y, r in g.meta["circles_px"]:
        expect |= (cc - x) ** 2 + (rr - y) ** 2 <= r * r
    for x, y, side, th in g.meta["squares_px"]:
        a = math.cos(th) * (cc - x) + math.sin(th) * (rr - y)
        b = -math.sin(th) * (cc - x) + math.cos(th) * (rr - y)
        expect |= (np.abs(a) <= side / 2) & (np.abs(b) <= side / 2)
    return expect


@pytest.mark.parametrize("seed,density", [(0, "dense"), (1, "sparse"), (4, "dense")])
def test_rasterisation_is_exact_pixel_centre_geometry(seed, density):
    g = random_forest(seed, density, size_px=96)
    np.testing.assert_array_equal(g.occupied, _reference_raster(g))


def test_blocked_fractions():
    dense = [random_forest(s, "dense").occupied.mean() for s in range(8)]
    sparse = [random_forest(s, "sparse").occupied.mean() for s in range(8)]
    assert 0.26 <= np.mean(dense) <= 0.30  # MPT: about 28 %
    assert all(0.22 <= f <= 0.34 for f in dense)
    assert 0.09 <= np.mean(sparse) <= 0.13 and max(sparse) < min(dense)
    small = [random_forest(s, "dense", size_px=96).occupied.mean() for s in range(16)]
    assert abs(np.mean(small) - np.mean(dense)) < 0.02  # scaled maps keep the density


# ------------------------------------------------------------------- keep_scale (large maps)

SHA_KEEP_400000_1024 = "f3c9dc176265adf4611740002abcbd83f96b4db2168071326faf84f6a53e424d"


def test_keep_scale_at_480_is_the_default_map():
    for seed, density in ((0, "dense"), (3, "sparse")):
        a = random_forest(seed, density)
        b = random_forest(seed, density, keep_scale=True)
        np.testing.assert_array_equal(a.occupied, b.occupied)
        assert b.meta["keep_scale"] is True and "keep_scale=True" in b.meta["source"]
        assert a.meta["keep_scale"] is False


def test_keep_scale_keeps_obstacle_size_and_count_per_area():
    g = random_forest(400_000, "dense", size_px=960, keep_scale=True)
    m = g.meta
    assert g.shape == (960, 960) and (m["n_circles"], m["n_squares"]) == (280, 120)  # 4 x area
    assert np.all(m["circles_px"][:, 2] == 15.0) and np.all(m["squares_px"][:, 2] == 30.0)
    centres = np.vstack([m["circles_px"][:, :2], m["squares_px"][:, :2]]) + 0.5
    assert centres.min() >= 10 and centres.max() <= 950  # [0.5 m, side - 0.5 m]
    assert centres.min() < 30 and centres.max() > 930    # spread over the whole map
    sparse = random_forest(400_000, "sparse", size_px=960, keep_scale=True).meta
    assert (sparse["n_circles"], sparse["n_squares"]) == (100, 40)


def test_keep_scale_blocked_fraction_matches_the_480_px_maps():
    ref = np.mean([random_forest(s, "dense").occupied.mean() for s in range(8)])
    big = [random_forest(400_000 + s, "dense", size_px=1920, keep_scale=True).occupied.mean()
           for s in range(2)]
    assert all(abs(f - ref) < 0.015 for f in big), (ref, big)  # ~28 %, within 1.5 points
    scaled = random_forest(400_000, "dense", size_px=1920).occupied  # default: obstacles grow
    assert abs(scaled.mean() - ref) < 0.05  # same fraction, but 4x larger obstacles ...
    assert random_forest(400_000, "dense", size_px=1920).meta["circles_px"][0, 2] == 60.0


def test_keep_scale_is_deterministic_and_exact_in_batches(monkeypatch):
    a = random_forest(400_001, "dense", size_px=256, keep_scale=True)
    np.testing.assert_array_equal(a.occupied,
                                  random_forest(400_001, "dense", size_px=256, keep_scale=True).occupied)
    assert (a.meta["n_circles"], a.meta["n_squares"]) == (20, 9)  # round(70, 30 x (256/480)^2)
    monkeypatch.setattr(forest, "STAMP_CHUNK", 5)  # many batches, some partial
    b = random_forest(400_001, "dense", size_px=256, keep_scale=True)
    np.testing.assert_array_equal(b.occupied, a.occupied)
    np.testing.assert_array_equal(b.occupied, _reference_raster(b))


def test_keep_scale_recorded_map():
    # computed once with FOREST_VERSION 1: a change here means every large-suite problem changed
    g = random_forest(400_000, "dense", size_px=1024, keep_scale=True)
    assert sha(g) == SHA_KEEP_400000_1024


def test_keep_scale_large_map_needs_no_full_map_temporaries():
    import tracemalloc

    tracemalloc.start()
    try:
        g = random_forest(400_002, "dense", size_px=3840, keep_scale=True)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    map_bytes = 3840 * 3840  # the bool map (the unknown mask is calloc'd, never touched)
    assert (g.meta["n_circles"], g.meta["n_squares"]) == (4480, 1920)
    assert peak < 3 * map_bytes, peak / map_bytes  # a float copy of the map alone would be 8x


def test_inflation_is_a_separate_step():
    g = random_forest(3, size_px=96)
    assert g.inflate(0.1).occupied.sum() > g.occupied.sum()
    assert not (g.occupied & ~g.inflate(0.1).occupied).any()


@pytest.mark.parametrize("kwargs", [
    {"seed": 0, "density": "medium"}, {"seed": -1}, {"seed": 1.5}, {"seed": True},
    {"seed": 0, "size_px": 4}, {"seed": 0, "size_px": 96.0}, {"seed": 0, "resolution": 0},
    {"seed": 0, "resolution": float("nan")},
])
def test_bad_arguments_raise_config_error(kwargs):
    with pytest.raises(ConfigError):
        random_forest(**kwargs)


def test_numpy_integer_seed_accepted():
    np.testing.assert_array_equal(random_forest(np.int64(3), size_px=64).occupied,
                                  random_forest(3, size_px=64).occupied)


# ------------------------------------------------------------------------------ CLI

@pytest.mark.parametrize("fmt", ["yaml", "png", "npy"])
def test_cli_generate_maps(tmp_path, capsys, fmt):
    rc = cli_main(["generate-maps", "--out", str(tmp_path / "maps"), "--n", "2", "--density",
                   "sparse", "--seed-offset", "40", "--size", "64", "--format", fmt])
    assert rc == 0
    names = sorted(p.name for p in (tmp_path / "maps").iterdir())
    expected = [f"forest_sparse_{s:06d}.{fmt}" for s in (40, 41)]
    if fmt == "yaml":
        expected = sorted(expected + [f"forest_sparse_{s:06d}.pgm" for s in (40, 41)])
    assert names == expected
    for s in (40, 41):
        back = load_map(tmp_path / "maps" / f"forest_sparse_{s:06d}.{fmt}")
        np.testing.assert_array_equal(back.occupied, random_forest(s, "sparse", 64).occupied)
        assert back.resolution == 0.05
    out = capsys.readouterr().out
    assert "wrote 2 sparse" in out and "forest_sparse_000040" in out and "forest_sparse_000041" in out


def test_cli_generate_maps_errors(tmp_path, capsys):
    assert cli_main(["generate-maps", "--out", str(tmp_path), "--n", "0"]) == 1
    assert "--n must be at least 1" in capsys.readouterr().err
    assert cli_main(["generate-maps", "--out", str(tmp_path), "--n", "1", "--size", "3"]) == 1
    assert "at least 8 px" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        cli_main(["generate-maps", "--out", str(tmp_path), "--n", "1", "--density", "medium"])
