"""CorridorDataset: items, augmentation consistency, DataLoader workers, sampler."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

from cprpn.data.build import build_dataset
from cprpn.data.encoding import corridor_mask, encode_input, path_pixels
from cprpn.data.store import (CorridorDataset, ShardGroupedSampler, dihedral_array, dihedral_points,
                              open_dataset)
from cprpn.search.geometry import path_collision_free

HW = 4.0


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    r = tmp_path_factory.mktemp("store")
    build_dataset(r, 4, pairs_per_env=3, envs_per_shard=1, size_px=64, halfwidth_px=HW, progress=False)
    return r


@pytest.mark.parametrize("shape", [(5, 7), (6, 6)])
def test_dihedral_points_follow_pixels(shape):
    rng = np.random.default_rng(0)
    pts = np.stack([rng.integers(0, shape[1], 10), rng.integers(0, shape[0], 10)], axis=1).astype(float)
    images = set()
    base = np.arange(shape[0] * shape[1]).reshape(shape)
    for t in range(8):
        moved = dihedral_points(pts, t, shape)
        tb = dihedral_array(base, t)
        images.add(tb.tobytes() + bytes(tb.shape))
        for (x, y), (x2, y2) in zip(pts, moved):
            assert tb[int(y2), int(x2)] == base[int(y), int(x)]
    assert len(images) == 8  # eight different transforms


def test_item_tensors(root):
    ds = open_dataset(root)
    assert len(ds) == 12 and ds.n_shards == 4
    item = ds[5]
    assert item["input"].shape == (2, 64, 64) and item["input"].dtype == torch.float32
    assert item["target"].shape == (64, 64) and item["target"].dtype == torch.int64
    assert item["free"].dtype == torch.bool
    assert item["start"].shape == (2,) and item["goal"].dtype == torch.float32
    s = ds.get_sample(5)
    assert np.array_equal(item["input"].numpy(), encode_input(s.free, s.start, s.goal))
    assert np.array_equal(item["target"].numpy(), s.mask.astype(np.int64))
    assert set(np.unique(item["target"].numpy())) == {0, 1}
    assert np.array_equal(ds[-1]["goal"].numpy(), ds[11]["goal"].numpy())
    with pytest.raises(IndexError):
        ds[12]
    assert len(CorridorDataset(root, max_samples=5)) == 5


def test_augmentation_is_consistent(root):
    plain = CorridorDataset(root)
    aug = CorridorDataset(root, augment=True, seed=3, context_px=8)
    used = set()
    for i in range(len(aug)):
        t = aug.transform_index(i)
        used.add(t)
        s, a = plain.get_sample(i), aug.get_sample(i)
        assert np.array_equal(a.free, dihedral_array(s.free, t))
        # the moved path still lies on the moved free map and still joins the moved endpoints
        assert path_collision_free(a.free, a.path)
        assert np.array_equal(a.path[0], a.start) and np.array_equal(a.path[-1], a.goal)
        # mask moved with the map equals the corridor recomputed around the moved path
        assert np.array_equal(a.mask, corridor_mask(a.free, a.path, HW))
        assert a.mask[path_pixels(a.path, a.free.shape)].all()
        assert a.length_anyangle == s.length_anyangle
        item = aug[i]
        r, c = int(a.start[1]), int(a.start[0])
        assert item["input"][1, r, c] == -1 and item["input"][1, int(a.goal[1]), int(a.goal[0])] == 1
        assert np.array_equal(item["target"].numpy().astype(bool), a.mask)
    assert len(used) >= 4
    # reproducible per (seed, epoch, index); other epochs draw other transforms
    again = CorridorDataset(root, augment=True, seed=3, context_px=8)
    assert [again.transform_index(i) for i in range(12)] == [aug.transform_index(i) for i in range(12)]
    e0 = [aug.transform_index(i) for i in range(12)]
    aug.set_epoch(1)
    assert [aug.transform_index(i) for i in range(12)] != e0
    assert aug.get_sample(0, augmented=False).start.tolist() == plain.get_sample(0).start.tolist()


def test_dataloader_with_workers(root):
    ds = CorridorDataset(root, augment=True)
    loader = DataLoader(ds, batch_size=4, num_workers=2, sampler=ShardGroupedSampler(ds, group=2))
    batches = list(loader)
    assert len(batches) == 3
    for b in batches:
        assert b["input"].shape == (4, 2, 64, 64) and b["target"].shape == (4, 64, 64)
        assert b["start"].shape == (4, 2) and b["free"].dtype == torch.bool
    got = torch.cat([b["goal"] for b in batches])
    want = torch.stack([ds[i]["goal"] for i in ShardGroupedSampler(ds, group=2)])
    assert torch.equal(got, want)


def test_shard_grouped_sampler(root):
    ds = CorridorDataset(root)
    smp = ShardGroupedSampler(ds, group=2, seed=1)
    order = list(smp)
    assert sorted(order) == list(range(len(ds))) and len(smp) == len(ds)
    shard_of = {i: k for k, r in enumerate(ds.shard_ranges()) for i in r}
    # every run of 6 items (2 shards x 3 samples) comes from exactly 2 shards
    for g in range(0, 12, 6):
        assert len({shard_of[i] for i in order[g:g + 6]}) == 2
    smp.set_epoch(1)
    assert list(smp) != order


def test_sample_load_is_fast(root):
    import time
    ds = CorridorDataset(root)
    ds[0]
    t = time.perf_counter()
    for _ in range(20):
        ds[1]
    assert (time.perf_counter() - t) / 20 < 0.01
