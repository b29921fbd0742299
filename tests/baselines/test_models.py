"""UNet and MPT: shapes, forward and backward on tiny configs, MPT's stem and positional table."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from cprpn.baselines import anchors, mpt, unet
from cprpn.errors import ConfigError

FAMILIES = [unet, mpt]


def _items(n: int, size: int = 64) -> list[dict]:
    rng = np.random.default_rng(0)
    items = []
    for _ in range(n):
        x = torch.zeros(2, size, size)
        x[0] = 1.0
        path = torch.tensor([[4.0, 5.0], [30.0, 40.0], [size - 5.0, size - 6.0]]) + \
            torch.from_numpy(rng.uniform(-2, 2, (3, 2))).float()
        items.append({"input": x, "path": path})
    return items


@pytest.mark.parametrize("mod", FAMILIES, ids=lambda m: m.NAME)
def test_forward_backward_tiny(mod):
    torch.manual_seed(0)
    model = mod.build_model(mod.TINY_CONFIG).train()
    loss, parts = mod.training_loss(model, _items(2), np.random.default_rng(0))
    assert loss.ndim == 0 and torch.isfinite(loss) and all(np.isfinite(v) for v in parts.values())
    loss.backward()
    grads = [p.grad for p in model.parameters()]
    assert all(g is not None and torch.isfinite(g).all() for g in grads)
    assert any(g.abs().sum() > 0 for g in grads)


@pytest.mark.parametrize("mod", FAMILIES, ids=lambda m: m.NAME)
def test_masks_have_the_input_shape(mod):
    model = mod.build_model(mod.TINY_CONFIG).eval()
    for h, w in ((64, 64), (50, 83)):
        with torch.no_grad():
            m = mod.predict_mask(model, torch.zeros(1, 2, h, w))
        assert m.shape == (1, h, w) and m.dtype == bool


def test_unet_takes_views_smaller_than_its_pooling_depth():
    """A 12 px view (a 24 px map at twice the pixel) halves to nothing after four pools: the
    UNet pads to a multiple of 2**levels and crops back instead of failing in max_pool2d."""
    model = unet.build_model({"base_width": 4, "levels": 4}).eval()
    for h, w in ((12, 12), (7, 30), (33, 17)):
        with torch.no_grad():
            logits = model(torch.rand(1, 2, h, w))
        assert logits.shape == (1, 2, h, w)


@pytest.mark.parametrize("mod", FAMILIES, ids=lambda m: m.NAME)
def test_unknown_config_keys_are_refused(mod):
    with pytest.raises(ConfigError, match="unknown keys"):
        mod.build_model({"widht": 3})


def test_default_sizes_are_the_stated_cpu_sizes():
    n_unet = sum(p.numel() for p in unet.build_model({}).parameters())
    n_mpt = sum(p.numel() for p in mpt.build_model({}).parameters())
    assert 0.9e6 < n_unet < 1.3e6   # base width 16: a quarter of MPT's 4.3 M
    assert 1.5e6 < n_mpt < 3.0e6    # d_model 256, 4 layers


@pytest.mark.parametrize("h,w", [(240, 240), (64, 64), (50, 83), (320, 200)])
def test_token_grid_matches_the_stem(h, w):
    model = mpt.build_model(mpt.TINY_CONFIG).eval()
    with torch.no_grad():
        out = model(torch.zeros(1, 2, h, w))
    assert tuple(out.shape[1:3]) == anchors.token_grid(h, w)
    assert anchors.token_grid(240, 240) == (24, 24)  # as MPT's 480² at stride 20


def test_token_receptive_field_is_its_patch():
    """Token (r, c) depends exactly on pixels [10c - 6, 10c + 10): MPT's patch, halved."""
    torch.manual_seed(0)
    model = mpt.build_model(mpt.TINY_CONFIG).eval()
    support = torch.zeros(64, 64)
    for _ in range(8):  # max-pool and ReLU route each gradient through some pixels only
        x = torch.randn(1, 2, 64, 64, requires_grad=True)
        model.stem(x)[0, :, 2, 3].sum().backward()
        support += x.grad[0].abs().sum(0)
    cols = np.flatnonzero(support.sum(0).numpy() > 0)
    rows = np.flatnonzero(support.sum(1).numpy() > 0)
    assert (cols.min(), cols.max()) == (3 * 10 - 6, 3 * 10 + 9)
    assert (rows.min(), rows.max()) == (2 * 10 - 6, 2 * 10 + 9)


def test_positional_window_random_in_training_top_left_in_eval():
    model = mpt.build_model(mpt.TINY_CONFIG)
    table = model.pe.reshape(40, 40, -1)
    model.eval()
    assert torch.equal(model.positions(3, 4), table[:3, :4].reshape(12, -1))
    model.train()
    torch.manual_seed(1)
    windows = {tuple(model.positions(3, 4)[0].tolist()) for _ in range(20)}
    assert len(windows) > 1  # offsets differ between forward passes
    with pytest.raises(ValueError, match="positional table"):
        model.positions(41, 2)
