"""The PyTorch ``CorridorDataset`` over dataset folders (format: see cprpn.data.shards).

``CorridorDataset`` reads one or several dataset folders (for instance the per-machine folders of
a ``--shard i/n`` build). Shards open lazily in whichever process reads them (DataLoader workers
included) and the decoded shards sit in a small LRU cache; a decoded sample costs well under a
millisecond once its shard is cached, and decoding a shard costs tens of milliseconds, so pair the
dataset with ``ShardGroupedSampler`` (random order of shards, random order inside a group of
shards) rather than a plain shuffle, which would decode a shard for almost every item.
"""
from __future__ import annotations

import json
import os
from collections import OrderedDict
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset, Sampler

from cprpn.data.encoding import encode_input
from cprpn.data.rescale import downsample_mask, downsample_target, network_shape, to_network_point
from cprpn.data.shards import MANIFEST, Sample, ShardData, read_manifest, read_shard
from cprpn.errors import DatasetError



def dihedral_array(a: np.ndarray, t: int) -> np.ndarray:
    """Apply dihedral transform ``t`` in 0..7 to the last two axes (rows, cols) of ``a``.

    ``t & 4``: flip left-right first; then ``t & 3`` counter-clockwise quarter turns (np.rot90).
    """
    if t & 4:
        a = a[..., :, ::-1]
    return np.ascontiguousarray(np.rot90(a, t & 3, axes=(-2, -1)))


def dihedral_points(points: np.ndarray, t: int, shape: tuple[int, int]) -> np.ndarray:
    """Move (x, y) pixel points the way :func:`dihedral_array` moves pixels of an (H, W) map."""
    p = np.array(points, dtype=np.float64).reshape(-1, 2)
    h, w = shape
    if t & 4:
        p[:, 0] = (w - 1) - p[:, 0]
    for _ in range(t & 3):
        # np.rot90 counter-clockwise: new[i, j] = old[j, w - 1 - i] -> (x', y') = (y, w - 1 - x)
        p = np.stack([p[:, 1], (w - 1) - p[:, 0]], axis=1)
        h, w = w, h
    return p


def augment_sample(s: Sample, t: int) -> Sample:
    """Sample ``s`` under dihedral transform ``t`` (maps, points and path moved together)."""
    shape = s.free.shape
    return Sample(
        free=dihedral_array(s.free, t), start=dihedral_points(s.start, t, shape)[0],
        goal=dihedral_points(s.goal, t, shape)[0], path=dihedral_points(s.path, t, shape),
        mask=dihedral_array(s.mask, t), length_anyangle=s.length_anyangle,
        length_8conn=s.length_8conn, env_seed=s.env_seed,
    )


def _roots(root_or_roots) -> list[Path]:
    if isinstance(root_or_roots, (str, os.PathLike)):
        return [Path(root_or_roots)]
    roots = [Path(r) for r in root_or_roots]
    if not roots:
        raise DatasetError("no dataset folder given")
    return roots


