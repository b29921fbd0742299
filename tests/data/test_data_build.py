"""Ground-truth build: contents, determinism, sharding, resume, corruption, parameter checks."""
from __future__ import annotations

import json
import os
import zipfile

import numpy as np
import pytest

from cprpn.data import build as build_mod
from cprpn.data.build import build_dataset, default_min_dist, make_env, sample_pairs
from cprpn.data.encoding import corridor_mask
from cprpn.data.splits import PAIR_SALT, SPLITS, get_split, split_of_seed, split_seed_offset
from cprpn.data.shards import read_manifest, read_shard, shard_name
from cprpn.data.store import CorridorDataset
from cprpn.errors import ConfigError, DatasetError
from cprpn.maps.forest import random_forest
from cprpn.search.astar import astar
from cprpn.search.geometry import path_collision_free, polyline_length

SMALL = dict(pairs_per_env=3, envs_per_shard=2, size_px=64, halfwidth_px=4.0, progress=False)
N_ENVS = 5  # 3 shards: 2 + 2 + 1 envs


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    root = tmp_path_factory.mktemp("ds")
    rep = build_dataset(root, N_ENVS, seed_offset=7, **SMALL)
    return root, rep


def _arrays(path):
    with np.load(path) as z:
        return {k: z[k] for k in z.files if k != "meta"}


def test_splits_are_disjoint_and_named():
    spans = sorted((s.start, s.stop) for s in SPLITS.values())
    assert all(a[1] <= b[0] for a, b in zip(spans, spans[1:]))
    assert split_seed_offset("val") == 100_000 and split_seed_offset("test_dense") == 200_000
    assert get_split("test-sparse").density == "sparse"
    assert split_of_seed(5) == "train" and split_of_seed(150_000) is None
    with pytest.raises(ConfigError):
        get_split("holdout")


def test_sample_pairs_rules():
    free = np.zeros((60, 60), dtype=bool)
    free[5:55, 5:25] = True      # component A
    free[5:55, 35:55] = True     # component B
    pairs = sample_pairs(free, np.random.default_rng(0), 40, min_dist_px=20.0)
    assert len(pairs) == 40
    for (sx, sy), (gx, gy) in pairs:
        assert free[int(sy), int(sx)] and free[int(gy), int(gx)]
        assert (sx < 30) == (gx < 30)                      # same component
        assert np.hypot(sx - gx, sy - gy) >= 20.0
        assert sx == int(sx) and sy == int(sy)             # pixel centres
    again = sample_pairs(free, np.random.default_rng(0), 40, min_dist_px=20.0)
    assert again == pairs
    # impossible distance: fewer pairs (none), and no hang
    assert sample_pairs(free, np.random.default_rng(0), 5, min_dist_px=500.0) == []
    assert default_min_dist((480, 480)) == 120.0


def test_build_reads_back_every_field(built):
    root, rep = built
    assert rep.shards_built == 3 and rep.shards_skipped == 0 and rep.samples == N_ENVS * 3
    assert rep.samples_per_s > 0
    ds = CorridorDataset(root)
    assert len(ds) == rep.samples
    seen_envs = set()
    for i in range(len(ds)):
        s = ds.get_sample(i)
        seen_envs.add(s.env_seed)
        free = random_forest(s.env_seed, "dense", size_px=64).inflate(0.1).free
        assert np.array_equal(s.free, free)
        assert np.array_equal(s.path[0], s.start) and np.array_equal(s.path[-1], s.goal)
        assert path_collision_free(free, s.path)
        assert s.length_anyangle == pytest.approx(polyline_length(s.path))
        assert s.length_8conn == pytest.approx(astar(free, s.start, s.goal).length)
        assert s.length_anyangle <= s.length_8conn + 1e-9
        assert np.hypot(*(s.start - s.goal)) >= default_min_dist((64, 64))
        assert np.array_equal(s.mask, corridor_mask(free, s.path, 4.0))
    assert seen_envs == set(range(7, 7 + N_ENVS))
    # the raw (not inflated) map is stored too, and metadata says what was built
    sd = read_shard(root / shard_name(0))
    assert np.array_equal(sd.raw_occupied(1), random_forest(8, "dense", size_px=64).occupied)
    assert sd.meta["env_seeds"] == [7, 8] and sd.meta["params"]["halfwidth_px"] == 4.0
    assert sd.meta["versions"]["forest"] >= 1 and "created" in sd.meta


