"""Building blocks of the DAT++-style encoder, all on (B, C, H, W) maps.

The network keeps its maps in channels-last memory (NHWC strides behind the NCHW shape): on CPU
the oneDNN convolutions and the per-pixel LayerNorm are 2-3x faster that way, and attention
outputs are written straight into that layout.

- ``LayerNorm2d``: LayerNorm over channels at every pixel (the transformer norm, conv layout).
- ``ConvFFN``: ``h = fc1(x); fc2(GELU(h + dwconv3x3(h)))`` (DAT++'s FFN with a depthwise conv).
- ``TransformerBlock``: LPU (``x += dwconv3x3(x)``), then ``x += attn(LN(x))``, then
  ``x += ConvFFN(LN(x))``, with stochastic depth on both residual branches.
- ``GlobalAttention2d`` / ``WindowAttention2d``: plain multi-head self-attention over the whole map
  or over non-overlapping windows; used by the "global" ablation (a standard transformer instead
  of DAT).
"""
from __future__ import annotations

import contextlib

import torch
import torch.nn.functional as F
from torch import nn

__all__ = [
    "constant_mode",
    "last_dim_contiguous",
    "tokens_to_map",
    "ConvFFN",
    "DropPath",
    "GlobalAttention2d",
    "LayerNorm2d",
    "TransformerBlock",
    "WindowAttention2d",
]


def constant_mode() -> contextlib.ExitStack:
    """Context for building cached constant tensors (masks, grids): no autograd, and never
    inference-mode tensors, which autograd would refuse if a later training step reused them."""
    stack = contextlib.ExitStack()
    stack.enter_context(torch.inference_mode(False))
    stack.enter_context(torch.no_grad())
    return stack


def last_dim_contiguous(t: torch.Tensor) -> torch.Tensor:
    """``t`` itself if its last dim has stride 1 (what SDPA's fused CPU kernel needs), else a
    copy."""
    return t if t.stride(-1) == 1 else t.contiguous()


def tokens_to_map(t: torch.Tensor, h: int, w: int) -> torch.Tensor:
    """Attention output (B, heads, H*W, hd) -> (B, heads*hd, H, W) in channels-last memory."""
    bsz, nh, _, hd = t.shape
    return t.transpose(1, 2).reshape(bsz, h, w, nh * hd).permute(0, 3, 1, 2)


