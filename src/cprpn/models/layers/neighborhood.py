"""Neighbourhood attention (NATTEN semantics) in pure PyTorch, "halo" formulation.

Each query pixel attends to the k x k window centred on it; at the borders the window is shifted
inward so that it always holds k * k keys (NATTEN's clamping). NATTEN itself has no usable CPU
kernels here, and gathering a k x k neighbourhood per pixel is slow, so queries are grouped in
blocks of b x b: the windows of a block lie in one "halo" region of (b + k - 1)^2 keys (a little
more when b < k // 2 + 1 or a partial last block forces a longer region), and one strided view
(``Tensor.unfold``; ``F.unfold`` while exporting to ONNX) plus one copy extracts the regions of
all blocks. An additive mask (0 / -inf, plus the relative position bias) then keeps, for every
query, exactly the keys of its own clamped window, and ``scaled_dot_product_attention`` does the
rest. The result equals the per-pixel definition (see tests/test_models_layers.py). b = 6 was
the fastest block side at the "cpu" config's stage sizes (120, 60, 30 px at a 480 input).

If a feature map is smaller than the kernel along an axis, the window covers that whole axis
(kernel clipped to the side), which is what NATTEN's definition tends to as k -> side.
"""
from __future__ import annotations

import contextlib
import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from .blocks import constant_mode

__all__ = ["NeighborhoodAttention2d", "neighborhood_attention"]


@dataclass(frozen=True)
class _AxisPlan:
    """How one axis is cut into query blocks and halo key regions."""

    nb: int  # number of query blocks
    pad_q: int  # padding after the axis so that nb * b queries exist
    pad_before: int  # key padding before the axis (region of block j starts at j*b - pad_before)
    pad_after: int  # key padding after the axis (may be negative: a crop)
    length: int  # halo region length L
    allowed: torch.Tensor  # (nb * b, L) bool: key m of the region is in query i's window
    rel: torch.Tensor  # (b, L) long: key - query + (kernel - 1), the same for every block


