"""Attention layers of the CP-RPN encoder against their definitions."""
from __future__ import annotations

import pytest
import torch

from cprpn.models.layers import (
    DeformableAttention2d,
    GlobalAttention2d,
    NeighborhoodAttention2d,
    TransformerBlock,
    WindowAttention2d,
    neighborhood_attention,
)


def naive_neighborhood(q, k, v, kernel, rpb=None):
    """Per-pixel NATTEN definition: the k x k window centred on the query, clamped inward."""
    bsz, nh, hd, h, w = q.shape
    kh, kw = min(kernel, h), min(kernel, w)
    out = torch.zeros_like(q)
    for i in range(h):
        si = min(max(i - kh // 2, 0), h - kh)
        for j in range(w):
            sj = min(max(j - kw // 2, 0), w - kw)
            keys = k[..., si:si + kh, sj:sj + kw].reshape(bsz, nh, hd, -1)
            vals = v[..., si:si + kh, sj:sj + kw].reshape(bsz, nh, hd, -1)
            s = torch.einsum("bhd,bhdn->bhn", q[..., i, j], keys) / hd ** 0.5
            if rpb is not None:
                di = torch.arange(si, si + kh) - i + kernel - 1
                dj = torch.arange(sj, sj + kw) - j + kernel - 1
                s = s + rpb[:, di[:, None], dj[None, :]].reshape(nh, -1)
            out[..., i, j] = torch.einsum("bhn,bhdn->bhd", s.softmax(-1), vals)
    return out


@pytest.mark.parametrize("h,w,kernel,block", [
    (16, 16, 7, 8),   # exact blocks
    (11, 13, 5, 4),   # partial last blocks
    (9, 23, 7, 3),    # block smaller than the half-kernel: the halo must grow
    (15, 15, 7, 8),   # the 480-input stage-4 size
    (5, 3, 7, 4),     # map smaller than the kernel: window = whole axis
    (10, 4, 5, 2),
])
@pytest.mark.parametrize("with_rpb", [False, True])
def test_halo_neighborhood_equals_naive(h, w, kernel, block, with_rpb):
    g = torch.Generator().manual_seed(h * 100 + w)
    q, k, v = (torch.randn(2, 2, 4, h, w, generator=g) for _ in range(3))
    rpb = torch.randn(2, 2 * kernel - 1, 2 * kernel - 1, generator=g) if with_rpb else None
    got = neighborhood_attention(q, k, v, kernel, block, rpb)
    want = naive_neighborhood(q, k, v, kernel, rpb)
    assert got.shape == want.shape
    torch.testing.assert_close(got, want, atol=1e-5, rtol=1e-5)


def test_neighborhood_module_is_local():
    """A change at one pixel only reaches queries whose window holds it."""
    torch.manual_seed(0)
    attn = NeighborhoodAttention2d(8, 2, kernel=3, block=4).eval()
    x = torch.randn(1, 8, 12, 12)
    x2 = x.clone()
    x2[..., 6, 6] += 5.0
    diff = (attn(x2) - attn(x)).abs().amax(1)[0]
    changed = diff > 1e-6
    assert changed[5:8, 5:8].all()
    changed[5:8, 5:8] = False
    assert not changed.any()


def _deform(seed=0):
    torch.manual_seed(seed)
    return DeformableAttention2d(16, 2, groups=2, offset_kernel=3, offset_stride=2,
                                 offset_range=2.0, rpb_extent=12)


def test_deformable_offsets_move_samples():
    attn = _deform()
    x = torch.randn(2, 16, 12, 12)
    q = attn.proj_q(x)
    pos0 = attn.sample_points(q)
    assert pos0.shape == (4, 6, 6, 2)
    assert pos0.abs().max() <= 1.0
    out0 = attn(x)
    with torch.no_grad():
        attn.offset_net[-1].weight.add_(torch.randn_like(attn.offset_net[-1].weight))
    pos1 = attn.sample_points(q)
    out1 = attn(x)
    assert (pos1 - pos0).abs().max() > 1e-2
    assert (out1 - out0).abs().max() > 1e-4
    # zero offsets put the samples exactly on the reference grid (cell centres)
    with torch.no_grad():
        attn.offset_net[-1].weight.zero_()
    ref = attn.sample_points(q)
    centres = (torch.arange(6) + 0.5) / 6 * 2 - 1
    torch.testing.assert_close(ref[0, :, :, 0], centres.expand(6, 6))
    torch.testing.assert_close(ref[0, :, :, 1], centres[:, None].expand(6, 6))


def test_deformable_offsets_bounded_by_range():
    attn = _deform()
    with torch.no_grad():
        attn.offset_net[-1].weight.mul_(1e3)  # saturate tanh
    x = torch.randn(1, 16, 12, 12)
    pos = attn.sample_points(attn.proj_q(x))
    centres = (torch.arange(6) + 0.5) / 6 * 2 - 1
    dx = (pos[..., 0] - centres).abs()
    assert dx.max() <= 2.0 * (2.0 / 6) + 1e-5  # offset_range cells of 2/6 each
    assert dx.max() > 0.5  # and they do move far


def test_deformable_gradients_reach_offset_network():
    attn = _deform()
    x = torch.randn(2, 16, 12, 12)
    attn(x).square().mean().backward()
    for name, p in attn.named_parameters():
        assert p.grad is not None and p.grad.abs().sum() > 0, name
    assert attn.offset_net[0].weight.grad.abs().sum() > 0


def test_deformable_bias_follows_displacement():
    """The bias of a key depends on where it was sampled relative to the query."""
    attn = _deform()
    with torch.no_grad():
        attn.rpb.copy_(torch.linspace(0, 1, attn.rpb.shape[-1]).expand_as(attn.rpb))  # ramp in x
    pos = torch.zeros(2, 1, 1, 2)  # one key at the centre of a 4x4 map, B=1, g=2
    bias = attn._bias(pos, 4, 4)  # (1, heads, 16, 1)
    row = bias[0, 0, :4, 0]  # queries x = 0..3 on the first row; key at x = 1.5 px
    assert torch.all(row[1:] < row[:-1])  # key - query decreases as the query moves right


@pytest.mark.parametrize("h,w", [(10, 10), (9, 13)])
def test_window_and_global_attention(h, w):
    torch.manual_seed(0)
    x = torch.randn(2, 8, h, w)
    win = WindowAttention2d(8, 2, window=4).eval()
    glob = GlobalAttention2d(8, 2).eval()
    assert win(x).shape == x.shape and glob(x).shape == x.shape
    # windows are independent: a change in window (0, 0) leaves window (1, 1) unchanged
    x2 = x.clone()
    x2[..., 0, 0] += 3.0
    d = (win(x2) - win(x)).abs().amax(1)[0]
    assert d[:4, :4].max() > 1e-4 and d[4:, 4:].max() < 1e-6
    assert (glob(x2) - glob(x)).abs().amax(1)[0, -1, -1] > 1e-6  # global reaches everywhere


def test_transformer_block_residual_shape_and_grad():
    torch.manual_seed(0)
    blk = TransformerBlock(8, NeighborhoodAttention2d(8, 2, 3, 4), mlp_ratio=2.0)
    x = torch.randn(1, 8, 9, 9, requires_grad=True)
    y = blk(x)
    assert y.shape == x.shape
    y.sum().backward()
    assert all(p.grad is not None for p in blk.parameters())


def test_neighborhood_inference_cache_follows_weights():
    """The no-grad bias cache is rebuilt when the bias table changes (e.g. a loaded state)."""
    torch.manual_seed(0)
    attn = NeighborhoodAttention2d(8, 2, kernel=3, block=4).eval()
    x = torch.randn(1, 8, 10, 10)
    with torch.no_grad():
        first = attn(x)
        assert attn._mask_cache  # filled
        attn.rpb.add_(torch.randn_like(attn.rpb))
        cached = attn(x)
    fresh = attn(x)  # autograd on: no cache involved
    assert (cached - first).abs().max() > 1e-4
    torch.testing.assert_close(cached, fresh.detach())