class LayerNorm2d(nn.LayerNorm):
    """LayerNorm over the channel axis of a (B, C, H, W) map."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = x.permute(0, 2, 3, 1)  # (B, H, W, C)
        x = F.layer_norm(x, self.normalized_shape, self.weight, self.bias, self.eps)
        return x.permute(0, 3, 1, 2)


class DropPath(nn.Module):
    """Stochastic depth: drop the whole residual branch of a sample with probability ``p``."""

    def __init__(self, p: float = 0.0) -> None:
        super().__init__()
        self.p = float(p)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.p == 0.0 or not self.training:
            return x
        keep = 1.0 - self.p
        mask = x.new_empty((x.shape[0],) + (1,) * (x.dim() - 1)).bernoulli_(keep)
        return x * mask / keep

    def extra_repr(self) -> str:
        return f"p={self.p}"


class ConvFFN(nn.Module):
    """Feed-forward network with a depthwise 3x3 conv on the hidden features (DAT++)."""

    def __init__(self, dim: int, hidden: int) -> None:
        super().__init__()
        self.fc1 = nn.Conv2d(dim, hidden, 1)
        self.dwconv = nn.Conv2d(hidden, hidden, 3, padding=1, groups=hidden)
        self.act = nn.GELU()
        self.fc2 = nn.Conv2d(hidden, dim, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = self.fc1(x)
        return self.fc2(self.act(h + self.dwconv(h)))


class TransformerBlock(nn.Module):
    """LPU + (pre-norm) attention + (pre-norm) ConvFFN, each with a residual connection."""

    def __init__(self, dim: int, attn: nn.Module, mlp_ratio: float = 4.0,
                 drop_path: float = 0.0) -> None:
        super().__init__()
        self.lpu = nn.Conv2d(dim, dim, 3, padding=1, groups=dim)  # local perception unit
        self.norm1 = LayerNorm2d(dim)
        self.attn = attn
        self.norm2 = LayerNorm2d(dim)
        self.ffn = ConvFFN(dim, int(round(dim * mlp_ratio)))
        self.drop_path = DropPath(drop_path)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = x + self.lpu(x)
        x = x + self.drop_path(self.attn(self.norm1(x)))
        return x + self.drop_path(self.ffn(self.norm2(x)))


class GlobalAttention2d(nn.Module):
    """Plain multi-head self-attention over all H*W positions (ViT style, no position bias:
    the block's LPU and the conv stem supply position information)."""

    def __init__(self, dim: int, heads: int) -> None:
        super().__init__()
        if dim % heads:
            raise ValueError(f"dim {dim} not divisible by heads {heads}")
        self.heads = heads
        self.qkv = nn.Conv2d(dim, 3 * dim, 1)
        self.proj = nn.Conv2d(dim, dim, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        bsz, c, h, w = x.shape
        qkv = self.qkv(x).reshape(bsz, 3, self.heads, c // self.heads, h * w)
        q, k, v = (last_dim_contiguous(t) for t in qkv.transpose(-1, -2).unbind(1))
        out = F.scaled_dot_product_attention(q, k, v)  # (B, heads, HW, hd)
        return self.proj(tokens_to_map(out, h, w))


_WINDOW_MASKS: dict[tuple, torch.Tensor] = {}


def _window_mask(h: int, w: int, win: int, device: torch.device,
                 dtype: torch.dtype) -> torch.Tensor:
    """(windows, win*win, win*win) additive mask hiding the padding keys of border windows."""
    key = (h, w, win, str(device), dtype)
    if key not in _WINDOW_MASKS:
        with constant_mode():
            nh, nw = -(-h // win), -(-w // win)
            valid_r = (torch.arange(nh * win) < h).view(nh, 1, win, 1)
            valid_c = (torch.arange(nw * win) < w).view(1, nw, 1, win)
            valid = (valid_r & valid_c).reshape(nh * nw, 1, win * win)
            mask = torch.zeros(nh * nw, win * win, win * win, dtype=dtype)
            if len(_WINDOW_MASKS) > 64:
                _WINDOW_MASKS.clear()
            _WINDOW_MASKS[key] = mask.masked_fill_(~valid, float("-inf")).to(device)
    return _WINDOW_MASKS[key]


class WindowAttention2d(nn.Module):
    """Multi-head self-attention inside non-overlapping win x win windows (Swin without shift);
    the map is zero-padded to whole windows and the padding keys are masked out."""

    def __init__(self, dim: int, heads: int, window: int = 7) -> None:
        super().__init__()
        if dim % heads:
            raise ValueError(f"dim {dim} not divisible by heads {heads}")
        self.heads, self.window = heads, window
        self.qkv = nn.Conv2d(dim, 3 * dim, 1)
        self.proj = nn.Conv2d(dim, dim, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        bsz, c, h, w = x.shape
        win, nh, hd = self.window, self.heads, c // self.heads
        gh, gw = -(-h // win), -(-w // win)
        qkv = F.pad(self.qkv(x), (0, gw * win - w, 0, gh * win - h))
        qkv = qkv.view(bsz, 3, nh, hd, gh, win, gw, win).permute(1, 0, 2, 4, 6, 5, 7, 3)
        q, k, v = qkv.reshape(3, bsz, nh, gh * gw, win * win, hd).unbind(0)
        mask = _window_mask(h, w, win, x.device, x.dtype)
        out = F.scaled_dot_product_attention(q, k, v, attn_mask=mask)
        out = out.view(bsz, nh, gh, gw, win, win, hd).permute(0, 2, 4, 3, 5, 1, 6)
        out = out.reshape(bsz, gh * win, gw * win, c).permute(0, 3, 1, 2)  # channels-last
        return self.proj(out[..., :h, :w])
