"""``build-dataset --family``: a procedural family's maps, stored with the family in the
metadata; forest builds keep their parameters (old folders resume); other parameters refused."""
from __future__ import annotations

import numpy as np
import pytest

from cprpn.cli import main
from cprpn.data import build as build_mod
from cprpn.data.build import FOREST, build_dataset, env_map
from cprpn.data.shards import read_manifest, read_shard, shard_name
from cprpn.data.store import CorridorDataset
from cprpn.errors import ConfigError, DatasetError
from cprpn.maps.families import FAMILIES_VERSION, generate
from cprpn.maps.forest import random_forest
from cprpn.search.geometry import path_collision_free

FAMILY, SIZE = "indoor", 96
ARGS = ["--n-envs", "2", "--pairs", "2", "--size", str(SIZE), "--envs-per-shard", "1",
        "--halfwidth", "4", "--no-progress"]
KW = {"pairs_per_env": 2, "size_px": SIZE, "envs_per_shard": 1, "halfwidth_px": 4.0,
      "progress": False}


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    root = tmp_path_factory.mktemp("fam") / "ds"
    assert main(["build-dataset", "--out", str(root), "--family", FAMILY, "--split", "train",
                 *ARGS]) == 0
    return root


def test_cli_build_stores_the_family_and_its_maps(built):
    params = read_manifest(built)["params"]
    assert params["family"] == FAMILY and params["density"] is None and params["seed_offset"] == 0
    sd = read_shard(built / shard_name(1))
    assert sd.meta["params"]["family"] == FAMILY
    assert sd.meta["versions"]["families"] == FAMILIES_VERSION
    assert np.array_equal(sd.raw_occupied(0), generate(FAMILY, 1, (SIZE, SIZE)).occupied)
    ds = CorridorDataset(built)
    assert len(ds) == 4
    for i in range(len(ds)):
        s = ds.get_sample(i)
        assert np.array_equal(s.free, generate(FAMILY, s.env_seed, (SIZE, SIZE)).inflate().free)
        assert path_collision_free(s.free, s.path)


def test_resume_and_refuse_other_parameters(built):
    assert build_dataset(built, 2, family=FAMILY, **KW).shards_built == 0
    with pytest.raises(DatasetError, match="family"):
        build_dataset(built, 2, family="maze", **KW)
    with pytest.raises(DatasetError, match="family"):
        build_dataset(built, 2, **KW)  # a forest build in a family's folder


def test_forest_builds_keep_their_parameters():
    # no "family" key for forests: folders built before the families still match and resume
    args = (2, 2, "dense", 0, 1, 4.0, 64, None)
    assert build_mod._build_params(*args) == build_mod._build_params(*args, family=FOREST)
    assert "family" not in build_mod._build_params(*args)
    assert "families" not in build_mod._generator_versions()
    assert np.array_equal(env_map(3, size_px=64).occupied, random_forest(3, size_px=64).occupied)
    assert np.array_equal(env_map(3, "forest", "sparse", 64).occupied,
                          random_forest(3, "sparse", size_px=64).occupied)


@pytest.mark.parametrize("kw", [{"family": "lake"}, {"family": FAMILY, "density": "dense"},
                                {"family": FAMILY, "size_px": 24}])
def test_bad_family_options_are_config_errors(tmp_path, kw):
    with pytest.raises(ConfigError):
        build_dataset(tmp_path / "x", 1, **{**KW, **kw})
    assert not (tmp_path / "x").exists()


def test_cli_rejects_density_for_a_family(tmp_path, capsys):
    assert main(["build-dataset", "--out", str(tmp_path / "x"), "--family", FAMILY,
                 "--density", "sparse", *ARGS]) == 1
    err = capsys.readouterr().err
    assert "forests only" in err and "Traceback" not in err
