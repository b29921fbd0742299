"""Procedural map families: deterministic per (family, seed, shape), any aspect ratio, and a
planning map (after the 2 px inflation) whose largest free component spans the map."""
from __future__ import annotations

import hashlib

import numpy as np
import pytest

from cprpn.errors import ConfigError
from cprpn.maps import families
from cprpn.maps.families import FAMILIES, FAMILIES_VERSION, generate
from cprpn.maps.forest import _uniforms
from cprpn.search.connectivity import free_components

# generate(name, 3, (120, 200)), FAMILIES_VERSION 1: a change means every family seed changed
# meaning (bump FAMILIES_VERSION and re-pin).
PINNED = {
    "forest-continuous": "488536fee4852843fa41b8b474dcb942a04cd584f1a82eed554becf624c6d55e",
    "indoor": "4b2d89366369c5b343ec63c529abb106a4e761212709e48acd3429077c3b0591",
    "maze": "45ce80a6ac0c401771cbeacea42ff24fafaf6498dfa35ab4028c5ac01f114d98",
    "cave": "b7203b22e824d2223fca5f64bd1e9324961cdf1a8f6edb467b93df5dd98974e6",
    "city": "c5696c7ef95368d3facd0b48f348c9a123bf90b6c5f3f3806091974b2526e437",
    "random-cells": "49e59a4577c10643e475756382967a3f4df3b55c621a119f721badd9f95ff068",
}
# blocked share of the raw map (not inflated) that a family draws
BLOCKED = {"forest-continuous": (0.04, 0.40), "indoor": (0.04, 0.45), "maze": (0.05, 0.70),
           "cave": (0.15, 0.65), "city": (0.10, 0.65), "random-cells": (0.01, 0.30)}
# share of the whole map in the largest component after inflation (a maze of 1 px open corridors
# between 8 px walls keeps little free space, but all of it in one piece)
LARGEST = {name: 0.3 for name in FAMILIES} | {"maze": 0.05}
SHAPES = [(480, 480), (160, 480), (480, 160)]


def sha(grid) -> str:
    return hashlib.sha256(grid.occupied.tobytes()).hexdigest()


def largest_component(free: np.ndarray) -> np.ndarray:
    labels, n = free_components(free)
    assert n >= 1
    return labels == np.bincount(labels.ravel())[1:].argmax() + 1


def test_registry_and_pinned_maps():
    assert FAMILIES_VERSION == 1 and list(FAMILIES) == list(PINNED)
    for name, digest in PINNED.items():
        assert sha(generate(name, 3, (120, 200))) == digest, name


@pytest.mark.parametrize("name", list(FAMILIES))
def test_same_seed_same_map_different_seeds_differ(name):
    assert sha(generate(name, 5, (96, 128))) == sha(FAMILIES[name](5, 96, 128))
    assert len({sha(generate(name, s, (96, 128))) for s in range(5)}) == 5


def test_family_streams_are_keyed_by_name():
    # not the forest densities' streams (keys 0 and 1), and not each other's
    firsts = {tuple(families._rng(name, 9).random(3)) for name in FAMILIES}
    assert len(firsts) == len(FAMILIES)
    forest = {tuple(_uniforms(9, k, 3)) for k in (0, 1)}
    assert not firsts & forest


@pytest.mark.parametrize("name", list(FAMILIES))
def test_planning_map_is_one_spanning_component(name):
    lo, hi = BLOCKED[name]
    for shape, seeds in zip(SHAPES, ((0, 1, 2, 3), (4,), (5,))):
        for seed in seeds:
            g = generate(name, seed, shape)
            assert g.shape == shape and g.resolution == 0.05 and g.origin == (0.0, 0.0)
            assert g.meta["family"] == name and g.meta["seed"] == seed
            assert "inflation_m" not in g.meta and g.meta["unknown"].shape == shape
            assert lo <= g.occupied.mean() <= hi, (seed, shape, g.occupied.mean())
            free = g.inflate().free
            big = largest_component(free)
            assert big.mean() >= LARGEST[name], (seed, shape, big.mean())
            assert big.sum() >= 0.9 * free.sum(), (seed, shape)  # start/goal pairs: one piece
            rows, cols = np.nonzero(big)
            assert np.ptp(rows) >= 0.5 * shape[0] and np.ptp(cols) >= 0.5 * shape[1]


def test_indoor_every_room_reachable_through_doors():
    for seed in range(4):
        g = generate("indoor", seed)
        p = g.meta["params"]
        assert 2 <= p["wall_px"] <= 6 and p["rooms"] >= 4 and p["doors"] >= p["rooms"] - 1
        free = g.inflate().free
        assert largest_component(free).sum() >= 0.995 * free.sum()  # doors stay open
        assert (g.meta["unknown"] <= g.occupied).all()  # outside the building is blocked


def test_maze_corridors_stay_open_after_inflation():
    widths = set()
    for seed in range(30):
        p = generate("maze", seed).meta["params"]
        assert 5 <= p["corridor_px"] <= 36 and 1 <= p["wall_px"] <= 8
        widths.add(p["corridor_px"])
    assert min(widths) <= 7 and max(widths) >= 24  # narrow and wide corridors both occur
    narrowest = (generate("maze", s, (64, 64)) for s in range(200))
    g = next(m for m in narrowest if m.meta["params"]["corridor_px"] == 5)
    free = g.inflate().free
    assert free.any() and largest_component(free).sum() == free.sum()  # 1 px open, connected


def test_cave_keeps_only_the_reachable_space():
    for seed in range(3):
        free = generate("cave", seed).inflate().free
        assert largest_component(free).sum() >= 0.99 * free.sum()


def test_random_cells_density_is_the_inflated_share():
    for seed in range(6):
        g = generate("random-cells", seed)
        p = g.meta["params"]
        assert 1 <= p["cell_px"] <= 8 and 0.10 <= p["density_inflated"] <= 0.40
        assert abs(g.inflate().occupied.mean() - p["density_inflated"]) < 0.05


def test_forest_continuous_density_and_area_scaling():
    per = [generate("forest-continuous", s, (96, 96)).meta["params"]["obstacles_per_480"]
           for s in range(12)]
    assert all(families.FOREST_COUNT_RANGE[0] <= v <= families.FOREST_COUNT_RANGE[1] for v in per)
    assert min(per) < 35 and max(per) > 100  # below sparse and above dense both occur
    p = generate("forest-continuous", 1, (240, 480)).meta["params"]
    assert p["n_circles"] == round(0.7 * p["obstacles_per_480"] / 2)


@pytest.mark.parametrize("args", [("lake", 0, (96, 96)), ("maze", -1, (96, 96)),
                                  ("maze", 1.5, (96, 96)), ("maze", True, (96, 96)),
                                  ("maze", 0, (31, 96)), ("maze", 0, (96, 96.0)),
                                  ("maze", 0, 96)])
def test_bad_arguments_are_config_errors(args):
    with pytest.raises(ConfigError):
        generate(*args)
