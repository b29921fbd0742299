"""Shared pieces of the trainer tests: two tiny datasets, a fast run config, weight comparison."""
from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest
import torch

from cprpn.models.checkpoint import load_checkpoint
from cprpn.models.cprpn import CONFIGS
from cprpn.train import TrainConfig

# tiny model with stochastic depth, so the resume tests also cover the torch RNG stream
MODEL = CONFIGS["tiny"].replace(drop_path=0.2).to_dict()


@pytest.fixture(scope="session")
def model_cfg() -> dict:
    """The model config every trainer test trains."""
    return MODEL


@pytest.fixture(scope="session")
def data(tmp_path_factory, build_tiny_sets) -> dict[str, str]:
    """16 training samples in 2 shards (8 steps per epoch at batch 2) and 4 validation samples."""
    return build_tiny_sets(tmp_path_factory.mktemp("trainsets"), 4, 4, 2, 2)


@pytest.fixture
def make_cfg(data) -> Callable[..., TrainConfig]:
    """``make_cfg(out, **overrides)``: a fast, single-threaded run on ``data``."""
    def make(out: Path, **kw) -> TrainConfig:
        base = dict(data=[data["train"]], val_data=[data["val"]], out=str(out), model=MODEL,
                    batch_size=2, epochs=2, threads=1, progress=False, log_every_steps=1,
                    topo_every=3, checkpoint_every_minutes=0, plot_every_minutes=None)
        base.update(kw)
        return TrainConfig(**base)
    return make


@pytest.fixture(scope="session")
def assert_identical() -> Callable[..., None]:
    """``assert_identical(a, b)``: equal tensor dicts, bit for bit; a path stands for the
    checkpoint's weights."""
    def check(a: dict[str, torch.Tensor] | Path, b: dict[str, torch.Tensor] | Path) -> None:
        a, b = (load_checkpoint(x)["state_dict"] if isinstance(x, Path) else x for x in (a, b))
        assert a.keys() == b.keys()
        for k in a:
            assert torch.equal(a[k], b[k]), f"{k} differs"
    return check
