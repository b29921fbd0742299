"""Tiny datasets and configs for the baseline tests."""
from __future__ import annotations

from pathlib import Path

import pytest



@pytest.fixture(scope="session")
def tiny_data(tmp_path_factory, build_tiny_sets) -> dict[str, str]:
    """6 training samples (3 shards) and 2 validation samples on 64 px forests."""
    return build_tiny_sets(tmp_path_factory.mktemp("baseline-data"), 3, 2, 1, 1)


@pytest.fixture
def tiny_run(tiny_data):
    """``tiny_run(name, out, **overrides)``: a fast single-threaded BaselineTrainConfig."""
    from cprpn.baselines.checkpoint import family_module
    from cprpn.baselines.train import BaselineTrainConfig

    def make(name: str, out: Path, **kw) -> BaselineTrainConfig:
        base = dict(name=name, data=[tiny_data["train"]], val_data=[tiny_data["val"]], out=str(out),
                    model=dict(family_module(name).TINY_CONFIG), batch_size=2, threads=1,
                    net_scale=(1.0, 1.25), net_size=64, log_every=1, max_minutes=5.0)
        base.update(kw)
        return BaselineTrainConfig(**base)
    return make