class CorridorDataset(Dataset):
    """Ground-truth corridors of one or several dataset folders, as a PyTorch dataset.

    ``dataset[i]`` is a dict of tensors: ``input`` float32 (2, H, W) (see encoding.encode_input),
    ``target`` int64 (H, W) (1 = corridor), ``free`` bool (H, W), ``start`` and ``goal`` float32
    (2,) (x, y). With ``augment`` every item gets one of the 8 flips/quarter turns, drawn from
    ``(seed, epoch, index)`` so an epoch is reproducible whatever the worker layout; call
    :meth:`set_epoch` each epoch (before creating the epoch's DataLoader iterator; with
    ``persistent_workers=True`` the workers keep the epoch they started with).
    ``max_samples`` keeps the first samples only.

    ``net_scale`` = (lo, hi) shows each item as the predictor will show maps to the network
    (cprpn.data.rescale): downsampled by a factor k >= 1, drawn uniformly in [lo, hi] per
    (seed, epoch, item) with ``augment`` (the scale augmentation), else k = lo; the view is then
    padded with blocked pixels (or centre-cropped) to ``net_size`` so items batch together.

    ``with_path`` adds ``path`` float32 (K, 2): the ground-truth any-angle path in the item's own
    pixels (after augmentation and the network view), for baselines that learn waypoints (MPNet).
    Its length differs per item, so such items need a collate that keeps a list. ``channels``:
    the model's input channels (3 adds the corridor hint, see cprpn.data.hint).
    """

    def __init__(self, root_or_roots, augment: bool = False, seed: int = 0,
                 max_samples: int | None = None, context_px: int = 32, cache_shards: int = 2,
                 net_scale: tuple[float, float] | None = None, net_size: int | None = None,
                 with_path: bool = False, channels: int = 2) -> None:
        self.with_path = bool(with_path)
        self.channels = int(channels)
        if net_scale is not None:
            lo, hi = (float(v) for v in net_scale)
            if not 1.0 <= lo <= hi or net_size is None or int(net_size) < 32:
                raise DatasetError(f"net_scale needs 1 <= lo <= hi and net_size >= 32, got {net_scale}, {net_size}")
            net_scale = (lo, hi)
        self.net_scale = net_scale
        self.net_size = None if net_size is None else int(net_size)
        self.roots = _roots(root_or_roots)
        self.augment = bool(augment)
        self.seed = int(seed)
        self.epoch = 0
        self.context_px = int(context_px)
        self.cache_shards = max(1, int(cache_shards))
        self.params: list[dict] = []
        files: list[tuple[Path, str, int]] = []
        seen: dict[tuple[str, str], str] = {}
        for root in self.roots:
            man = read_manifest(root)
            if man is None:
                raise DatasetError(f"{root}: no {MANIFEST} (not a dataset folder, or not built yet)")
            self.params.append(man["params"])
            key_params = json.dumps(man["params"], sort_keys=True)
            for name in sorted(man["shards"]):
                entry = man["shards"][name]
                prev = seen.get((key_params, name))
                if prev is not None:
                    if prev != entry["sha256"]:
                        raise DatasetError(f"{root / name}: the same shard of the same build appears "
                                           "twice with different contents")
                    continue  # the same shard reached through two folders
                seen[(key_params, name)] = entry["sha256"]
                files.append((root / name, entry["sha256"], int(entry["samples"])))
        counts = np.array([n for _, _, n in files], dtype=np.int64)
        self._files = files
        self._starts = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        total = int(self._starts[-1])
        self._len = total if max_samples is None else max(0, min(total, int(max_samples)))
        self._cache: OrderedDict[int, ShardData] = OrderedDict()

    # Workers get a copy without decoded shards; each opens what it reads.
    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_cache"] = OrderedDict()
        return state

    def __len__(self) -> int:
        return self._len

    @property
    def n_shards(self) -> int:
        return len(self._files)

    def shard_ranges(self) -> list[range]:
        """Sample index range of each shard (clipped to ``max_samples``)."""
        return [range(int(min(a, self._len)), int(min(b, self._len)))
                for a, b in zip(self._starts[:-1], self._starts[1:])]

    def set_epoch(self, epoch: int) -> None:
        """Select the augmentation draw of epoch ``epoch``."""
        self.epoch = int(epoch)

    def transform_index(self, i: int) -> int:
        """Dihedral transform (0..7) applied to item ``i`` this epoch (0 without augmentation)."""
        if not self.augment:
            return 0
        return int(np.random.default_rng([self.seed, self.epoch, int(i)]).integers(8))

    def _shard(self, k: int) -> ShardData:
        sd = self._cache.get(k)
        if sd is not None:
            self._cache.move_to_end(k)
            return sd
        path, sha, n = self._files[k]
        sd = read_shard(path, sha)
        if len(sd) != n:
            raise DatasetError(f"{path}: shard holds {len(sd)} samples, the manifest says {n}")
        self._cache[k] = sd
        while len(self._cache) > self.cache_shards:
            self._cache.popitem(last=False)
        return sd

    def _locate(self, i: int) -> tuple[int, int]:
        if not -self._len <= i < self._len:
            raise IndexError(f"sample index {i} out of range for {self._len} samples")
        i %= self._len
        k = int(np.searchsorted(self._starts, i, side="right") - 1)
        return k, i - int(self._starts[k])

    def get_sample(self, i: int, augmented: bool = True) -> Sample:
        """Sample ``i`` as NumPy data; transformed like ``dataset[i]`` unless ``augmented=False``."""
        k, j = self._locate(int(i))
        s = self._shard(k).sample(j)
        t = self.transform_index(i) if augmented else 0
        return augment_sample(s, t) if t else s

    def scale_of(self, i: int) -> float:
        """Network downsampling factor of item ``i`` this epoch (1 without ``net_scale``)."""
        if self.net_scale is None:
            return 1.0
        lo, hi = self.net_scale
        if not self.augment or hi == lo:
            return lo
        return float(np.random.default_rng([self.seed, self.epoch, int(i), 7]).uniform(lo, hi))

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        s = self.get_sample(int(i))
        free, mask, start, goal, path = s.free, s.mask, s.start, s.goal, s.path
        if self.net_scale is not None:
            v = network_view(free, mask, start, goal, self.scale_of(i), self.net_size, path=path)
            free, mask, start, goal, path = v["free"], v["target"], v["start"], v["goal"], v["path"]
        x = encode_input(free, start, goal, self.context_px, self.channels)
        item = {
            "input": torch.from_numpy(x),
            "target": torch.from_numpy(mask.astype(np.int64)),
            "free": torch.from_numpy(np.ascontiguousarray(free)),
            "start": torch.from_numpy(np.asarray(start, dtype=np.float32)),
            "goal": torch.from_numpy(np.asarray(goal, dtype=np.float32)),
        }
        if self.with_path:
            item["path"] = torch.from_numpy(np.asarray(path, dtype=np.float32).reshape(-1, 2))
        return item


