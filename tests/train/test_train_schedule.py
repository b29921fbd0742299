"""The LR schedule: warm-up, cosine / inverse square root / constant, the default warm-up."""
from __future__ import annotations

import pytest

from cprpn.train import TrainConfig, lr_factor, resolve_warmup


def test_schedule_and_warmup():
    assert [lr_factor(s, 4, 20, "cosine", 0.1) for s in range(4)] == [0.25, 0.5, 0.75, 1.0]
    assert lr_factor(19, 4, 20, "cosine", 0.1) == pytest.approx(0.1)
    mid = lr_factor(11, 4, 20, "cosine", 0.0)  # half way through the decay
    assert mid == pytest.approx(0.5)
    assert lr_factor(15, 4, 20, "invsqrt", 0.0) == pytest.approx(0.5)  # sqrt(4 / 16)
    assert lr_factor(99, 4, 20, "constant", 0.0) == 1.0
    cfg = TrainConfig(data=["x"])
    assert resolve_warmup(cfg, 1000) == 50 and resolve_warmup(cfg, 10**6) == 3200
    assert resolve_warmup(cfg.replace(warmup_steps=7), 1000) == 7
