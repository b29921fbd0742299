"""Which samples each step reads: the epoch order, its split over DDP ranks, and the loaders.

The sample order of epoch ``e`` is a pure function of (seed, e) and global batch ``g`` is
``order[g*W*b : (g+1)*W*b]`` with rank ``r`` taking its ``r``-th slice of ``b``, so ``step`` means
the same samples whatever the world size, and a resumed run can start at any batch of an epoch.
Loaders never draw from the global RNGs (each gets its own generator), which keeps the training
step the only consumer of those streams.
"""
from __future__ import annotations

import signal
from collections.abc import Iterator
from typing import Any

import numpy as np
import torch
from torch.utils.data import DataLoader, Sampler

from cprpn.data.store import ShardGroupedSampler


def epoch_order(dataset: Any, seed: int, epoch: int, group: int) -> np.ndarray:
    """The sample order of one epoch: a pure function of (seed, epoch).

    Shards in a random order, ``group`` at a time, samples shuffled inside each group (the data
    store's ``ShardGroupedSampler``), so each shard is decoded about once per epoch.
    """
    s = ShardGroupedSampler(dataset, group=group, seed=seed)
    s.set_epoch(epoch)
    return np.fromiter(iter(s), dtype=np.int64)


def rank_indices(order: np.ndarray, start_batch: int, n_batches: int, batch: int,
                 rank: int, world: int) -> list[int]:
    """Indices rank ``rank`` reads for global batches ``start_batch .. n_batches - 1``."""
    out: list[int] = []
    for g in range(start_batch, n_batches):
        base = g * world * batch + rank * batch
        out.extend(int(i) for i in order[base:base + batch])
    return out


class _ListSampler(Sampler[int]):
    """Yields a fixed list of indices (this rank's part of the epoch from a given batch on)."""

    def __init__(self, indices: list[int]) -> None:
        self.indices = indices

    def __iter__(self) -> Iterator[int]:
        return iter(self.indices)

    def __len__(self) -> int:
        return len(self.indices)


def _worker_init(_: int) -> None:
    # Ctrl-C (and a group-wide SIGTERM) reach the workers too: they ignore them so the trainer
    # can finish its step and save; they still exit when the trainer does.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)


def make_loader(dataset: Any, indices: list[int], batch: int, workers: int, seed: int,
                pin: bool) -> DataLoader:
    """A DataLoader over exactly ``indices``, in that order, in batches of ``batch``."""
    # An explicit generator: creating/iterating a DataLoader must not draw from the global RNG.
    gen = torch.Generator().manual_seed(seed)
    return DataLoader(dataset, batch_size=batch, sampler=_ListSampler(indices), drop_last=False,
                      num_workers=workers, generator=gen, pin_memory=pin,
                      worker_init_fn=_worker_init if workers > 0 else None,
                      persistent_workers=False)