def test_pairs_come_from_the_env_seed():
    env, _ = make_env(11, pairs=3, halfwidth_px=4.0, size_px=64)
    rng = np.random.default_rng([11, PAIR_SALT])
    pairs = sample_pairs(env.free, rng, 3)
    assert [(tuple(s.start), tuple(s.goal)) for s in env.samples] == pairs


def test_determinism(built, tmp_path):
    root, _ = built
    build_dataset(tmp_path, N_ENVS, seed_offset=7, **SMALL)
    for k in range(3):
        a, b = _arrays(root / shard_name(k)), _arrays(tmp_path / shard_name(k))
        assert a.keys() == b.keys()
        for key in a:
            assert np.array_equal(a[key], b[key]), key


def test_shard_partition_covers_every_env_once(built, tmp_path):
    root, _ = built
    parts = [tmp_path / f"part{i}" for i in range(2)]
    reps = [build_dataset(p, N_ENVS, seed_offset=7, shard=(i, 2), **SMALL) for i, p in enumerate(parts)]
    assert [r.shards_built for r in reps] == [2, 1]
    names = [sorted(read_manifest(p)["shards"]) for p in parts]
    assert names == [[shard_name(0), shard_name(2)], [shard_name(1)]]
    envs = []
    for p in parts:
        for entry in read_manifest(p)["shards"].values():
            envs.extend(range(*entry["env_range"]))
    assert sorted(envs) == list(range(N_ENVS))
    # the parts read together equal the single-machine build, sample for sample
    merged, whole = CorridorDataset(parts), CorridorDataset(root)
    assert len(merged) == len(whole)
    key = lambda s: (s.env_seed, tuple(s.start), tuple(s.goal))  # noqa: E731
    a = sorted((key(merged.get_sample(i)), merged.get_sample(i).length_anyangle) for i in range(len(merged)))
    b = sorted((key(whole.get_sample(i)), whole.get_sample(i).length_anyangle) for i in range(len(whole)))
    assert a == b


def test_resume_after_interruption(tmp_path, monkeypatch):
    real = build_mod._build_shard
    calls = []

    def dying(out_dir, index, params, versions):
        calls.append(index)
        if index == 1:
            (tmp_path / (shard_name(1) + ".tmp")).write_bytes(b"half a shard")  # crash mid-write
            raise KeyboardInterrupt
        return real(out_dir, index, params, versions)

    monkeypatch.setattr(build_mod, "_build_shard", dying)
    with pytest.raises(KeyboardInterrupt):
        build_dataset(tmp_path, N_ENVS, **SMALL)
    assert calls == [0, 1]
    assert sorted(read_manifest(tmp_path)["shards"]) == [shard_name(0)]
    assert (tmp_path / (shard_name(1) + ".tmp")).exists()
    first = (tmp_path / shard_name(0)).stat().st_mtime_ns

    calls.clear()
    monkeypatch.setattr(build_mod, "_build_shard", lambda *a: (calls.append(a[1]), real(*a))[1])
    rep = build_dataset(tmp_path, N_ENVS, **SMALL)
    assert calls == [1, 2] and rep.shards_built == 2 and rep.shards_skipped == 1
    assert (tmp_path / shard_name(0)).stat().st_mtime_ns == first
    assert not list(tmp_path.glob("*.tmp"))
    assert len(CorridorDataset(tmp_path)) == N_ENVS * 3
    # a third run has nothing to do
    calls.clear()
    assert build_dataset(tmp_path, N_ENVS, **SMALL).shards_built == 0 and calls == []


def test_damaged_shard_is_rebuilt_on_resume(tmp_path):
    build_dataset(tmp_path, 2, **SMALL)
    p = tmp_path / shard_name(0)
    good = _arrays(p)
    p.write_bytes(p.read_bytes()[:-50])
    rep = build_dataset(tmp_path, 2, **SMALL)
    assert rep.shards_built == 1
    assert all(np.array_equal(v, _arrays(p)[k]) for k, v in good.items())


