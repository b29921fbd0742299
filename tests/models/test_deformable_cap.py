"""The deformable key-grid cap: a no-op up to the natural grid, a fixed key count beyond it."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from cprpn.data.encoding import encode_input
from cprpn.errors import ConfigError
from cprpn.models import CONFIGS, ModelConfig, build_model
from cprpn.models.checkpoint import default_weights_path, load_checkpoint, model_from_checkpoint
from cprpn.models.export import InferenceSession
from cprpn.models.layers import DeformableAttention2d
from cprpn.models.layers.deformable import key_grid_side


def _attn(max_side: int | None, seed: int = 0) -> DeformableAttention2d:
    torch.manual_seed(seed)
    return DeformableAttention2d(16, 2, groups=2, offset_kernel=3, offset_stride=2,
                                 offset_range=2.0, rpb_extent=8, max_side=max_side).eval()


def test_cap_at_or_above_the_natural_grid_changes_nothing():
    x = torch.randn(1, 16, 20, 24, generator=torch.Generator().manual_seed(1))
    free = _attn(None)
    with torch.no_grad():
        ref = free(x)
        for cap in (12, 13, 1000):  # natural grid 10 x 12
            capped = _attn(cap)
            capped.load_state_dict(free.state_dict())
            assert torch.equal(capped(x), ref)


def test_capped_grid_is_fixed_and_spread_over_the_map():
    attn = _attn(4)
    with torch.no_grad():
        for h, w in ((16, 16), (40, 24), (64, 64)):
            q = attn.proj_q(torch.randn(1, 16, h, w))
            pos = attn.sample_points(q)
            assert pos.shape == (2, 4, 4, 2)  # (B * groups, Hk, Wk, (x, y)) whatever the size
            out = attn(torch.randn(1, 16, h, w))
            assert out.shape == (1, 16, h, w) and torch.isfinite(out).all()
        # zero offsets: the points are the cell centres of a 4 x 4 grid over the whole map
        attn.offset_net[-1].weight.zero_()
        pos = attn.sample_points(attn.proj_q(torch.randn(1, 16, 64, 64)))
        centres = torch.tensor([-0.75, -0.25, 0.25, 0.75])
        assert torch.allclose(pos[0, :, :, 0], centres.expand(4, 4))
        assert torch.allclose(pos[0, :, :, 1], centres[:, None].expand(4, 4))


def test_capped_offsets_keep_the_natural_grid_reach():
    # offsets are bounded by offset_range cells of the natural grid (32 x 32 here), i.e. the
    # pixel reach the weights were trained with, not by the coarser capped cells
    attn = _attn(4)
    with torch.no_grad():
        attn.offset_net[-1].weight.mul_(1000.0)  # saturate tanh
        pos = attn.sample_points(attn.proj_q(torch.randn(1, 16, 64, 64)))
    ref = (torch.arange(4) + 0.5) * 0.5 - 1.0
    moved = (pos[..., 0] - ref).abs().max()
    assert 0.5 * 2.0 * 2.0 / 32 < moved <= 2.0 * 2.0 / 32 + 1e-6


def test_key_grid_side_matches_the_layer():
    for cap in (None, 3, 100):
        attn = DeformableAttention2d(8, 1, offset_kernel=5, offset_stride=3, rpb_extent=None,
                                     max_side=cap)
        for h, w in ((7, 30), (31, 9), (48, 48)):
            pos = attn.sample_points(torch.randn(1, 8, h, w))
            assert pos.shape[1:3] == (key_grid_side(h, 5, 3, cap), key_grid_side(w, 5, 3, cap))


def test_config_field_default_validation_and_old_checkpoints():
    assert ModelConfig().deform_max_side == 8 == CONFIGS["cpu"].deform_max_side
    assert CONFIGS["cpu"].to_dict()["deform_max_side"] == 8  # stored in checkpoints
    old = CONFIGS["cpu"].to_dict()
    del old["deform_max_side"]  # a checkpoint written before the field existed
    assert ModelConfig.from_dict(old) == CONFIGS["cpu"]
    for bad in (0, -1, 2.5, True, "8"):
        with pytest.raises(ConfigError, match="deform_max_side"):
            ModelConfig(deform_max_side=bad)
    model = build_model(CONFIGS["tiny"].replace(deform_max_side=3))
    assert {m.max_side for m in model.modules() if isinstance(m, DeformableAttention2d)} == {3}


def test_shipped_model_at_its_training_view_is_unchanged_by_the_cap():
    """The cap binds only above the view of a 480 px training map (240 px at 0.1 m/px, 120 at
    0.2): there it changes nothing, so the weights compute what they were trained to."""
    path = default_weights_path()
    if not path.is_file():
        pytest.skip("no shipped weights")
    ck = load_checkpoint(path)
    side = int(round(480 * 0.05 / ck["planning"]["resolution_m"]))
    rng = np.random.default_rng(0)
    free = rng.random((side, side)) > 0.2
    x = encode_input(free, (9.0, 9.0), (side - 10.0, side - 10.0), channels=ck["config"]["in_chans"])
    probs = []
    for cap in (None, 10 ** 6):
        config = dict(ck["config"]) if cap is None else {**ck["config"], "deform_max_side": cap}
        model = model_from_checkpoint({**ck, "config": config})
        probs.append(InferenceSession(model, "inference_mode").predict_proba(x))
    assert model_from_checkpoint(ck).config.deform_max_side == 8
    assert np.array_equal(probs[0], probs[1])
