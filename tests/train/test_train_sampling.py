"""Sample order: a pure function of (seed, epoch), split over DDP ranks without changing a step."""
from __future__ import annotations

import numpy as np

from cprpn.data.store import CorridorDataset
from cprpn.train import epoch_order, rank_indices


def test_epoch_order_and_rank_split(data):
    ds = CorridorDataset(data["train"])
    o1 = epoch_order(ds, 0, 3, 2)
    assert np.array_equal(o1, epoch_order(ds, 0, 3, 2))  # a pure function of (seed, epoch)
    assert sorted(o1.tolist()) == list(range(len(ds)))
    assert not np.array_equal(o1, epoch_order(ds, 0, 4, 2))
    # DDP: global batch g of W ranks x b is the single-process batch g of W * b samples
    single = rank_indices(o1, 1, 4, 4, 0, 1)
    ranks = [rank_indices(o1, 1, 4, 2, r, 2) for r in range(2)]
    for g in range(3):
        assert ranks[0][2 * g:2 * g + 2] + ranks[1][2 * g:2 * g + 2] == single[4 * g:4 * g + 4]