def test_corrupted_shard_raises_dataset_error(tmp_path):
    build_dataset(tmp_path, 4, **SMALL)
    p = tmp_path / shard_name(1)
    with zipfile.ZipFile(p) as zf:  # flip a byte inside the compressed masks
        info = zf.getinfo("mask.npy")
    data = bytearray(p.read_bytes())
    data[info.header_offset + 30 + len(info.filename) + len(info.extra) + info.compress_size // 2] ^= 0xFF
    p.write_bytes(bytes(data))
    ds = CorridorDataset(tmp_path)
    ds.get_sample(0)  # shard 0 is fine
    with pytest.raises(DatasetError, match=shard_name(1)):
        ds.get_sample(len(ds) - 1)
    # without the manifest's hash the zip CRC still catches it
    with pytest.raises(DatasetError, match=shard_name(1)):
        read_shard(p)
    q = tmp_path / shard_name(0)
    q.write_bytes(q.read_bytes()[:-200])  # truncated: no central directory
    with pytest.raises(DatasetError, match=shard_name(0)):
        read_shard(q)
    q.unlink()
    with pytest.raises(DatasetError, match="missing"):
        CorridorDataset(tmp_path)[0]


def test_parameter_mismatch_is_refused(built):
    root, _ = built
    with pytest.raises(DatasetError, match="halfwidth_px"):
        build_dataset(root, N_ENVS, seed_offset=7, **{**SMALL, "halfwidth_px": 5.0})
    with pytest.raises(DatasetError, match="n_envs"):
        build_dataset(root, N_ENVS + 1, seed_offset=7, **SMALL)


def test_bad_arguments(tmp_path):
    with pytest.raises(ConfigError):
        build_dataset(tmp_path, 0, **SMALL)
    with pytest.raises(ConfigError):
        build_dataset(tmp_path, 2, shard=(2, 2), **SMALL)
    with pytest.raises(DatasetError):
        CorridorDataset(tmp_path / "nothing")
    (tmp_path / "m").mkdir()
    (tmp_path / "m" / "manifest.json").write_text(json.dumps({"format": "other"}))
    with pytest.raises(DatasetError, match="not a"):
        CorridorDataset(tmp_path / "m")


def test_parallel_build_equals_serial(built, tmp_path):
    root, _ = built
    rep = build_dataset(tmp_path, N_ENVS, seed_offset=7, workers=2, **SMALL)
    assert rep.shards_built == 3
    for k in range(3):
        a, b = _arrays(root / shard_name(k)), _arrays(tmp_path / shard_name(k))
        assert all(np.array_equal(a[key], b[key]) for key in a)
    assert os.path.exists(tmp_path / "manifest.json")


def test_cli_build_and_show(tmp_path, capsys):
    from PIL import Image

    from cprpn.cli import main
    from cprpn.maps.grid import OccupancyGrid
    from cprpn.maps.io import save_map

    out = tmp_path / "ds"
    args = ["build-dataset", "--out", str(out), "--n-envs", "2", "--pairs", "2", "--size", "64",
            "--envs-per-shard", "1", "--halfwidth", "4", "--split", "val", "--no-progress"]
    assert main(args) == 0
    text = capsys.readouterr().out
    assert "samples/s" in text and "built 2 shard(s)" in text
    assert read_manifest(out)["params"]["seed_offset"] == 100_000
    assert main(args) == 0 and "skipped 2" in capsys.readouterr().out   # resume: nothing to do

    png = tmp_path / "s.png"
    assert main(["show", str(out), "--index", "3", "--out", str(png)]) == 0
    with Image.open(png) as im:
        assert im.size[0] >= 600
    assert main(["show", str(out), "--index", "99", "--out", str(png)]) == 1
    assert "out of range" in capsys.readouterr().err
    assert main(["build-dataset", "--out", str(out), "--n-envs", "20000", "--split", "val"]) == 1

    occ = np.zeros((30, 50), dtype=bool)
    occ[10:20, 20:25] = True
    mp = save_map(OccupancyGrid(occ), tmp_path / "m.png")
    (tmp_path / "p.json").write_text(json.dumps({"path_px": [[2, 2], [40, 25]]}))
    np.save(tmp_path / "r.npy", ~occ)
    png2 = tmp_path / "m_show.png"
    assert main(["show", "--map", str(mp), "--path", str(tmp_path / "p.json"), "--region",
                 str(tmp_path / "r.npy"), "--out", str(png2)]) == 0
    assert png2.stat().st_size > 1000
    np.save(tmp_path / "bad.npy", np.ones((3, 3)))
    assert main(["show", "--map", str(mp), "--region", str(tmp_path / "bad.npy"), "--out", str(png2)]) == 1