def _axis_plan(n: int, kernel: int, block: int) -> _AxisPlan:
    k = min(kernel, n)  # effective kernel
    nb = math.ceil(n / block)
    nq = nb * block

    def start(i: int) -> int:  # first key of query i's clamped window (padded queries too)
        return min(max(i - k // 2, 0), n - k)

    firsts = [j * block for j in range(nb)]
    # The region must start at or before each block's smallest window start (starts grow with
    # the query index) ...
    pad_before = max(0, max(f - start(f) for f in firsts))
    # ... and reach each block's largest window end.
    length = max(start(min(f + block - 1, nq - 1)) + k - f + pad_before for f in firsts)
    pad_after = (nb - 1) * block + length - n - pad_before
    i = torch.arange(nq)[:, None]
    a = (i // block) * block - pad_before + torch.arange(length)[None, :]  # absolute key index
    w = (torch.arange(nq) - k // 2).clamp(0, n - k)[:, None]
    allowed = (a >= w) & (a < w + k)
    # key - query = m - (i mod b) - pad_before does not depend on the block
    r = torch.arange(block)[:, None]
    rel = (torch.arange(length)[None, :] - r - pad_before + kernel - 1).clamp(0, 2 * kernel - 2)
    return _AxisPlan(nb, nq - n, pad_before, pad_after, length, allowed, rel)


_PLANS: dict[tuple, tuple[_AxisPlan, _AxisPlan, torch.Tensor, torch.Tensor]] = {}


def _plans(h: int, w: int, kernel: int, block: int, device: torch.device, dtype: torch.dtype):
    """Axis plans, the additive border mask (1, blocks, b*b, L*L) and the bias index
    (b*b, L*L) for one feature size (cached: they only depend on sizes)."""
    key = (h, w, kernel, block, str(device), dtype)
    hit = _PLANS.get(key)
    if hit is not None:
        return hit
    with constant_mode():
        out = _build_plans(h, w, kernel, block, device, dtype)
    if len(_PLANS) > 64:
        _PLANS.clear()
    _PLANS[key] = out
    return out


def _build_plans(h: int, w: int, kernel: int, block: int, device: torch.device,
                 dtype: torch.dtype):
    ph, pw = _axis_plan(h, kernel, block), _axis_plan(w, kernel, block)
    b = block
    # (nbh, b, Lh) x (nbw, b, Lw) -> (nbh * nbw, b * b, Lh * Lw)
    ah = ph.allowed.view(ph.nb, b, ph.length)[:, None, :, None, :, None]
    aw = pw.allowed.view(pw.nb, b, pw.length)[None, :, None, :, None, :]
    allowed = (ah & aw).reshape(1, ph.nb * pw.nb, b * b, ph.length * pw.length)
    mask = torch.zeros(allowed.shape, dtype=dtype).masked_fill_(~allowed, float("-inf"))
    index = ph.rel[:, None, :, None] * (2 * kernel - 1) + pw.rel[None, :, None, :]
    return ph, pw, mask.to(device), index.reshape(b * b, -1).to(device)


def halo_attention(q: torch.Tensor, kv: torch.Tensor, heads: int, kernel: int, block: int,
                   rpb: torch.Tensor | None = None, cache: dict | None = None) -> torch.Tensor:
    """Neighbourhood attention on maps: q (B, C, H, W), kv (B, 2C, H, W) (keys then values,
    each heads x head_dim channels) -> (B, C, H, W).

    ``cache``: a dict owned by the caller where, with autograd off, the full bias + border mask
    of each feature size is kept while ``rpb`` is unchanged (saves one large add per call)."""
    bsz, c, h, w = q.shape
    nh, hd, b = heads, c // heads, block
    ph, pw, mask, index = _plans(h, w, kernel, block, q.device, q.dtype)
    nblk, nl = ph.nb * pw.nb, ph.length * pw.length
    # queries -> (B*heads, blocks, b*b, hd)
    qb = F.pad(q, (0, pw.pad_q, 0, ph.pad_q)).view(bsz, nh, hd, ph.nb, b, pw.nb, b)
    qb = qb.permute(0, 1, 3, 5, 4, 6, 2).contiguous().view(bsz * nh, nblk, b * b, hd)
    # keys/values: halo regions -> (2, B*heads, blocks, L*L, hd), contiguous: SDPA's fused CPU
    # kernel needs stride-1 head dims (strided operands fall back to a batched-matmul path
    # measured ~30x slower)
    kvp = F.pad(kv, (pw.pad_before, pw.pad_after, ph.pad_before, ph.pad_after))
    shape_kv = (bsz, 2, nh, hd, ph.nb, pw.nb, ph.length, pw.length)
    if torch.onnx.is_in_onnx_export():
        # the ONNX exporter cannot lower Tensor.unfold; F.unfold (im2col) it can
        kvb = F.unfold(kvp, (ph.length, pw.length), stride=b)  # (B, 2C*Lh*Lw, blocks)
        kvb = kvb.view(bsz, 2, nh, hd, ph.length, pw.length, ph.nb, pw.nb)
        kvb = kvb.permute(1, 0, 2, 6, 7, 4, 5, 3)
    else:
        kvb = kvp.unfold(2, ph.length, b).unfold(3, pw.length, b)  # (B, 2C, nbh, nbw, Lh, Lw)
        kvb = kvb.view(shape_kv).permute(1, 0, 2, 4, 5, 6, 7, 3)  # a view: no copy yet
    kb, vb = kvb.contiguous().view(2, bsz * nh, nblk, nl, hd).unbind(0)  # the one copy
    if rpb is not None:
        # (torch.compile traces the sum instead and fuses it)
        caching = (cache is not None and not torch.is_grad_enabled()
                   and not torch.compiler.is_compiling())
        key = (h, w, rpb._version, rpb.data_ptr(), q.dtype, str(q.device))
        attn_mask = cache.get(key) if caching else None
        if attn_mask is None:
            with constant_mode() if caching else contextlib.nullcontext():
                bias = rpb.reshape(nh, -1)[:, index]  # (heads, b*b, L*L), same for all blocks
                attn_mask = (bias[:, None] + mask).view(1, nh * nblk, b * b, nl)
            if caching:
                cache.clear()
                cache[key] = attn_mask
        qb, kb, vb = (t.view(bsz, nh * nblk, -1, hd) for t in (qb, kb, vb))
    else:
        attn_mask = mask  # (1, blocks, b*b, L*L), broadcast over batch and heads
    out = F.scaled_dot_product_attention(qb, kb, vb, attn_mask=attn_mask)
    # (.., blocks, b*b, hd) -> (B, C, H, W) in channels-last memory (the encoder's layout)
    out = out.view(bsz, nh, ph.nb, pw.nb, b, b, hd).permute(0, 2, 4, 3, 5, 1, 6)
    out = out.reshape(bsz, ph.nb * b, pw.nb * b, c).permute(0, 3, 1, 2)
    return out[..., :h, :w]


def neighborhood_attention(
    q: torch.Tensor,
    k: torch.Tensor,
    v: torch.Tensor,
    kernel: int,
    block: int = 8,
    rpb: torch.Tensor | None = None,
) -> torch.Tensor:
    """2-D neighbourhood attention with NATTEN's border clamping.

    q, k, v: (B, heads, head_dim, H, W). rpb: optional (heads, 2*kernel-1, 2*kernel-1) bias,
    indexed by (key - query) displacement. Returns (B, heads, head_dim, H, W). Softmax scale is
    1/sqrt(head_dim).
    """
    if kernel < 1 or block < 1:
        raise ValueError(f"kernel and block must be >= 1, got {kernel}, {block}")
    bsz, nh, hd, h, w = q.shape
    kv = torch.cat([k, v], dim=1).reshape(bsz, 2 * nh * hd, h, w)
    out = halo_attention(q.reshape(bsz, nh * hd, h, w), kv, nh, kernel, block, rpb)
    return out.view(bsz, nh, hd, h, w)


class NeighborhoodAttention2d(nn.Module):
    """Multi-head neighbourhood attention on (B, C, H, W) maps, with a learned relative bias."""

    def __init__(self, dim: int, heads: int, kernel: int = 7, block: int = 8,
                 rpb: bool = True) -> None:
        super().__init__()
        if dim % heads:
            raise ValueError(f"dim {dim} not divisible by heads {heads}")
        self.heads, self.kernel, self.block = heads, kernel, block
        self.qkv = nn.Conv2d(dim, 3 * dim, 1)
        self.proj = nn.Conv2d(dim, dim, 1)
        if rpb:
            self.rpb = nn.Parameter(torch.zeros(heads, 2 * kernel - 1, 2 * kernel - 1))
            nn.init.trunc_normal_(self.rpb, std=0.02)
        else:
            self.register_parameter("rpb", None)
        self._mask_cache: dict = {}  # inference-only: bias + border mask per feature size

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        bsz, c, h, w = x.shape
        qkv = self.qkv(x)  # (B, 3C, H, W): q, then k and v side by side
        out = halo_attention(qkv[:, :c], qkv[:, c:], self.heads, self.kernel, self.block,
                             self.rpb, self._mask_cache)
        return self.proj(out)