def network_view(free: np.ndarray, mask: np.ndarray, start, goal, k: float, size: int,
                 path=None) -> dict[str, np.ndarray | None]:
    """A sample as the network sees it at factor ``k``, padded with blocked pixels or
    centre-cropped on the start-goal midpoint to ``size`` x ``size``: ``free``, ``target``,
    ``start``, ``goal`` and ``path`` (``path`` given as (K, 2) map pixels: in the same view
    pixels, clipped; else None)."""
    shape = network_shape(free.shape, k)
    f = downsample_mask(free, shape)
    views = {"free": f, "target": downsample_target(mask, shape, f)}
    s = np.array(to_network_point(start, free.shape, shape))
    g = np.array(to_network_point(goal, free.shape, shape))
    h, w = shape
    # offset of the view inside the output (pad) or of the output inside the view (crop)
    mid = (s + g) / 2
    oy = (size - h) // 2 if h <= size else -int(np.clip(mid[1] - size / 2, 0, h - size))
    ox = (size - w) // 2 if w <= size else -int(np.clip(mid[0] - size / 2, 0, w - size))
    ys, xs = slice(max(oy, 0), max(oy, 0) + min(h, size)), slice(max(ox, 0), max(ox, 0) + min(w, size))
    yv, xv = slice(max(-oy, 0), max(-oy, 0) + min(h, size)), slice(max(-ox, 0), max(-ox, 0) + min(w, size))
    out: dict[str, np.ndarray | None] = {}
    for name, a in views.items():
        o = np.zeros((size, size), bool)
        o[ys, xs] = a[yv, xv]
        out[name] = o
    shift = np.array([ox, oy], dtype=float)
    out["start"], out["goal"] = np.clip(s + shift, 0, size - 1), np.clip(g + shift, 0, size - 1)
    out["path"] = None
    if path is not None:
        pv = np.array([to_network_point(p, free.shape, shape) for p in np.asarray(path).reshape(-1, 2)])
        out["path"] = np.clip(pv.reshape(-1, 2) + shift, 0, size - 1)
    return out


def open_dataset(root_or_roots, **kwargs) -> CorridorDataset:
    """Open dataset folder(s); keyword arguments go to :class:`CorridorDataset`."""
    return CorridorDataset(root_or_roots, **kwargs)


class ShardGroupedSampler(Sampler[int]):
    """Shuffled order that keeps decoding cheap: shards in random order, taken ``group`` at a
    time, the samples of each group in random order. Keep ``group`` <= the dataset's
    ``cache_shards`` so every shard is decoded about once per epoch per worker."""

    def __init__(self, dataset: CorridorDataset, group: int = 2, seed: int = 0) -> None:
        self.ranges = [r for r in dataset.shard_ranges() if len(r)]
        self.group = max(1, int(group))
        self.seed = int(seed)
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return sum(len(r) for r in self.ranges)

    def __iter__(self) -> Iterator[int]:
        rng = np.random.default_rng([self.seed, self.epoch])
        order = rng.permutation(len(self.ranges))
        for g in range(0, len(order), self.group):
            idx = np.concatenate([np.arange(self.ranges[k].start, self.ranges[k].stop)
                                  for k in order[g:g + self.group]])
            yield from rng.permutation(idx).tolist()
